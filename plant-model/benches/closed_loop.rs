//! 10 s of the paper's closed loop (10 000 samples at T = 1 ms, 100 RK4 substeps each):
#![allow(missing_docs)] // criterion_group! generates an undocumented fn
//! Table I arm with and without Coulomb friction, and with 0.01 rad sensor noise.

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use ofpid_core::RegulatorConfig;
use ofpid_plant::{ActuatorConfig, ArmParams, ClosedLoop, SensorConfig, SimSettings, TwoLinkArm};
use std::hint::black_box;

fn paper_loop(coulomb: bool, noise: f64) -> ClosedLoop<TwoLinkArm, 2> {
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
        &SimSettings::default(),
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

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("closed_loop_10s");
    g.sample_size(10);
    for (name, coulomb, noise) in [
        ("no_friction", false, 0.0),
        ("coulomb", true, 0.0),
        ("coulomb_noise", true, 0.01),
    ] {
        g.bench_function(name, |b| {
            b.iter_batched(
                || paper_loop(coulomb, noise),
                |mut cl| black_box(run_10s(&mut cl)),
                BatchSize::LargeInput,
            )
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
