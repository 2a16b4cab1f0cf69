//! What one power `|x|^alpha` of the saturated function costs: `libm::pow` (what the law
//! uses on every target, for bit-identical torques between the FMU, the driver and a
//! `no_std` build) against `f64::powf` (the platform's libm through std), both in the same
//! run, on the arguments a step sees (`|q - q_d|` in (delta, beta), alpha = 0.7). Also
//! prints how many of those arguments give results that differ in any bit.

#![allow(missing_docs)]
use criterion::{black_box, criterion_group, criterion_main, Criterion};

const ALPHA: f64 = 0.7;

fn args() -> Vec<f64> {
    (0..256)
        .map(|i| 0.01 + 0.99 * (i as f64 + 0.5) / 256.0)
        .collect()
}

fn bench(c: &mut Criterion) {
    let xs = args();
    let differ = xs
        .iter()
        .filter(|&&x| libm::pow(x, ALPHA).to_bits() != x.powf(ALPHA).to_bits())
        .count();
    eprintln!(
        "pow: libm::pow and f64::powf differ in {differ} of {} arguments",
        xs.len()
    );
    let mut g = c.benchmark_group("pow (256 arguments)");
    g.bench_function("libm::pow", |b| {
        b.iter(|| {
            let mut acc = 0.0;
            for &x in black_box(&xs) {
                acc += libm::pow(x, ALPHA);
            }
            acc
        })
    });
    g.bench_function("f64::powf (std)", |b| {
        b.iter(|| {
            let mut acc = 0.0;
            for &x in black_box(&xs) {
                acc += x.powf(ALPHA);
            }
            acc
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
