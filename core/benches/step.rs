//! One regulator step for 2 joints against a minimal hand-written loop of the same
//! arithmetic (forward Euler, no limits), measured in the same run.

#![allow(missing_docs)]
use criterion::{black_box, criterion_group, criterion_main, Criterion};
use ofpid_core::{Regulator, RegulatorConfig, Vector};

/// The same law written out by hand with plain arrays: the baseline.
struct Bare {
    integral: [f64; 2],
    qc: [f64; 2],
}

impl Bare {
    #[inline(never)]
    fn step(&mut self, q: &[f64; 2]) -> [f64; 2] {
        const QD: [f64; 2] = [core::f64::consts::FRAC_PI_4, core::f64::consts::FRAC_PI_2];
        const KP: [f64; 2] = [5.0, 140.0];
        const KI: [f64; 2] = [150.0, 15.0];
        const KD: [f64; 2] = [20.0, 15.0];
        const A: [f64; 2] = [50.0, 80.0];
        const B: [f64; 2] = [50.0, 60.0];
        const T: f64 = 1e-3;
        let mut tau = [0.0; 2];
        for j in 0..2 {
            let dq = q[j] - QD[j];
            let ax = dq.abs();
            let s = if ax <= 0.01 {
                libm::pow(0.01, -0.3) * dq
            } else if ax < 1.0 {
                libm::copysign(libm::pow(ax, 0.7), dq)
            } else {
                libm::copysign(1.0, dq)
            };
            tau[j] = -(KP[j] + KI[j]) * dq
                - KI[j] * self.integral[j]
                - KD[j] * (self.qc[j] + B[j] * q[j]);
            self.integral[j] += T * s;
            self.qc[j] += T * (-A[j] * self.qc[j] - A[j] * B[j] * q[j]);
        }
        tau
    }
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("regulator_step_2_joints");
    let qs: Vec<[f64; 2]> = (0..1024)
        .map(|k| [0.3 + 1e-3 * k as f64, 1.2 - 5e-4 * k as f64])
        .collect();
    g.bench_function("baseline_hand_written", |b| {
        let mut bare = Bare {
            integral: [0.0; 2],
            qc: [-15.0, -72.0],
        };
        let mut k = 0;
        b.iter(|| {
            k = (k + 1) & 1023;
            black_box(bare.step(black_box(&qs[k])))
        })
    });
    g.bench_function("ofpid_core_step", |b| {
        let mut reg = Regulator::new(RegulatorConfig::paper()).unwrap();
        let qv: Vec<Vector<2>> = qs.iter().map(|q| Vector::<2>::new(q[0], q[1])).collect();
        let mut k = 0;
        b.iter(|| {
            k = (k + 1) & 1023;
            black_box(reg.step(black_box(&qv[k])).unwrap())
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
