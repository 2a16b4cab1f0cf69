//! Evidence of global convergence (issue 5): certified gains from the designer
//! (`ofpid_gains::design_for_settling`, what `ofpid gains design --settle 5` runs) on the
//! paper's arm without Coulomb friction (the model of the proof), 200 random initial states
//! (positions on the whole circle, velocities up to 10 rad/s), all converge to
//! |q - q_d| < 1e-3 rad within the horizon. The Monte Carlo is the library function
//! `ofpid_gains::monte_carlo`, and the test asserts on the data it returns. The paper's own
//! gains are run the same way and reported, not asserted.
//!
//! Through the release `ofpid` binary: the designed TOML loads in `ofpid simulate --config`,
//! `ofpid gains check --config` certifies it (exit status 0), a small `ofpid gains
//! montecarlo` runs, the paper's gains are reported as not certified (exit status 1), and an
//! arm without viscous damping cannot be designed for (exit status 1, the reason named).

use ofpid_core::{RegulatorConfig, Vector};
use ofpid_gains::{
    design_for_settling, design_plant, monte_carlo, run_initial_state, run_seed, DesignError,
    MonteCarlo, MonteCarloSpec, Wishes,
};
use ofpid_plant::{ArmParams, SimSettings, TwoLinkArm};
use ofpid_tests::{run_expecting, scratch_dir};
use std::process::Output;

fn run(args: &[&str], dir: &std::path::Path) -> Output {
    run_expecting(args, dir, 0)
}

fn field(line: &str, key: &str) -> f64 {
    line.split_whitespace()
        .find_map(|w| w.strip_prefix(key))
        .unwrap_or_else(|| panic!("{key} missing in {line:?}"))
        .parse()
        .unwrap()
}

/// The paper's arm without Coulomb friction, as `[plant] coulomb = false` configures it.
fn arm_without_coulomb() -> TwoLinkArm {
    TwoLinkArm::new(ArmParams {
        coulomb: false,
        ..ArmParams::paper()
    })
    .unwrap()
}

/// The wishes `ofpid gains design` starts from for the paper preset.
fn paper_wishes() -> Wishes<2> {
    let c = RegulatorConfig::paper();
    let mut w = Wishes::new(c.setpoint, Vector::<2>::repeat(1.0));
    w.sample_period = c.sample_period;
    w.saturation = (c.alpha, c.beta, c.delta);
    w
}

/// The Monte Carlo of the issue: 200 states, seed 7, 150 s horizon, 1e-3 rad.
fn spec() -> MonteCarloSpec {
    MonteCarloSpec {
        runs: 200,
        seed: 7,
        max_speed: 10.0,
        horizon: 150.0,
        substep: 1e-3,
        tol: 1e-3,
    }
}

fn summary(name: &str, mc: &MonteCarlo<2>) -> String {
    let w = mc.worst_run();
    format!(
        "{name}: {}/{} converged, worst case run {} (seed {:#x}): converged {}, settle {:?} s, final error {:.2e} rad, from q0 = {:?} rad, q0' = {:?} rad/s; peak torque {:.1} N m",
        mc.converged,
        mc.runs.len(),
        w.index,
        w.seed,
        w.result.converged,
        w.result.settle,
        w.result.final_error,
        w.result.initial.q.as_slice(),
        w.result.initial.dq.as_slice(),
        mc.peak_torque
    )
}

#[test]
fn certified_gains_converge_from_200_random_states() {
    let arm = arm_without_coulomb();
    let r = design_for_settling(&arm, &paper_wishes(), 5.0, &SimSettings::default(), 91)
        .expect("the --settle 5 design");
    assert!(r.design.conditions.certified(), "{:?}", r.design.conditions);
    let cfg = r.design.config;

    let spec = spec();
    let mc = monte_carlo(&cfg, &arm, &spec, &|| ()).unwrap();
    eprintln!("{}", summary("certified gains", &mc));
    assert_eq!(mc.runs.len(), 200);
    // every run converged to the tolerance and stays there
    assert!(mc.all_converged(), "{}", summary("certified", &mc));
    assert_eq!(mc.converged, 200);
    assert_eq!(mc.failures().count(), 0);
    for run in &mc.runs {
        let x = &run.result;
        assert!(x.converged && x.final_error < spec.tol, "{run:?}");
        let t = x.settle.expect("a converged run has a settling time");
        assert!(t >= 0.0 && t <= x.stopped_at + cfg.sample_period && x.stopped_at <= spec.horizon);
        assert!(x.peak_torque > 0.0 && x.peak_torque <= mc.peak_torque);
    }
    // the worst case is named, is one of the runs, and is the slowest one
    let worst = mc.worst_run();
    assert_eq!(mc.slowest, Some(mc.worst));
    assert_eq!(&mc.runs[worst.index], worst);
    let slowest = worst.result.settle.unwrap();
    assert!(mc.runs.iter().all(|r| r.result.settle.unwrap() <= slowest));
    // seeds: per run, reproducible, all distinct; the worst case reruns alone to the same result
    for (i, run) in mc.runs.iter().enumerate() {
        assert_eq!((run.index, run.seed), (i, run_seed(spec.seed, i)));
        assert_eq!(
            run.result.initial,
            run_initial_state::<2>(run.seed, spec.max_speed)
        );
    }
    let mut seeds: Vec<u64> = mc.runs.iter().map(|r| r.seed).collect();
    seeds.sort_unstable();
    seeds.dedup();
    assert_eq!(seeds.len(), 200);
    let again = ofpid_gains::convergence_run(
        &cfg,
        arm,
        worst.result.initial,
        spec.horizon,
        spec.substep,
        spec.tol,
    )
    .unwrap();
    assert_eq!(again, worst.result);

    // The paper's gains: reported only (they are not certified).
    for (name, gains) in [
        ("paper", RegulatorConfig::paper()),
        ("paper-kp150", RegulatorConfig::paper_kp150()),
    ] {
        let mc = monte_carlo(&gains, &arm, &spec, &|| ()).unwrap();
        eprintln!("{} (reported, not asserted)", summary(name, &mc));
    }
}

#[test]
fn the_designed_toml_simulates_is_certified_by_check_and_runs_a_small_montecarlo() {
    let dir = scratch_dir("gains-monte-carlo");
    std::fs::write(dir.join("arm.toml"), "[plant]\ncoulomb = false\n").unwrap();
    run(
        &[
            "gains",
            "design",
            "--config",
            "arm.toml",
            "--settle",
            "5",
            "--out",
            "certified.toml",
        ],
        &dir,
    );
    let toml = std::fs::read_to_string(dir.join("certified.toml")).unwrap();
    assert!(
        toml.contains("[controller]") && toml.contains("coulomb = false"),
        "{toml}"
    );

    // The snippet is a configuration `simulate` accepts, and the move settles.
    let out = run(
        &[
            "simulate",
            "--config",
            "certified.toml",
            "--noise",
            "0",
            "--duration",
            "10",
            "--out-dir",
            "sim",
        ],
        &dir,
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("noise-free") && dir.join("sim/noise-free.csv").exists(),
        "{text}"
    );

    // `gains check` certifies it with an independent grid: exit status 0.
    let out = run(
        &[
            "gains",
            "check",
            "--config",
            "certified.toml",
            "--grid",
            "fine",
        ],
        &dir,
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains(
            "continuous-time conditions (primary reading: (22) factor 4, (23) with 1/4): YES"
        ),
        "{text}"
    );
    // and sampled at its T of 1 ms the loop is stable: certified where it runs
    assert!(text.contains("certified at T = 0.001 s: YES"), "{text}");
    assert!(!text.lines().any(|l| l.starts_with('(')
        && l.contains("FAILS")
        && !l.contains("with 1/2")
        && !l.contains("factor 2")));

    // Smoke test of the command: a few runs, all must converge.
    let out = run(
        &[
            "gains",
            "montecarlo",
            "--gains",
            "config",
            "--config",
            "certified.toml",
            "--runs",
            "4",
            "--seed",
            "7",
            "--horizon",
            "150",
            "--tol",
            "1e-3",
            "--require-all",
        ],
        &dir,
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .find(|l| l.starts_with("montecarlo:"))
        .expect("summary line");
    assert_eq!(field(line, "runs="), 4.0);
    assert_eq!(field(line, "converged="), 4.0, "{text}");
    assert!(text.contains("slowest converged"), "{text}");
}

#[test]
fn check_reports_the_papers_gains_as_not_certified() {
    let dir = scratch_dir("gains-check-paper");
    for (preset, c23) in [("paper", "FAILS"), ("paper-kp150", "holds")] {
        // Not certified: exit status 1, and the table is still printed.
        let out = run_expecting(&["gains", "check", "--preset", preset], &dir, 1);
        let text = String::from_utf8_lossy(&out.stdout);
        let row = |name: &str| {
            text.lines()
                .find(|l| {
                    l.starts_with(name)
                        && l[name.len()..]
                            .trim_start()
                            .starts_with(|c: char| c == '-' || c.is_ascii_digit())
                })
                .unwrap_or_else(|| panic!("{name} row missing:\n{text}"))
                .to_string()
        };
        assert!(row("(20)").contains("FAILS"), "{text}");
        assert!(row("(21)").contains("holds"), "{text}");
        assert!(row("(22)").contains("FAILS"), "{text}");
        assert!(row("(23)").contains(c23), "{text}");
        assert!(row("(24)").contains("FAILS"), "{text}");
        assert!(text.contains("): NO"), "{text}");
    }
    // An error is exit status 2, not a verdict.
    let out = run_expecting(&["gains", "check", "--config", "missing.toml"], &dir, 2);
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("missing.toml"),
        "{out:?}"
    );
    assert!(out.stdout.is_empty(), "{out:?}");
}

/// The Table I arm with no viscous friction: (20), `min d_i > lambda c0`, holds for no
/// `lambda > 0`, so nothing can be certified.
const UNDAMPED: &str = "[plant]\ncoulomb = false\ntheta6 = 0.0\ntheta7 = 0.0\n";

#[test]
fn an_arm_without_viscous_damping_cannot_be_designed_for() {
    // library: a typed error naming the joint
    let arm = TwoLinkArm::new(ArmParams {
        coulomb: false,
        theta6: 0.0,
        theta7: 0.0,
        ..ArmParams::paper()
    })
    .unwrap();
    let mut w = paper_wishes();
    w.stiffness = Some(Vector::<2>::new(155.0, 155.0));
    match design_plant(&arm, &w, 31) {
        Err(DesignError::Undamped { joint: 0, viscous }) => assert_eq!(viscous, 0.0),
        other => panic!("want Undamped for joint 0, got {other:?}"),
    }
    let e = design_for_settling(&arm, &paper_wishes(), 5.0, &SimSettings::default(), 31)
        .expect_err("no certified gains for an undamped arm");
    assert!(matches!(e, DesignError::Undamped { .. }), "{e:?}");

    // binary: non-zero exit, the reason on stderr, nothing claimed on stdout
    let dir = scratch_dir("gains-design-undamped");
    std::fs::write(dir.join("undamped.toml"), UNDAMPED).unwrap();
    for extra in [&[][..], &["--settle", "5"][..]] {
        let mut args = vec!["gains", "design", "--config", "undamped.toml"];
        args.extend_from_slice(extra);
        let out = run_expecting(&args, &dir, 1);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            stderr.contains("cannot certify")
                && stderr.contains("no viscous damping")
                && stderr.contains("(20)"),
            "{stderr}"
        );
        assert!(
            !String::from_utf8_lossy(&out.stdout).contains("certified"),
            "{out:?}"
        );
    }
    // and `gains check` says NO for it: exit status 1
    let out = run_expecting(
        &[
            "gains",
            "check",
            "--config",
            "undamped.toml",
            "--grid",
            "coarse",
        ],
        &dir,
        1,
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("): NO"), "{text}");
}
