//! Cost of one controller sample through an FMI importer (the `fmi` crate calling the packed
//! `OfpidController.fmu`) against a direct `Regulator::step` call.
//!
//! - `direct Regulator::step`: the in-process regulator, one sample;
//! - `fmi2DoStep (one sample)`: one `fmi2DoStep(t, T)` through the importer;
//! - `fmi2SetReal q`, `fmi2GetReal tau`: the exchange calls alone;
//! - `fmi2SetReal q + fmi2GetReal tau + fmi2DoStep`: what a master does per sample.

#![allow(missing_docs)]

#[path = "../tests/common/mod.rs"]
mod common;

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use fmi::fmi2::import::Fmi2Import;
use fmi::fmi2::instance::{CoSimulation, Common};
use fmi::traits::{FmiImport, FmiInstance};
use ofpid_core::{Regulator, RegulatorConfig, Vector};

const T: f64 = 1e-3;

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("controller sample");
    let q = Vector::<2>::new(0.3, 0.9);

    let mut reg = Regulator::new(RegulatorConfig::paper()).unwrap();
    g.bench_function("direct Regulator::step", |b| {
        b.iter(|| black_box(reg.step(black_box(&q)).unwrap()))
    });

    let import: Fmi2Import =
        fmi::import::from_path(common::fmu_dir().join("OfpidController.fmu")).unwrap();
    let vr = |name: &str| {
        import
            .model_description()
            .get_model_variables()
            .find(|v| v.name == name)
            .unwrap()
            .value_reference
    };
    let (q_vr, tau_vr) = ([vr("q[1]"), vr("q[2]")], [vr("tau[1]"), vr("tau[2]")]);
    let mut inst = import.instantiate_cs("bench", false, false).unwrap();
    FmiInstance::enter_initialization_mode(&mut inst, None, 0.0, None).unwrap();
    FmiInstance::exit_initialization_mode(&mut inst).unwrap();
    inst.set_real(&q_vr, q.as_slice()).unwrap();
    let mut k = 0u64;
    g.bench_function("fmi2DoStep (one sample)", |b| {
        b.iter(|| {
            inst.do_step(k as f64 * T, T, true).unwrap();
            k += 1;
        })
    });
    let mut tau = [0.0; 2];
    g.bench_function("fmi2SetReal q (2 values)", |b| {
        b.iter(|| inst.set_real(&q_vr, black_box(q.as_slice())).unwrap())
    });
    g.bench_function("fmi2GetReal tau (2 values)", |b| {
        b.iter(|| {
            inst.get_real(&tau_vr, &mut tau).unwrap();
            black_box(tau)
        })
    });
    g.bench_function("fmi2SetReal q + fmi2GetReal tau + fmi2DoStep", |b| {
        b.iter(|| {
            inst.set_real(&q_vr, black_box(q.as_slice())).unwrap();
            inst.get_real(&tau_vr, &mut tau).unwrap();
            inst.do_step(k as f64 * T, T, true).unwrap();
            k += 1;
            black_box(tau)
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
