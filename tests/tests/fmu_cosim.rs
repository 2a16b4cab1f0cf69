//! End to end through an independent importer, the `fmi` crate (rust-fmi): both packed FMUs
//! (built by `cargo xtask fmu`) co-simulated by a zero-delay master with communication step T
//! match the in-process `ofpid simulate --csv` trajectory, and an FMU state serialised
//! mid-run and deserialised into fresh instances continues identically.

use fmi::fmi2::import::Fmi2Import;
use fmi::fmi2::instance::{CoSimulation, Common, InstanceCS};
use fmi::traits::{FmiImport, FmiInstance, FmiStatus};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

const T: f64 = 1e-3;

/// `target/fmu`, built once per test process by `cargo xtask fmu` (or `OFPID_FMU_DIR`).
fn fmu_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        if let Some(d) = std::env::var_os("OFPID_FMU_DIR") {
            return PathBuf::from(d);
        }
        let root = Path::new(env!("CARGO_MANIFEST_DIR"))
            .parent()
            .unwrap()
            .to_path_buf();
        let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
        let status = Command::new(cargo)
            .current_dir(&root)
            .args(["run", "--quiet", "-p", "xtask", "--", "fmu"])
            .status()
            .expect("run cargo xtask fmu");
        assert!(status.success(), "cargo xtask fmu failed");
        std::env::var_os("CARGO_TARGET_DIR")
            .map(PathBuf::from)
            .unwrap_or_else(|| root.join("target"))
            .join("fmu")
    })
}

/// A row of `ofpid simulate --csv`: t, q1, q2, tau1, tau2. Integrated as the arm FMU
/// integrates (fixed RK4 substeps of 10 us, its `substep` default), so that the two agree to
/// rounding rather than to the adaptive default's tolerance.
fn reference(noise: f64) -> Vec<Row> {
    let dir = ofpid_tests::scratch_dir(&format!("fmu-cosim-{noise}"));
    let csv = dir.join("ref.csv");
    let out = Command::new(ofpid_tests::ofpid_bin())
        .args([
            "simulate",
            "--preset",
            "paper",
            "--noise",
            &noise.to_string(),
            "--seed",
            "1",
            "--duration",
            "2",
            "--set",
            "simulation.integrator=fixed-rk4",
        ])
        .arg("--csv")
        .arg(&csv)
        .arg("--out-dir")
        .arg(&dir)
        .output()
        .expect("run ofpid simulate");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert!(lines.next().unwrap().starts_with("t,q1,q2,tau1,tau2"));
    lines
        .map(|l| {
            let v: Vec<f64> = l.split(',').take(5).map(|x| x.parse().unwrap()).collect();
            (v[0], [v[1], v[2]], [v[3], v[4]])
        })
        .collect()
}

struct Fmu {
    import: Fmi2Import,
}

impl Fmu {
    fn load(id: &str) -> Fmu {
        let path = fmu_dir().join(format!("{id}.fmu"));
        Fmu {
            import: fmi::import::from_path(&path)
                .unwrap_or_else(|e| panic!("{}: {e}", path.display())),
        }
    }

    fn vr(&self, name: &str) -> u32 {
        self.import
            .model_description()
            .get_model_variables()
            .find(|v| v.name == name)
            .unwrap_or_else(|| panic!("no variable {name}"))
            .value_reference
    }

    fn vrs(&self, names: &[&str]) -> Vec<u32> {
        names.iter().map(|n| self.vr(n)).collect()
    }

    fn instance(&self, name: &str, set: impl FnOnce(&mut InstanceCS)) -> InstanceCS {
        let mut i = self
            .import
            .instantiate_cs(name, false, false)
            .expect("instantiate");
        FmiInstance::enter_initialization_mode(&mut i, None, 0.0, None).expect("init");
        set(&mut i);
        FmiInstance::exit_initialization_mode(&mut i).expect("exit init");
        i
    }
}

struct Loop {
    ctrl: InstanceCS,
    arm: InstanceCS,
    c_q: Vec<u32>,
    c_tau: Vec<u32>,
    a_tau: Vec<u32>,
    a_q: Vec<u32>,
    a_qm: Vec<u32>,
}

/// One row per communication point: t, q (true), tau.
type Row = (f64, [f64; 2], [f64; 2]);

impl Loop {
    fn new(c: &Fmu, a: &Fmu, noise: f64, tag: &str) -> Loop {
        let (noise_vr, seed_vr) = (a.vr("noise"), a.vr("seed"));
        Loop {
            ctrl: c.instance(&format!("controller-{tag}"), |_| {}),
            arm: a.instance(&format!("arm-{tag}"), |i| {
                i.set_real(&[noise_vr], &[noise]).unwrap();
                i.set_integer(&[seed_vr], &[1]).unwrap();
            }),
            c_q: c.vrs(&["q[1]", "q[2]"]),
            c_tau: c.vrs(&["tau[1]", "tau[2]"]),
            a_tau: a.vrs(&["tau[1]", "tau[2]"]),
            a_q: a.vrs(&["q[1]", "q[2]"]),
            a_qm: a.vrs(&["q_meas[1]", "q_meas[2]"]),
        }
    }

    /// Samples `from..to` of a zero-delay master: read the arm, feed the controller, read
    /// its torque (direct feedthrough), feed the arm, step both.
    fn run(&mut self, from: usize, to: usize) -> Vec<Row> {
        let mut rows = Vec::new();
        for k in from..to {
            let t = k as f64 * T;
            let (mut q, mut qm, mut tau) = ([0.0; 2], [0.0; 2], [0.0; 2]);
            self.arm.get_real(&self.a_q, &mut q).unwrap();
            self.arm.get_real(&self.a_qm, &mut qm).unwrap();
            self.ctrl.set_real(&self.c_q, &qm).unwrap();
            self.ctrl.get_real(&self.c_tau, &mut tau).unwrap();
            self.arm.set_real(&self.a_tau, &tau).unwrap();
            self.ctrl.do_step(t, T, true).unwrap();
            self.arm.do_step(t, T, true).unwrap();
            rows.push((t, q, tau));
        }
        rows
    }
}

#[test]
fn fmi_crate_cosimulation_matches_the_in_process_trajectory() {
    let (c, a) = (Fmu::load("OfpidController"), Fmu::load("OfpidArm2"));
    for noise in [0.0, 0.01] {
        let reference = reference(noise);
        assert_eq!(reference.len(), 2001);
        let mut cosim = Loop::new(&c, &a, noise, "ref");
        let rows = cosim.run(0, reference.len());
        let mut worst = (0.0f64, 0.0f64);
        for (row, s) in rows.iter().zip(&reference) {
            assert!((row.0 - s.0).abs() < 1e-12);
            for j in 0..2 {
                worst.0 = worst.0.max((row.1[j] - s.1[j]).abs());
                worst.1 = worst.1.max((row.2[j] - s.2[j]).abs());
            }
        }
        assert!(
            worst.0 <= 1e-9,
            "noise {noise}: q deviates by {} rad",
            worst.0
        );
        assert!(
            worst.1 <= 1e-9,
            "noise {noise}: tau deviates by {} N m",
            worst.1
        );
    }
}

#[test]
fn serialised_state_continues_identically_in_fresh_instances() {
    let (c, a) = (Fmu::load("OfpidController"), Fmu::load("OfpidArm2"));
    let mut first = Loop::new(&c, &a, 0.01, "first");
    first.run(0, 400);
    // Mid-run (the integral and filter are far from zero, the noise generator has drawn).
    let cs = first.ctrl.get_fmu_state().unwrap();
    let ctrl_bytes = first.ctrl.serialize_fmu_state(&cs).unwrap();
    let as_ = first.arm.get_fmu_state().unwrap();
    let arm_bytes = first.arm.serialize_fmu_state(&as_).unwrap();
    let original = first.run(400, 900);

    // Fresh instances (other parameters at instantiation: the state carries them all).
    let mut second = Loop::new(&c, &a, 0.0, "second");
    let s = second.ctrl.deserialize_fmu_state(&ctrl_bytes).unwrap();
    assert!(second.ctrl.set_fmu_state(&s).ok().is_ok());
    let s = second.arm.deserialize_fmu_state(&arm_bytes).unwrap();
    assert!(second.arm.set_fmu_state(&s).ok().is_ok());
    let resumed = second.run(400, 900);
    assert_eq!(original, resumed, "bit-identical continuation");

    // And the first instance can go back to its own saved state too.
    assert!(first.ctrl.set_fmu_state(&cs).ok().is_ok());
    assert!(first.arm.set_fmu_state(&as_).ok().is_ok());
    assert_eq!(first.run(400, 900), original);
}
