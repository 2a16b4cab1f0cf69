//! [`RobotSim`]: integrates a [`Plant`] with exact stiction, a zero-order-hold torque and an
//! optional brake.
//!
//! `advance(tau, h)` holds `tau` constant over `h` and integrates with the sim's [`Integrator`]:
//!
//! * [`Integrator::FixedRk4`] (what [`RobotSim::new`] and [`RobotSim::with_substep`] give):
//!   `ceil(h / substep)` equal classical RK4 substeps, default [`DEFAULT_SUBSTEP`] = 10 us;
//! * [`Integrator::Adaptive`] (what `[simulation]` selects by default): the Dormand-Prince
//!   5(4) embedded pair with step-size control on the error estimate, `max_i |e_q,i|` (rad)
//!   and `max_i |e_q',i|` times [`VELOCITY_ERROR_TIME`] (s) kept below the tolerance per step.
//!   Steps never cross the end of `h` (the torque changes there); the step size is carried
//!   from one `advance` to the next.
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
//!   exactly zero, the modes are chosen again and the rest of the substep is integrated;
//! * with the adaptive integrator (steps up to a whole `h`), a stuck joint whose holding torque
//!   leaves `[-negative_i, +positive_i]` within an accepted step (the other joints moving) is
//!   an event too: the breakaway time is located the same way (on the Dormand-Prince step
//!   length) and the joint is released there. Velocity zero crossings are located on the
//!   Dormand-Prince step length. Events are found by a sign change between the ends of a step:
//!   a velocity that changes sign twice, or a holding torque that leaves its level and comes
//!   back, within one step goes unseen (as within one fixed substep, but steps are longer).
//!
//! So a joint at rest stays *exactly* at rest (bit for bit) while its holding torque is within
//! its level, and there is no `sgn(0)` chatter. A braked joint is stuck with an unlimited level.
//!
//! # Bounded work
//!
//! A diverging robot makes the adaptive step size collapse, and one `advance` could then take
//! hours. With [`RobotSim::with_max_steps`] an `advance` that needs more than that many
//! integrator steps (RK4 substeps, or Dormand-Prince steps tried, accepted or not) stops with
//! [`SimError::Diverged`] ([`Divergence::StepLimit`]); the event location inside a step is
//! bounded on its own (at most 60 root-finding iterations per event, a fixed number of events
//! per joint). With [`RobotSim::with_interrupt`] the flag (e.g. set by a Ctrl-C handler) is
//! polled before every integrator step, a relaxed atomic load: a set flag abandons the
//! `advance` with [`SimError::Interrupted`] at once. Neither allocates.

use crate::error::{finite, Divergence, SimError};
use crate::plant::Plant;
use crate::{Matrix, Vector};
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, Ordering};

/// Default maximum integration substep (s) of [`Integrator::FixedRk4`]: 10 us.
pub const DEFAULT_SUBSTEP: f64 = 1e-5;

/// Default tolerance (rad) of [`Integrator::Adaptive`]: over 10 s of the paper's example
/// (with and without Coulomb friction) `q` stays within 1e-9 rad of a converged solution
/// (measured: 8.3e-13 rad, see BENCHMARKS.md).
pub const DEFAULT_TOLERANCE: f64 = 1e-10;

/// Time scale (s) that turns a velocity error (rad/s) into the position error (rad) it is
/// compared with in [`Integrator::Adaptive`]'s error norm.
pub const VELOCITY_ERROR_TIME: f64 = 1e-3;

/// How [`RobotSim::advance`] integrates over a step in which the torque is held.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Integrator {
    /// Classical RK4 in `ceil(h / substep)` equal substeps of at most `substep` (s).
    FixedRk4 {
        /// Largest substep (s), finite and > 0.
        substep: f64,
    },
    /// Dormand-Prince 5(4) with step-size control: the local error estimate of every step,
    /// `max_i max(|e_q,i|, VELOCITY_ERROR_TIME |e_q',i|)`, is at most `tolerance` (rad).
    Adaptive {
        /// Local error tolerance per step (rad), finite and > 0.
        tolerance: f64,
    },
}

impl Default for Integrator {
    /// The adaptive integrator at [`DEFAULT_TOLERANCE`].
    fn default() -> Self {
        Integrator::Adaptive {
            tolerance: DEFAULT_TOLERANCE,
        }
    }
}

impl Integrator {
    /// Checks the setting; the error names the field (`substep` or `tolerance`).
    pub fn validate(&self) -> Result<(), ofpid_core::ConfigError> {
        match *self {
            Integrator::FixedRk4 { substep } => crate::error::positive("substep", None, substep),
            Integrator::Adaptive { tolerance } => {
                crate::error::positive("tolerance", None, tolerance)
            }
        }
    }
}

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

/// Most events (zero crossings, breakaways) per joint the adaptive integrator locates inside
/// one `advance` before it integrates the rest without event location.
const MAX_ADAPTIVE_EVENTS_PER_JOINT: usize = 64;

// Dormand-Prince 5(4) coefficients (nodes c2..c7; c7 = 1 is the step's end).
const A21: f64 = 1.0 / 5.0;
const A31: f64 = 3.0 / 40.0;
const A32: f64 = 9.0 / 40.0;
const A41: f64 = 44.0 / 45.0;
const A42: f64 = -56.0 / 15.0;
const A43: f64 = 32.0 / 9.0;
const A51: f64 = 19372.0 / 6561.0;
const A52: f64 = -25360.0 / 2187.0;
const A53: f64 = 64448.0 / 6561.0;
const A54: f64 = -212.0 / 729.0;
const A61: f64 = 9017.0 / 3168.0;
const A62: f64 = -355.0 / 33.0;
const A63: f64 = 46732.0 / 5247.0;
const A64: f64 = 49.0 / 176.0;
const A65: f64 = -5103.0 / 18656.0;
// fifth-order weights (b2 = 0), also the seventh stage's row (first same as last)
const B1: f64 = 35.0 / 384.0;
const B3: f64 = 500.0 / 1113.0;
const B4: f64 = 125.0 / 192.0;
const B5: f64 = -2187.0 / 6784.0;
const B6: f64 = 11.0 / 84.0;
// fifth minus fourth order weights: the local error estimate
const E1: f64 = 71.0 / 57600.0;
const E3: f64 = -71.0 / 16695.0;
const E4: f64 = 71.0 / 1920.0;
const E5: f64 = -17253.0 / 339200.0;
const E6: f64 = 22.0 / 525.0;
const E7: f64 = -1.0 / 40.0;

/// One Dormand-Prince step: the fifth-order state, the error norm (rad), and the seventh
/// stage's acceleration and holding torque (at the new state).
#[derive(Debug, Clone, Copy)]
struct DpStep<const N: usize> {
    x: PlantState<N>,
    err: f64,
    acc: Vector<N>,
    hold: Vector<N>,
}

/// An event located inside an accepted adaptive step.
#[derive(Debug, Clone, Copy)]
enum Event {
    /// Joint `0`'s velocity reaches zero.
    Stop(usize),
    /// Joint `0` breaks away, sliding with friction torque `1` (N m, signed).
    Breakaway(usize, f64),
}

/// A robot plant being integrated: the model, its state, the integrator and the brake.
#[derive(Debug, Clone)]
pub struct RobotSim<P, const N: usize> {
    plant: P,
    state: PlantState<N>,
    integrator: Integrator,
    /// The adaptive integrator's next step size (s); infinite = try a whole `advance`.
    next_step: f64,
    brake: [bool; N],
    /// Most integrator steps in one `advance`; `None`: no limit.
    max_steps: Option<u64>,
    /// Polled before every integrator step: set, the `advance` is abandoned.
    interrupt: Option<&'static AtomicBool>,
    /// Integrator steps taken so far, abandoned ones included.
    steps: u64,
}

impl<P: Plant<N>, const N: usize> RobotSim<P, N> {
    /// A simulator of `plant` starting from `state`, with fixed RK4 substeps of 10 us
    /// ([`DEFAULT_SUBSTEP`]) and the brake released.
    pub fn new(plant: P, state: PlantState<N>) -> Result<Self, SimError> {
        let mut sim = Self {
            plant,
            state: PlantState::default(),
            integrator: Integrator::FixedRk4 {
                substep: DEFAULT_SUBSTEP,
            },
            next_step: f64::INFINITY,
            brake: [false; N],
            max_steps: None,
            interrupt: None,
            steps: 0,
        };
        sim.set_state(state)?;
        Ok(sim)
    }

    /// The same simulator with fixed RK4 substeps of at most `h` (s).
    pub fn with_substep(mut self, h: f64) -> Result<Self, SimError> {
        self.set_max_substep(h)?;
        Ok(self)
    }

    /// The same simulator with `integrator`.
    pub fn with_integrator(mut self, integrator: Integrator) -> Result<Self, SimError> {
        self.set_integrator(integrator)?;
        Ok(self)
    }

    /// The integrator.
    pub fn integrator(&self) -> Integrator {
        self.integrator
    }

    /// The same simulator with at most `max_steps` (`> 0`) integrator steps per `advance`
    /// (see the module's "Bounded work"); [`RobotSim::new`] sets no limit.
    pub fn with_max_steps(mut self, max_steps: u64) -> Result<Self, SimError> {
        self.set_max_steps(Some(max_steps))?;
        Ok(self)
    }

    /// Sets the most integrator steps per `advance` (`None`: no limit); `Some(0)` is refused.
    pub fn set_max_steps(&mut self, max_steps: Option<u64>) -> Result<(), SimError> {
        if max_steps == Some(0) {
            return Err(SimError::Config {
                section: "simulation",
                error: crate::error::invalid("max_steps", None, 0.0, "must be a whole number > 0"),
            });
        }
        self.max_steps = max_steps;
        Ok(())
    }

    /// The most integrator steps per `advance`, if limited.
    pub fn max_steps(&self) -> Option<u64> {
        self.max_steps
    }

    /// Integrator steps taken since the simulator was made: RK4 substeps, or Dormand-Prince
    /// steps tried (accepted or rejected), those of failed or interrupted `advance`s
    /// included. A measure of the work done that does not depend on the machine.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The same simulator polling `flag` before every integrator step (see the module's
    /// "Bounded work"): once it is set, `advance` returns [`SimError::Interrupted`].
    pub fn with_interrupt(mut self, flag: &'static AtomicBool) -> Self {
        self.interrupt = Some(flag);
        self
    }

    /// Sets or clears the interrupt flag polled by `advance`.
    pub fn set_interrupt(&mut self, flag: Option<&'static AtomicBool>) {
        self.interrupt = flag;
    }

    /// `true` if the interrupt flag is set.
    #[inline]
    fn interrupted(&self) -> bool {
        self.interrupt.is_some_and(|f| f.load(Ordering::Relaxed))
    }

    /// The divergence error at `t` (s into the step) for state `x`: the first non-finite
    /// entry if any, else the fastest joint and its velocity (rad/s).
    fn divergence(x: &PlantState<N>, t: f64, cause: Divergence) -> SimError {
        let bad = (0..N)
            .find(|&j| !x.q[j].is_finite())
            .map(|j| (j, x.q[j]))
            .or_else(|| (0..N).find(|&j| !x.dq[j].is_finite()).map(|j| (j, x.dq[j])));
        let (joint, value, cause) = match bad {
            Some((j, v)) => (j, v, Divergence::NotFinite),
            None => {
                let mut j = 0;
                for i in 0..N {
                    if x.dq[i].abs() > x.dq[j].abs() {
                        j = i;
                    }
                }
                (j, x.dq[j], cause)
            }
        };
        SimError::Diverged {
            t,
            joint,
            value,
            cause,
        }
    }

    /// Sets the integrator (validated; errors name `[simulation] substep` or `tolerance`)
    /// and restarts the adaptive step-size control.
    pub fn set_integrator(&mut self, integrator: Integrator) -> Result<(), SimError> {
        integrator
            .validate()
            .map_err(SimError::config("simulation"))?;
        self.integrator = integrator;
        self.next_step = f64::INFINITY;
        Ok(())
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

    /// Replaces the state; refused if not finite. Braked joints keep zero velocity. The
    /// adaptive step-size control restarts (so a run continued from a restored state does not
    /// depend on the run it was saved from).
    pub fn set_state(&mut self, state: PlantState<N>) -> Result<(), SimError> {
        let cfg = SimError::config("state");
        finite("q", state.q.as_slice()).map_err(cfg)?;
        finite("dq", state.dq.as_slice()).map_err(SimError::config("state"))?;
        self.state = state;
        self.next_step = f64::INFINITY;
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

    /// Maximum integration substep (s) of the fixed RK4 integrator; `None` when adaptive.
    pub fn max_substep(&self) -> Option<f64> {
        match self.integrator {
            Integrator::FixedRk4 { substep } => Some(substep),
            Integrator::Adaptive { .. } => None,
        }
    }

    /// Selects fixed RK4 with maximum substep `h` (s); must be finite and > 0.
    pub fn set_max_substep(&mut self, h: f64) -> Result<(), SimError> {
        self.set_integrator(Integrator::FixedRk4 { substep: h })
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

    /// Advances the robot by `h` (s) with the torque `tau` (N m) held constant: in
    /// `ceil(h / substep)` equal RK4 substeps, or in adaptive Dormand-Prince steps (see the
    /// module docs). On error the state is unchanged: a non-finite state or more steps than
    /// [`RobotSim::max_steps`] give [`SimError::Diverged`] (time counted from the start of
    /// this step), a set interrupt flag [`SimError::Interrupted`].
    pub fn advance(&mut self, tau: &Vector<N>, h: f64) -> Result<(), SimError> {
        if !(h.is_finite() && h > 0.0) {
            return Err(SimError::BadStep(h));
        }
        if let Some(joint) = tau.iter().position(|t| !t.is_finite()) {
            return Err(SimError::NonFiniteTorque { joint });
        }
        let x = match self.integrator {
            Integrator::FixedRk4 { substep } => {
                // The small slack keeps e.g. 1e-3 / 1e-5 = 100.00000000000001 at 100 substeps.
                let n = ((h / substep) * (1.0 - 1e-12)).ceil().max(1.0);
                if let Some(max) = self.max_steps.filter(|&m| n > m as f64) {
                    // known before any work: refused at once
                    return Err(Self::divergence(
                        &self.state,
                        0.0,
                        Divergence::StepLimit { max_steps: max },
                    ));
                }
                let hs = h / n;
                let mut x = self.state;
                for _ in 0..n as u64 {
                    if self.interrupted() {
                        return Err(SimError::Interrupted { t: 0.0 });
                    }
                    x = self.substep(x, tau, hs);
                    self.steps += 1;
                }
                x
            }
            Integrator::Adaptive { tolerance } => {
                let mut steps = 0;
                let r = self.adaptive(tau, h, tolerance, &mut steps);
                self.steps += steps;
                let (x, next) = r?;
                if x.is_finite() {
                    self.next_step = next;
                }
                x
            }
        };
        if !x.is_finite() {
            return Err(Self::divergence(&x, h, Divergence::NotFinite));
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
        self.modes_releasing(x, tau, None)
    }

    /// [`Self::modes`], with joint `release.0` (at rest) taken as sliding with friction torque
    /// `release.1` from the start: a located breakaway.
    fn modes_releasing(
        &self,
        x: &PlantState<N>,
        tau: &Vector<N>,
        release: Option<(usize, f64)>,
    ) -> [Mode; N] {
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
        if let Some((i, f)) = release {
            if !self.brake[i] && modes[i] == Mode::Stuck {
                modes[i] = Mode::Sliding(f);
            }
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
        locate(h, x.dq[i].abs(), g(h), false, g)
    }

    /// One Dormand-Prince 5(4) step of length `h` with fixed modes from `x`, whose
    /// acceleration under these modes is `a1`; `tolerance` (rad) scales the error norm.
    fn dp5(
        &self,
        x: &PlantState<N>,
        tau: &Vector<N>,
        modes: &[Mode; N],
        a1: &Vector<N>,
        h: f64,
        tolerance: f64,
    ) -> DpStep<N> {
        let f = |q: &Vector<N>, v: &Vector<N>| self.eval(q, v, tau, modes).0;
        let (q0, v0) = (x.q, x.dq);
        let v1 = v0;
        let a1 = *a1;
        let q2 = q0 + v1 * (h * A21);
        let v2 = v0 + a1 * (h * A21);
        let a2 = f(&q2, &v2);
        let q3 = q0 + (v1 * A31 + v2 * A32) * h;
        let v3 = v0 + (a1 * A31 + a2 * A32) * h;
        let a3 = f(&q3, &v3);
        let q4 = q0 + (v1 * A41 + v2 * A42 + v3 * A43) * h;
        let v4 = v0 + (a1 * A41 + a2 * A42 + a3 * A43) * h;
        let a4 = f(&q4, &v4);
        let q5 = q0 + (v1 * A51 + v2 * A52 + v3 * A53 + v4 * A54) * h;
        let v5 = v0 + (a1 * A51 + a2 * A52 + a3 * A53 + a4 * A54) * h;
        let a5 = f(&q5, &v5);
        let q6 = q0 + (v1 * A61 + v2 * A62 + v3 * A63 + v4 * A64 + v5 * A65) * h;
        let v6 = v0 + (a1 * A61 + a2 * A62 + a3 * A63 + a4 * A64 + a5 * A65) * h;
        let a6 = f(&q6, &v6);
        let mut q7 = q0 + (v1 * B1 + v3 * B3 + v4 * B4 + v5 * B5 + v6 * B6) * h;
        let mut v7 = v0 + (a1 * B1 + a3 * B3 + a4 * B4 + a5 * B5 + a6 * B6) * h;
        for (i, mode) in modes.iter().enumerate() {
            if *mode == Mode::Stuck {
                q7[i] = q0[i];
                v7[i] = 0.0;
            }
        }
        let (a7, hold) = self.eval(&q7, &v7, tau, modes);
        let eq = (v1 * E1 + v3 * E3 + v4 * E4 + v5 * E5 + v6 * E6 + v7 * E7) * h;
        let ev = (a1 * E1 + a3 * E3 + a4 * E4 + a5 * E5 + a6 * E6 + a7 * E7) * h;
        let mut err: f64 = 0.0;
        for i in 0..N {
            if modes[i] != Mode::Stuck {
                err = err.max(eq[i].abs()).max(ev[i].abs() * VELOCITY_ERROR_TIME);
            }
        }
        // NaN stays NaN (max would drop it): the caller reports divergence.
        if eq.iter().chain(ev.iter()).any(|e| e.is_nan()) {
            err = f64::NAN;
        }
        DpStep {
            x: PlantState { q: q7, dq: v7 },
            err: err / tolerance,
            acc: a7,
            hold,
        }
    }

    /// The adaptive integration over `h` (s) under `tau`: the new state and the next step
    /// size (s). Steps end exactly at `h`; `steps` counts the steps tried.
    fn adaptive(
        &self,
        tau: &Vector<N>,
        h: f64,
        tolerance: f64,
        steps: &mut u64,
    ) -> Result<(PlantState<N>, f64), SimError> {
        let cf = self.plant.coulomb_friction();
        let mut x = self.state;
        let mut next = self.next_step;
        let mut left = h;
        let mut events = 0;
        let mut release = None;
        // the last accepted step's modes and end acceleration (first same as last)
        let mut last: Option<([Mode; N], Vector<N>)> = None;
        let max_steps = self.max_steps.unwrap_or(u64::MAX);
        while left > 0.0 {
            if self.interrupted() {
                return Err(SimError::Interrupted { t: 0.0 });
            }
            if *steps >= max_steps {
                return Err(Self::divergence(
                    &x,
                    h - left,
                    Divergence::StepLimit { max_steps },
                ));
            }
            *steps += 1;
            let released = release.take();
            let modes = self.modes_releasing(&x, tau, released);
            if modes.iter().all(|m| *m == Mode::Stuck) {
                break;
            }
            let a1 = match last.take() {
                Some((m, a)) if m == modes => a,
                _ => self.eval(&x.q, &x.dq, tau, &modes).0,
            };
            // equal steps over what is left of `h`, none longer than `next`
            let n = ((left / next) * (1.0 - 1e-12)).ceil().max(1.0);
            let step = if n <= 1.0 { left } else { left / n };
            let mut s = self.dp5(&x, tau, &modes, &a1, step, tolerance);
            if !s.err.is_finite() || !s.x.is_finite() {
                let bad = if s.x.is_finite() { x } else { s.x };
                return Err(Self::divergence(&bad, h - left, Divergence::NotFinite));
            }
            // step-size control: safety factor 0.9, growth between 1/5 and 5 per step
            let grow = if s.err == 0.0 {
                5.0
            } else {
                (0.9 * s.err.powf(-0.2)).clamp(0.2, 5.0)
            };
            next = step * grow;
            if s.err > 1.0 {
                if next < 1e-12 * h {
                    return Err(Self::divergence(
                        &x,
                        h - left,
                        Divergence::StepCollapse { step: next },
                    ));
                }
                last = Some((modes, a1));
                release = released;
                continue;
            }
            // accepted: the first event inside it, if any
            let mut first: Option<(f64, Event)> = None;
            if events < MAX_ADAPTIVE_EVENTS_PER_JOINT * N {
                for i in 0..N {
                    let located = match modes[i] {
                        Mode::Sliding(_)
                            if cf.has_friction(i)
                                && x.dq[i] != 0.0
                                && s.x.dq[i] * x.dq[i].signum() <= 0.0 =>
                        {
                            let sign = x.dq[i].signum();
                            let g = |t: f64| {
                                self.dp5(&x, tau, &modes, &a1, t, tolerance).x.dq[i] * sign
                            };
                            Some((
                                locate(step, x.dq[i].abs(), s.x.dq[i] * sign, true, g),
                                Event::Stop(i),
                            ))
                        }
                        Mode::Stuck if !self.brake[i] => {
                            let (pos, neg) = (cf.positive[i], cf.negative[i]);
                            let hold0 = self.eval(&x.q, &x.dq, tau, &modes).1[i];
                            let (dir, f) = if s.hold[i] > pos {
                                (1.0, pos)
                            } else if s.hold[i] < -neg {
                                (-1.0, -neg)
                            } else {
                                continue;
                            };
                            // margin to the level in the direction of the excess
                            let level = f * dir;
                            let g = |t: f64| {
                                level - dir * self.dp5(&x, tau, &modes, &a1, t, tolerance).hold[i]
                            };
                            let g0 = (level - dir * hold0).max(0.0);
                            let g1 = level - dir * s.hold[i];
                            Some((locate(step, g0, g1, true, g), Event::Breakaway(i, f)))
                        }
                        _ => None,
                    };
                    if let Some((t, e)) = located {
                        if !matches!(first, Some((t0, _)) if t0 <= t) {
                            first = Some((t, e));
                        }
                    }
                }
            }
            match first {
                None => {
                    x = s.x;
                    last = Some((modes, s.acc));
                    left = if step == left { 0.0 } else { left - step };
                }
                Some((t, event)) => {
                    events += 1;
                    if t < step {
                        s = self.dp5(&x, tau, &modes, &a1, t, tolerance);
                    }
                    x = s.x;
                    match event {
                        Event::Stop(i) => x.dq[i] = 0.0,
                        Event::Breakaway(i, f) => release = Some((i, f)),
                    }
                    left = if t >= left { 0.0 } else { left - t };
                }
            }
        }
        Ok((x, next))
    }
}

/// Root of `g` in `(0, h]` by the Illinois method, with `g(0) = g0 > 0 >= g(h) = gh`: the
/// end of the last bracket, where `g <= 0`, or with `nearest` the last point where
/// `|g| <= 1e-15` wherever it lies (the fixed-step integrator keeps the former, its behaviour
/// since the start; the adaptive one's brackets are a whole step long, where the former can
/// stop far beyond the root).
fn locate(h: f64, g0: f64, gh: f64, nearest: bool, g: impl Fn(f64) -> f64) -> f64 {
    let (mut lo, mut glo) = (0.0, g0);
    let (mut hi, mut ghi) = (h, gh);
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
            if nearest {
                return s;
            }
            break;
        }
    }
    hi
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
