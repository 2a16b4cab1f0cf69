//! [`RobotSim`]: integrates a [`Plant`] with exact stiction, a zero-order-hold torque and an
//! optional brake.
//!
//! `advance(tau, h)` holds `tau` constant over `h` and takes fixed RK4 substeps of at most
//! `max_substep` (default [`DEFAULT_SUBSTEP`] = 10 us).
//!
//! # Coulomb friction and stiction
//!
//! Each joint is either *sliding*, with the friction torque of its direction of motion held
//! fixed over the substep, or *stuck*, with `q'_i = q''_i = 0` exactly. The mode is chosen at the
//! start of every substep and after every event:
//!
//! * a joint with `q'_i = 0` (and a Coulomb level) is taken as stuck, and the torque needed to
//!   hold it is computed from the partitioned mass matrix (free joints accelerate under the
//!   holding constraint, `f_S = r_S - M_SF q''_F`);
//! * if that torque lies outside `[-negative_i, +positive_i]` the joint breaks away in the
//!   direction of the excess, feeling its level in that direction (one joint at a time, the
//!   largest excess first, until the stuck set is consistent);
//! * a sliding joint whose velocity reaches zero within a substep is an event: the crossing time
//!   is located (Illinois root finding on the RK4 step length), the joint's velocity is set to
//!   exactly zero, the modes are chosen again and the rest of the substep is integrated.
//!
//! So a joint at rest stays *exactly* at rest (bit for bit) while its holding torque is within
//! its level, and there is no `sgn(0)` chatter. A braked joint is stuck with an unlimited level.

use crate::error::{finite, SimError};
use crate::plant::Plant;
use crate::{Matrix, Vector};
use serde::{Deserialize, Serialize};

/// Default maximum integration substep (s): 10 us.
pub const DEFAULT_SUBSTEP: f64 = 1e-5;

/// Mechanical state of an `N`-joint robot: positions (rad) and velocities (rad/s).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantState<const N: usize> {
    /// Joint positions `q` (rad).
    pub q: Vector<N>,
    /// Joint velocities `q'` (rad/s).
    pub dq: Vector<N>,
}

impl<const N: usize> Default for PlantState<N> {
    fn default() -> Self {
        Self::at_rest(Vector::zeros())
    }
}

impl<const N: usize> PlantState<N> {
    /// At rest at positions `q` (rad).
    pub fn at_rest(q: Vector<N>) -> Self {
        Self {
            q,
            dq: Vector::zeros(),
        }
    }

    /// `true` if every entry is finite.
    pub fn is_finite(&self) -> bool {
        self.q.iter().chain(self.dq.iter()).all(|x| x.is_finite())
    }
}

/// Friction mode of one joint over a substep.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Mode {
    /// Held at rest by stiction or the brake.
    Stuck,
    /// Sliding; the Coulomb torque on the left-hand side of eq. (1) (N m, signed).
    Sliding(f64),
}

/// Most events (velocity zero crossings) handled inside one substep before the rest of the
/// substep is integrated without event location.
const MAX_EVENTS_PER_JOINT: usize = 4;

/// A robot plant being integrated: the model, its state, the substep and the brake.
#[derive(Debug, Clone)]
pub struct RobotSim<P, const N: usize> {
    plant: P,
    state: PlantState<N>,
    max_substep: f64,
    brake: [bool; N],
}

impl<P: Plant<N>, const N: usize> RobotSim<P, N> {
    /// A simulator of `plant` starting from `state`, with the default 10 us substep and the
    /// brake released.
    pub fn new(plant: P, state: PlantState<N>) -> Result<Self, SimError> {
        let mut sim = Self {
            plant,
            state: PlantState::default(),
            max_substep: DEFAULT_SUBSTEP,
            brake: [false; N],
        };
        sim.set_state(state)?;
        Ok(sim)
    }

    /// The same simulator with maximum substep `h` (s).
    pub fn with_substep(mut self, h: f64) -> Result<Self, SimError> {
        self.set_max_substep(h)?;
        Ok(self)
    }

    /// The robot model.
    pub fn plant(&self) -> &P {
        &self.plant
    }

    /// The robot model, to change parameters between steps.
    pub fn plant_mut(&mut self) -> &mut P {
        &mut self.plant
    }

    /// Current state (plain `Copy` data, for saving and restoring).
    pub fn state(&self) -> PlantState<N> {
        self.state
    }

    /// Replaces the state; refused if not finite. Braked joints keep zero velocity.
    pub fn set_state(&mut self, state: PlantState<N>) -> Result<(), SimError> {
        let cfg = SimError::config("state");
        finite("q", state.q.as_slice()).map_err(cfg)?;
        finite("dq", state.dq.as_slice()).map_err(SimError::config("state"))?;
        self.state = state;
        self.hold_braked();
        Ok(())
    }

    /// Joint positions (rad).
    pub fn q(&self) -> Vector<N> {
        self.state.q
    }

    /// Joint velocities (rad/s).
    pub fn dq(&self) -> Vector<N> {
        self.state.dq
    }

    /// Maximum integration substep (s).
    pub fn max_substep(&self) -> f64 {
        self.max_substep
    }

    /// Sets the maximum integration substep (s); must be finite and > 0.
    pub fn set_max_substep(&mut self, h: f64) -> Result<(), SimError> {
        crate::error::positive("substep", None, h).map_err(SimError::config("simulation"))?;
        self.max_substep = h;
        Ok(())
    }

    /// Engages (`true`) or releases the brake on every joint. An engaged brake stops its
    /// joint at once and holds its position whatever the torque.
    pub fn set_brake(&mut self, engaged: bool) {
        self.brake = [engaged; N];
        self.hold_braked();
    }

    /// Engages or releases the brake of one joint (0-based); out-of-range joints are ignored.
    pub fn set_joint_brake(&mut self, joint: usize, engaged: bool) {
        if let Some(b) = self.brake.get_mut(joint) {
            *b = engaged;
        }
        self.hold_braked();
    }

    /// Which joints are braked.
    pub fn brake(&self) -> [bool; N] {
        self.brake
    }

    /// Total mechanical energy at the current state (J).
    pub fn energy(&self) -> f64 {
        self.plant.energy(&self.state.q, &self.state.dq)
    }

    /// Which joints would be held at rest (by stiction or brake) under torque `tau` (N m)
    /// at the current state.
    pub fn stuck_joints(&self, tau: &Vector<N>) -> [bool; N] {
        self.modes(&self.state, tau).map(|m| m == Mode::Stuck)
    }

    /// Joint accelerations (rad/s^2) under torque `tau` (N m) at the current state, with the
    /// friction modes this state and torque select.
    pub fn acceleration(&self, tau: &Vector<N>) -> Vector<N> {
        let modes = self.modes(&self.state, tau);
        self.eval(&self.state.q, &self.state.dq, tau, &modes).0
    }

    /// Advances the robot by `h` (s) with the torque `tau` (N m) held constant, in
    /// `ceil(h / max_substep)` equal RK4 substeps. On error the state is unchanged.
    pub fn advance(&mut self, tau: &Vector<N>, h: f64) -> Result<(), SimError> {
        if !(h.is_finite() && h > 0.0) {
            return Err(SimError::BadStep(h));
        }
        if let Some(joint) = tau.iter().position(|t| !t.is_finite()) {
            return Err(SimError::NonFiniteTorque { joint });
        }
        // The small slack keeps e.g. 1e-3 / 1e-5 = 100.00000000000001 at 100 substeps.
        let n = ((h / self.max_substep) * (1.0 - 1e-12)).ceil().max(1.0);
        let hs = h / n;
        let mut x = self.state;
        for _ in 0..n as u64 {
            x = self.substep(x, tau, hs);
        }
        if !x.is_finite() {
            return Err(SimError::Diverged);
        }
        self.state = x;
        Ok(())
    }

    fn hold_braked(&mut self) {
        for (i, &b) in self.brake.iter().enumerate() {
            if b {
                self.state.dq[i] = 0.0;
            }
        }
    }

    /// Accelerations for fixed modes, and for stuck joints the torque needed to hold them.
    fn eval(
        &self,
        q: &Vector<N>,
        dq: &Vector<N>,
        tau: &Vector<N>,
        modes: &[Mode; N],
    ) -> (Vector<N>, Vector<N>) {
        let (m, bias) = self.plant.mass_and_bias(q, dq);
        let mut r = tau - bias;
        // Reduced system: stuck rows/columns replaced by the identity (q''_i = 0); it stays
        // symmetric positive definite (blocks M_FF and I).
        let mut a = m;
        let mut b = r;
        for (i, mode) in modes.iter().enumerate() {
            match *mode {
                Mode::Sliding(f) => {
                    r[i] -= f;
                    b[i] = r[i];
                }
                Mode::Stuck => {
                    a.row_mut(i).fill(0.0);
                    a.column_mut(i).fill(0.0);
                    a[(i, i)] = 1.0;
                    b[i] = 0.0;
                }
            }
        }
        let acc = solve_spd(a, b);
        let hold = r - m * acc;
        (acc, hold)
    }

    /// Friction modes at state `x` under `tau` (see the module docs).
    fn modes(&self, x: &PlantState<N>, tau: &Vector<N>) -> [Mode; N] {
        let cf = self.plant.coulomb_friction();
        let mut modes = [Mode::Sliding(0.0); N];
        for (i, mode) in modes.iter_mut().enumerate() {
            let v = x.dq[i];
            *mode = if self.brake[i] {
                Mode::Stuck
            } else if v > 0.0 {
                Mode::Sliding(cf.positive[i])
            } else if v < 0.0 {
                Mode::Sliding(-cf.negative[i])
            } else if cf.has_friction(i) {
                Mode::Stuck
            } else {
                Mode::Sliding(0.0)
            };
        }
        for _ in 0..N {
            let held_by_friction = (0..N).any(|i| modes[i] == Mode::Stuck && !self.brake[i]);
            if !held_by_friction {
                break;
            }
            let (_, hold) = self.eval(&x.q, &x.dq, tau, &modes);
            let mut release: Option<(usize, f64, f64)> = None; // joint, excess, sliding friction
            for i in 0..N {
                if self.brake[i] || modes[i] != Mode::Stuck {
                    continue;
                }
                let (pos, neg) = (cf.positive[i], cf.negative[i]);
                let (excess, f) = if hold[i] > pos {
                    (hold[i] - pos, pos)
                } else if hold[i] < -neg {
                    (-neg - hold[i], -neg)
                } else {
                    continue;
                };
                if !matches!(release, Some((_, e, _)) if e >= excess) {
                    release = Some((i, excess, f));
                }
            }
            match release {
                Some((i, _, f)) => modes[i] = Mode::Sliding(f),
                None => break,
            }
        }
        modes
    }

    /// One classical RK4 step of length `h` with fixed modes.
    fn rk4(&self, x: &PlantState<N>, tau: &Vector<N>, modes: &[Mode; N], h: f64) -> PlantState<N> {
        let f = |q: &Vector<N>, v: &Vector<N>| self.eval(q, v, tau, modes).0;
        let (q0, v0) = (x.q, x.dq);
        let a1 = f(&q0, &v0);
        let (q2, v2) = (q0 + v0 * (0.5 * h), v0 + a1 * (0.5 * h));
        let a2 = f(&q2, &v2);
        let (q3, v3) = (q0 + v2 * (0.5 * h), v0 + a2 * (0.5 * h));
        let a3 = f(&q3, &v3);
        let (q4, v4) = (q0 + v3 * h, v0 + a3 * h);
        let a4 = f(&q4, &v4);
        let mut out = PlantState {
            q: q0 + (v0 + 2.0 * v2 + 2.0 * v3 + v4) * (h / 6.0),
            dq: v0 + (a1 + 2.0 * a2 + 2.0 * a3 + a4) * (h / 6.0),
        };
        for (i, mode) in modes.iter().enumerate() {
            if *mode == Mode::Stuck {
                out.q[i] = q0[i];
                out.dq[i] = 0.0;
            }
        }
        out
    }

    /// One substep of length `h` with event handling for velocity zero crossings.
    fn substep(&self, mut x: PlantState<N>, tau: &Vector<N>, h: f64) -> PlantState<N> {
        let cf = self.plant.coulomb_friction();
        let mut left = h;
        for _ in 0..MAX_EVENTS_PER_JOINT * N {
            let modes = self.modes(&x, tau);
            if modes.iter().all(|m| *m == Mode::Stuck) {
                return x;
            }
            let x1 = self.rk4(&x, tau, &modes, left);
            let mut first: Option<(f64, usize)> = None;
            for i in 0..N {
                let crosses = matches!(modes[i], Mode::Sliding(_))
                    && cf.has_friction(i)
                    && x.dq[i] != 0.0
                    && x1.dq[i] * x.dq[i].signum() <= 0.0;
                if crosses {
                    let hc = self.crossing(&x, tau, &modes, left, i);
                    if !matches!(first, Some((h0, _)) if h0 <= hc) {
                        first = Some((hc, i));
                    }
                }
            }
            match first {
                None => return x1,
                Some((hc, i)) => {
                    if hc > 0.0 {
                        x = self.rk4(&x, tau, &modes, hc);
                    }
                    x.dq[i] = 0.0;
                    left -= hc;
                    if left <= 0.0 {
                        return x;
                    }
                }
            }
        }
        // Too many events in one substep: finish it without locating more.
        let modes = self.modes(&x, tau);
        self.rk4(&x, tau, &modes, left)
    }

    /// Step length in `(0, h]` at which joint `i`'s velocity reaches zero (Illinois method on
    /// `g(s) = q'_i(s) sgn q'_i(0)`, with `g(0) > 0 >= g(h)`).
    fn crossing(
        &self,
        x: &PlantState<N>,
        tau: &Vector<N>,
        modes: &[Mode; N],
        h: f64,
        i: usize,
    ) -> f64 {
        let sign = x.dq[i].signum();
        let g = |s: f64| self.rk4(x, tau, modes, s).dq[i] * sign;
        let (mut lo, mut glo) = (0.0, x.dq[i].abs());
        let (mut hi, mut ghi) = (h, g(h));
        let mut side = 0i8;
        for _ in 0..60 {
            if ghi == 0.0 || hi - lo <= 1e-14 * h {
                break;
            }
            let s = (lo * ghi - hi * glo) / (ghi - glo);
            let s = if s > lo && s < hi { s } else { 0.5 * (lo + hi) };
            let gs = g(s);
            if gs > 0.0 {
                lo = s;
                glo = gs;
                if side == -1 {
                    ghi *= 0.5;
                }
                side = -1;
            } else {
                hi = s;
                ghi = gs;
                if side == 1 {
                    glo *= 0.5;
                }
                side = 1;
            }
            if gs.abs() <= 1e-15 {
                break;
            }
        }
        hi
    }
}

/// Solves `a x = b` for symmetric positive definite `a`: closed form for one and two joints,
/// Cholesky otherwise. A matrix that is not positive definite gives NaN, which
/// [`RobotSim::advance`] reports as divergence.
#[inline]
fn solve_spd<const N: usize>(a: Matrix<N>, b: Vector<N>) -> Vector<N> {
    let not_pd = || Vector::repeat(f64::NAN);
    match N {
        1 if a[(0, 0)] > 0.0 => b / a[(0, 0)],
        2 => {
            let (a00, a01, a11) = (a[(0, 0)], a[(0, 1)], a[(1, 1)]);
            let det = a00 * a11 - a01 * a01;
            if !(a00 > 0.0 && det > 0.0) {
                return not_pd();
            }
            let mut x = b;
            x[0] = (a11 * b[0] - a01 * b[1]) / det;
            x[1] = (a00 * b[1] - a01 * b[0]) / det;
            x
        }
        _ => a.cholesky().map_or_else(not_pd, |ch| ch.solve(&b)),
    }
}
