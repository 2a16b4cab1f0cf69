//! Figures of merit of a closed-loop [`Trace`]: peak torque, overshoot, settling times,
//! final error and IAE, per joint, all from the *true* positions.

use crate::trace::Trace;
use crate::Vector;

/// Figures of merit of one run, per joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Metrics<const N: usize> {
    /// Peak commanded torque `max |tau|` (N m).
    pub peak_torque: Vector<N>,
    /// Overshoot past the setpoint in the direction of the move, `>= 0` (rad). For a joint that
    /// starts at its setpoint, the largest `|q - q_d|`.
    pub overshoot: Vector<N>,
    /// Time after which `|q - q_d| < 0.01` rad for the rest of the run (s); `None` if the
    /// last sample is still outside.
    pub settling_10mrad: [Option<f64>; N],
    /// Time after which `|q - q_d| < 0.001` rad for the rest of the run (s); `None` as above.
    pub settling_1mrad: [Option<f64>; N],
    /// Error `q - q_d` at the last sample (rad).
    pub final_error: Vector<N>,
    /// Integral of `|q - q_d|` over the run (rad s), rectangle rule with the sampling period.
    pub iae: Vector<N>,
}

impl<const N: usize> Metrics<N> {
    /// Computes the metrics of a trace (all zero for an empty trace).
    pub fn of(trace: &Trace<N>) -> Self {
        let s = &trace.samples;
        let mut m = Self {
            peak_torque: Vector::zeros(),
            overshoot: Vector::zeros(),
            settling_10mrad: settling_time(trace, 0.01),
            settling_1mrad: settling_time(trace, 0.001),
            final_error: s.last().map_or(Vector::zeros(), |x| x.error()),
            iae: Vector::zeros(),
        };
        let Some(first) = s.first() else { return m };
        let dt = trace.period();
        let direction = (first.setpoint - first.q).map(f64::signum);
        for x in s {
            let e = x.error();
            m.peak_torque = m.peak_torque.zip_map(&x.tau, |p, t| p.max(t.abs()));
            m.iae += e.abs() * dt;
            for j in 0..N {
                let past = if first.setpoint[j] == first.q[j] {
                    e[j].abs()
                } else {
                    e[j] * direction[j]
                };
                m.overshoot[j] = m.overshoot[j].max(past);
            }
        }
        m
    }
}

/// Per joint, the time after which `|q - q_d| < tol` (rad) holds for the rest of the trace
/// (s): the first sample after the last one outside; `None` if the last sample is outside.
pub fn settling_time<const N: usize>(trace: &Trace<N>, tol: f64) -> [Option<f64>; N] {
    let s = &trace.samples;
    core::array::from_fn(
        |j| match s.iter().rposition(|x| x.error()[j].abs() >= tol) {
            None => s.first().map(|x| x.t),
            Some(k) => s.get(k + 1).map(|x| x.t),
        },
    )
}
