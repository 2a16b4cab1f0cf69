//! 10 s of the paper's closed loop (10 000 samples at T = 1 ms): Table I arm with and without
//! Coulomb friction, and with 0.01 rad sensor noise, integrated with fixed RK4 at 10 us (100
//! substeps per sample, the default before the adaptive integrator: the baseline of the
//! `adaptive` runs) and with the adaptive default (Dormand-Prince 5(4), tolerance 1e-10 rad).
#![allow(missing_docs)] // criterion_group! generates an undocumented fn

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use ofpid_core::{Regulator, RegulatorConfig};
use ofpid_plant::{
    ActuatorConfig, ArmParams, ClosedLoop, SensorConfig, SimSettings, TwoLinkArm, Vector,
    DEFAULT_SUBSTEP,
};
use std::hint::black_box;

fn paper_loop(coulomb: bool, noise: f64, settings: &SimSettings<2>) -> ClosedLoop<TwoLinkArm, 2> {
    let arm = TwoLinkArm::new(ArmParams {
        coulomb,
        ..ArmParams::paper()
    })
    .unwrap();
    let sensor = SensorConfig {
        noise,
        ..Default::default()
    };
    ClosedLoop::from_config(
        &RegulatorConfig::paper(),
        arm,
        &sensor,
        &ActuatorConfig::default(),
        settings,
    )
    .unwrap()
}

fn run_10s(cl: &mut ClosedLoop<TwoLinkArm, 2>) -> f64 {
    let mut last = 0.0;
    for _ in 0..10_000 {
        last = cl.step().unwrap().q[0];
    }
    last
}

/// The frictionless arm's accelerations, written out by hand (same equations as `TwoLinkArm`).
#[inline(always)]
fn arm_accel(q: [f64; 2], v: [f64; 2], tau: [f64; 2]) -> [f64; 2] {
    let p = ArmParams::paper();
    let (s2, c2) = q[1].sin_cos();
    let (m11, m12, m22) = (
        p.theta1 + 2.0 * p.theta2 * c2,
        p.theta3 + p.theta2 * c2,
        p.theta3,
    );
    let g2 = p.theta5 * (q[0] + q[1]).sin();
    let r0 = tau[0] + p.theta2 * s2 * (2.0 * v[0] + v[1]) * v[1]
        - p.theta6 * v[0]
        - p.theta4 * q[0].sin()
        - g2;
    let r1 = tau[1] - p.theta2 * s2 * v[0] * v[0] - p.theta7 * v[1] - g2;
    let det = m11 * m22 - m12 * m12;
    [(m22 * r0 - m12 * r1) / det, (m11 * r1 - m12 * r0) / det]
}

/// Baseline: 10 s of the same loop, hand-written RK4 with 100 substeps per sample.
fn baseline_10s() -> f64 {
    let mut reg = Regulator::new(RegulatorConfig::paper()).unwrap();
    let (mut q, mut v) = ([0.0f64; 2], [0.0f64; 2]);
    let h = 1e-5;
    for _ in 0..10_000 {
        let t = reg.step(&Vector::<2>::new(q[0], q[1])).unwrap();
        let tau = [t[0], t[1]];
        for _ in 0..100 {
            let add = |a: [f64; 2], b: [f64; 2], k: f64| [a[0] + k * b[0], a[1] + k * b[1]];
            let a1 = arm_accel(q, v, tau);
            let (q2, v2) = (add(q, v, 0.5 * h), add(v, a1, 0.5 * h));
            let a2 = arm_accel(q2, v2, tau);
            let (q3, v3) = (add(q, v2, 0.5 * h), add(v, a2, 0.5 * h));
            let a3 = arm_accel(q3, v3, tau);
            let (q4, v4) = (add(q, v3, h), add(v, a3, h));
            let a4 = arm_accel(q4, v4, tau);
            for i in 0..2 {
                q[i] += h / 6.0 * (v[i] + 2.0 * v2[i] + 2.0 * v3[i] + v4[i]);
                v[i] += h / 6.0 * (a1[i] + 2.0 * a2[i] + 2.0 * a3[i] + a4[i]);
            }
        }
    }
    q[0]
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("closed_loop_10s");
    g.sample_size(10);
    g.bench_function("baseline_hand_written", |b| {
        b.iter(|| black_box(baseline_10s()))
    });
    let fixed = SimSettings::default().fixed_rk4(DEFAULT_SUBSTEP);
    let adaptive = SimSettings::default();
    for (integrator, settings) in [("fixed_rk4_10us", fixed), ("adaptive", adaptive)] {
        for (name, coulomb, noise) in [
            ("no_friction", false, 0.0),
            ("coulomb", true, 0.0),
            ("coulomb_noise", true, 0.01),
        ] {
            g.bench_function(format!("{integrator}/{name}"), |b| {
                b.iter_batched(
                    || paper_loop(coulomb, noise, &settings),
                    |mut cl| black_box(run_10s(&mut cl)),
                    BatchSize::LargeInput,
                )
            });
        }
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
