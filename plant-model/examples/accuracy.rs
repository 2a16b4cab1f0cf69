//! Accuracy and cost of the integrators on 10 s of the paper's example, against a converged
//! reference: `cargo run --release -p ofpid-plant --example accuracy [tolerance...]`.
//! Prints, without and with Coulomb friction (and with 0.01 rad sensor noise), max |q - q_ref| over the samples (rad) and the
//! wall time of one run (for orientation; the benchmark is `benches/closed_loop.rs`).

use ofpid_core::RegulatorConfig;
use ofpid_plant::{
    simulate, ActuatorConfig, ArmParams, Coulomb, IntegratorKind, Matrix, Plant, SensorConfig,
    SimSettings, Trace, TwoLinkArm, Vector,
};
use std::cell::Cell;
use std::time::Instant;

/// The arm, counting the integrator's evaluations of the dynamics.
struct Counted {
    arm: TwoLinkArm,
    calls: Cell<u64>,
}

impl Plant<2> for Counted {
    fn mass_matrix(&self, q: &Vector<2>) -> Matrix<2> {
        self.arm.mass_matrix(q)
    }
    fn coriolis_matrix(&self, q: &Vector<2>, dq: &Vector<2>) -> Matrix<2> {
        self.arm.coriolis_matrix(q, dq)
    }
    fn gravity(&self, q: &Vector<2>) -> Vector<2> {
        self.arm.gravity(q)
    }
    fn potential_energy(&self, q: &Vector<2>) -> f64 {
        self.arm.potential_energy(q)
    }
    fn viscous_friction(&self) -> Vector<2> {
        self.arm.viscous_friction()
    }
    fn coulomb_friction(&self) -> Coulomb<2> {
        self.arm.coulomb_friction()
    }
    fn mass_and_bias(&self, q: &Vector<2>, dq: &Vector<2>) -> (Matrix<2>, Vector<2>) {
        self.calls.set(self.calls.get() + 1);
        self.arm.mass_and_bias(q, dq)
    }
}

/// Trace, wall time (s) and evaluations of the dynamics per sample.
fn run((coulomb, noise): (bool, f64), settings: &SimSettings<2>) -> (Trace<2>, f64, f64) {
    let arm = TwoLinkArm::new(ArmParams {
        coulomb,
        ..ArmParams::paper()
    })
    .unwrap();
    let t0 = Instant::now();
    let r = simulate(
        &RegulatorConfig::paper(),
        arm,
        &SensorConfig {
            noise,
            ..Default::default()
        },
        &ActuatorConfig::default(),
        settings,
    )
    .unwrap();
    let t = t0.elapsed().as_secs_f64();
    let counted = Counted {
        arm,
        calls: Cell::new(0),
    };
    simulate(
        &RegulatorConfig::paper(),
        &counted,
        &SensorConfig {
            noise,
            ..Default::default()
        },
        &ActuatorConfig::default(),
        settings,
    )
    .unwrap();
    let per_sample = counted.calls.get() as f64 / (r.trace.samples.len() - 1) as f64;
    (r.trace, t, per_sample)
}

fn worst(a: &Trace<2>, b: &Trace<2>) -> f64 {
    a.samples
        .iter()
        .zip(&b.samples)
        .map(|(x, y)| (x.q - y.q).amax())
        .fold(0.0, f64::max)
}

fn main() {
    let tols: Vec<f64> = std::env::args()
        .skip(1)
        .map(|a| a.parse().expect("a tolerance (rad)"))
        .collect();
    let tols = if tols.is_empty() {
        vec![1e-8, 1e-9, 1e-10, 1e-11]
    } else {
        tols
    };
    let fixed = |h| SimSettings::default().fixed_rk4(h);
    let adaptive = |tolerance| SimSettings {
        integrator: IntegratorKind::Adaptive,
        tolerance,
        ..SimSettings::default()
    };
    for coulomb in [(false, 0.0), (true, 0.0), (true, 0.01)] {
        let (r1, t1, _) = run(coulomb, &fixed(1e-6));
        let (r2, t2, _) = run(coulomb, &adaptive(1e-14));
        println!(
            "(coulomb, noise) {coulomb:?}: references fixed-rk4 1 us ({t1:.2} s) vs adaptive 1e-14 ({t2:.2} s): {:.3e} rad",
            worst(&r1, &r2)
        );
        let (d, td, nd) = run(coulomb, &fixed(1e-5));
        println!(
            "  fixed-rk4 10 us (today's default): {:.3e} rad vs rk4-1us, {:.3e} vs dp-1e-14, {td:.3} s, {nd:.1} evals/sample",
            worst(&d, &r1),
            worst(&d, &r2)
        );
        for h in [5e-4, 2.5e-4] {
            let (f, tf, nf) = run(coulomb, &fixed(h));
            println!(
                "  fixed-rk4 {h:e} s: {:.3e} rad vs rk4-1us, {:.3e} vs dp-1e-14, {tf:.3} s ({:.1}x), {nf:.1} evals/sample",
                worst(&f, &r1),
                worst(&f, &r2),
                td / tf
            );
        }
        for &tol in &tols {
            let (a, ta, na) = run(coulomb, &adaptive(tol));
            println!(
                "  adaptive {tol:e}: {:.3e} rad vs rk4-1us, {:.3e} vs dp-1e-14, {ta:.3} s ({:.1}x), {na:.1} evals/sample",
                worst(&a, &r1),
                worst(&a, &r2),
                td / ta
            );
        }
    }
}
