//! The sampled closed loop: regulator, robot, sensor and actuator, one sample at a time.
//!
//! At sample `k` (time `t_k = k T`):
//! 1. the sensor measures `q_k` (noise, quantisation);
//! 2. the regulator computes `tau_k = reg.step(q_measured)`;
//! 3. the actuator shapes and delays it into the applied torque;
//! 4. the robot integrates over `T` with the applied torque held (zero-order hold).
//!
//! [`ClosedLoop::step`] does that once without heap allocation; [`simulate`] runs a whole
//! [`SimSettings::duration`] and returns the [`Trace`] (one [`Sample`] per period from
//! `t = 0` to `t = duration` inclusive) and its [`Metrics`]; [`simulate_metrics`] gives the
//! metrics alone in constant memory, for runs of any length.
//!
//! A run that diverges is stopped with [`SimError::Diverged`] instead of running on (or
//! hanging in one sample): when a position error `|q_j - q_d,j|` exceeds
//! [`SimSettings::error_bound`], when the state is no longer finite, or when the integrator
//! needs more than [`SimSettings::max_steps`] steps for one sample period
//! ([`RobotSim::with_max_steps`]).

use crate::actuator::{Actuator, ActuatorConfig};
use crate::error::{finite, positive, SimError};
use crate::metrics::{Metrics, MetricsAccumulator};
use crate::plant::Plant;
use crate::robot::{Integrator, PlantState, RobotSim, DEFAULT_SUBSTEP, DEFAULT_TOLERANCE};
use crate::sensor::{Sensor, SensorConfig};
use crate::Vector;
use ofpid_core::{Approach, Regulator, RegulatorConfig};
use serde::{Deserialize, Serialize};
use std::sync::atomic::AtomicBool;

pub use crate::trace::{Sample, Trace};

/// Default [`SimSettings::error_bound`] (rad): 1000 rad, about 160 turns, is no regulation;
/// any run that gets there has diverged (the studies start within `pi` of `q_d`).
pub const DEFAULT_ERROR_BOUND: f64 = 1e3;

/// Default [`SimSettings::max_steps`]: 10^5 integrator steps per sample period, 1000 times
/// what the paper's example needs at the default tolerance; with fixed RK4 it makes the
/// smallest substep `T / 10^5` (10 ns at `T = 1 ms`).
pub const DEFAULT_MAX_STEPS: u64 = 100_000;

/// Run settings (`[simulation]` in TOML); all fields optional.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimSettings<const N: usize> {
    /// Simulated time (s); default 10.
    #[serde(default = "default_duration")]
    pub duration: f64,
    /// Initial joint positions (rad); default 0 (the arm hanging down).
    #[serde(default = "Vector::zeros")]
    pub initial_q: Vector<N>,
    /// Initial joint velocities (rad/s); default 0.
    #[serde(default = "Vector::zeros")]
    pub initial_dq: Vector<N>,
    /// How the robot is integrated over each sampling period; default adaptive.
    #[serde(default)]
    pub integrator: IntegratorKind,
    /// Local error tolerance of the adaptive integrator (rad); default 1e-10.
    #[serde(default = "default_tolerance")]
    pub tolerance: f64,
    /// Maximum RK4 substep of the fixed-rk4 integrator inside each sampling period (s);
    /// default 10 us; at most `T` and at least `T / max_steps`.
    #[serde(default = "default_substep")]
    pub substep: f64,
    /// A run stops as diverged when a position error `|q_j - q_d,j|` exceeds this (rad);
    /// default [`DEFAULT_ERROR_BOUND`], 1000 rad.
    #[serde(default = "default_error_bound")]
    pub error_bound: f64,
    /// A run stops as diverged when the integrator needs more steps than this for one
    /// sample period (RK4 substeps, or Dormand-Prince steps tried); default
    /// [`DEFAULT_MAX_STEPS`], 10^5.
    #[serde(default = "default_max_steps")]
    pub max_steps: u64,
}

/// `[simulation] integrator`: which integrator [`SimSettings::integrator`] builds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum IntegratorKind {
    /// `"adaptive"`: Dormand-Prince 5(4) with step-size control at `tolerance`.
    #[default]
    Adaptive,
    /// `"fixed-rk4"`: classical RK4 in equal substeps of at most `substep`.
    FixedRk4,
}

fn default_tolerance() -> f64 {
    DEFAULT_TOLERANCE
}

fn default_duration() -> f64 {
    10.0
}

fn default_substep() -> f64 {
    DEFAULT_SUBSTEP
}

fn default_error_bound() -> f64 {
    DEFAULT_ERROR_BOUND
}

fn default_max_steps() -> u64 {
    DEFAULT_MAX_STEPS
}

impl<const N: usize> Default for SimSettings<N> {
    fn default() -> Self {
        Self {
            duration: 10.0,
            initial_q: Vector::zeros(),
            initial_dq: Vector::zeros(),
            integrator: IntegratorKind::Adaptive,
            tolerance: DEFAULT_TOLERANCE,
            substep: DEFAULT_SUBSTEP,
            error_bound: DEFAULT_ERROR_BOUND,
            max_steps: DEFAULT_MAX_STEPS,
        }
    }
}

impl<const N: usize> SimSettings<N> {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), ofpid_core::ConfigError> {
        positive("duration", None, self.duration)?;
        finite("initial_q", self.initial_q.as_slice())?;
        finite("initial_dq", self.initial_dq.as_slice())?;
        positive("tolerance", None, self.tolerance)?;
        positive("substep", None, self.substep)?;
        positive("error_bound", None, self.error_bound)?;
        if self.max_steps == 0 {
            return Err(crate::error::invalid(
                "max_steps",
                None,
                0.0,
                "must be a whole number > 0",
            ));
        }
        Ok(())
    }

    /// Checks `substep` against the sampling period `T` (s): at most `T` (it divides each
    /// period; checked whatever the integrator) and, for fixed-rk4, at least
    /// `T / max_steps` (the work per sample is bounded).
    pub fn check_period(&self, period: f64) -> Result<(), ofpid_core::ConfigError> {
        if self.substep > period {
            return Err(crate::error::invalid(
                "substep",
                None,
                self.substep,
                "longer than the sample period (controller.sample_period): the substep divides each period",
            ));
        }
        if self.integrator == IntegratorKind::FixedRk4
            && period / self.substep > self.max_steps as f64
        {
            return Err(crate::error::invalid(
                "substep",
                None,
                self.substep,
                "shorter than sample_period / max_steps: more RK4 substeps per period than [simulation] max_steps allows",
            ));
        }
        Ok(())
    }

    /// The integrator these settings select (`tolerance` or `substep` with it).
    pub fn integrator(&self) -> Integrator {
        match self.integrator {
            IntegratorKind::Adaptive => Integrator::Adaptive {
                tolerance: self.tolerance,
            },
            IntegratorKind::FixedRk4 => Integrator::FixedRk4 {
                substep: self.substep,
            },
        }
    }

    /// The same settings with fixed RK4 substeps of at most `substep` (s): the integrator of
    /// [`RobotSim::new`], e.g. to compare with the FMU arm.
    pub fn fixed_rk4(self, substep: f64) -> Self {
        Self {
            integrator: IntegratorKind::FixedRk4,
            substep,
            ..self
        }
    }

    /// The initial plant state.
    pub fn initial_state(&self) -> PlantState<N> {
        PlantState {
            q: self.initial_q,
            dq: self.initial_dq,
        }
    }
}

/// The result of [`simulate`].
#[derive(Debug, Clone, PartialEq)]
pub struct SimResult<const N: usize> {
    /// Every sample.
    pub trace: Trace<N>,
    /// Figures of merit of the trace.
    pub metrics: Metrics<N>,
}

/// Regulator, robot, sensor and actuator wired into a sampled loop.
#[derive(Debug, Clone)]
pub struct ClosedLoop<P, const N: usize> {
    regulator: Regulator<N>,
    robot: RobotSim<P, N>,
    sensor: Sensor<N>,
    actuator: Actuator<N>,
    /// the move to the setpoint, planned at sample 0; `None`: the paper's step to `q_d`
    approach: Option<Approach<N>>,
    k: u64,
    /// largest `|q_j - q_d,j|` (rad) before the run counts as diverged
    error_bound: f64,
}

impl<P: Plant<N>, const N: usize> ClosedLoop<P, N> {
    /// Wires the given parts; the loop's time starts at 0.
    pub fn new(
        regulator: Regulator<N>,
        robot: RobotSim<P, N>,
        sensor: Sensor<N>,
        actuator: Actuator<N>,
    ) -> Self {
        Self {
            regulator,
            robot,
            sensor,
            actuator,
            approach: None,
            k: 0,
            error_bound: DEFAULT_ERROR_BOUND,
        }
    }

    /// With the divergence bound `bound` (rad, finite and > 0) on every `|q_j - q_d,j|`
    /// instead of [`DEFAULT_ERROR_BOUND`].
    pub fn with_error_bound(mut self, bound: f64) -> Result<Self, SimError> {
        positive("error_bound", None, bound).map_err(SimError::config("simulation"))?;
        self.error_bound = bound;
        Ok(self)
    }

    /// With an interrupt flag polled before every integrator step
    /// ([`RobotSim::with_interrupt`]): once it is set, [`ClosedLoop::step`] returns
    /// [`SimError::Interrupted`] within one integrator step.
    pub fn with_interrupt(mut self, flag: &'static AtomicBool) -> Self {
        self.robot.set_interrupt(Some(flag));
        self
    }

    /// The divergence bound on `|q_j - q_d,j|` (rad).
    pub fn error_bound(&self) -> f64 {
        self.error_bound
    }

    /// With a rate- and acceleration-limited move from the first measured position to the
    /// regulator's `q_d` (built for the regulator's `q_d` and `T`): each sample's setpoint comes
    /// from it before the regulator step. Without it the regulator steps to `q_d` at once.
    pub fn with_approach(mut self, approach: Approach<N>) -> Self {
        self.approach = Some(approach);
        self
    }

    /// The move to the setpoint, if any (its profile once sample 0 has run).
    pub fn approach(&self) -> Option<&Approach<N>> {
        self.approach.as_ref()
    }

    /// Builds and validates every part from its settings; errors name section and field.
    pub fn from_config(
        controller: &RegulatorConfig<N>,
        plant: P,
        sensor: &SensorConfig,
        actuator: &ActuatorConfig<N>,
        settings: &SimSettings<N>,
    ) -> Result<Self, SimError> {
        let regulator = Regulator::new(*controller).map_err(SimError::config("controller"))?;
        let sensor = Sensor::new(*sensor).map_err(SimError::config("sensor"))?;
        let actuator = Actuator::new(*actuator).map_err(SimError::config("actuator"))?;
        settings
            .validate()
            .and_then(|()| settings.check_period(controller.sample_period))
            .map_err(SimError::config("simulation"))?;
        let robot = RobotSim::new(plant, settings.initial_state())?
            .with_integrator(settings.integrator())?
            .with_max_steps(settings.max_steps)?;
        Self::new(regulator, robot, sensor, actuator).with_error_bound(settings.error_bound)
    }

    /// Sampling period `T` (s).
    pub fn period(&self) -> f64 {
        self.regulator.config().sample_period
    }

    /// Time of the next sample (s).
    pub fn time(&self) -> f64 {
        self.k as f64 * self.period()
    }

    /// The regulator.
    pub fn regulator(&self) -> &Regulator<N> {
        &self.regulator
    }
    /// The regulator, e.g. to change the setpoint or gains between samples.
    pub fn regulator_mut(&mut self) -> &mut Regulator<N> {
        &mut self.regulator
    }
    /// The robot simulator.
    pub fn robot(&self) -> &RobotSim<P, N> {
        &self.robot
    }
    /// The robot simulator, e.g. for the brake.
    pub fn robot_mut(&mut self) -> &mut RobotSim<P, N> {
        &mut self.robot
    }
    /// The sensor.
    pub fn sensor(&self) -> &Sensor<N> {
        &self.sensor
    }
    /// The actuator.
    pub fn actuator(&self) -> &Actuator<N> {
        &self.actuator
    }

    /// One sample: measure, (the setpoint of the move, if any), regulate, actuate, then integrate the robot over `T`.
    /// Returns what happened at the sample's time. No heap allocation.
    ///
    /// A position error beyond [`ClosedLoop::error_bound`] at the sample's time gives
    /// [`SimError::Diverged`] before anything is done (the same error again on the next
    /// call). A state that is no longer finite or more integrator steps than the robot's
    /// [`RobotSim::max_steps`] give [`SimError::Diverged`] too, and a set interrupt flag
    /// [`SimError::Interrupted`], from inside the integration: the robot's state is left at
    /// the sample's time, but the regulator, sensor and actuator have taken the sample, so
    /// the run is over (keep what ran). The error's time is counted from `t = 0`.
    pub fn step(&mut self) -> Result<Sample<N>, SimError> {
        let x = self.robot.state();
        let t = self.time();
        let goal = self.regulator.config().setpoint;
        for j in 0..N {
            let e = x.q[j] - goal[j];
            // the state is finite (RobotSim refuses anything else), so is the error
            if e.abs() > self.error_bound {
                return Err(SimError::Diverged {
                    t,
                    joint: j,
                    value: e,
                    cause: crate::error::Divergence::ErrorBound {
                        bound: self.error_bound,
                    },
                });
            }
        }
        let q_measured = self.sensor.measure(&x.q);
        if let Some(a) = &mut self.approach {
            let qd = a.setpoint(self.k, &q_measured)?;
            self.regulator
                .set_setpoint(qd)
                .map_err(SimError::config("controller"))?;
        }
        let setpoint = self.regulator.config().setpoint;
        let out = self.regulator.step_full(&q_measured)?;
        let tau = out.tau;
        let tau_applied = self.actuator.apply(&tau);
        self.robot
            .advance(&tau_applied, self.period())
            .map_err(|e| e.after(t))?;
        self.k += 1;
        Ok(Sample {
            t,
            q: x.q,
            q_measured,
            dq: x.dq,
            setpoint,
            tau,
            tau_applied,
            v: out.v,
            integral: out.integral,
        })
    }

    /// Runs `samples` samples and collects them.
    pub fn run(&mut self, samples: usize) -> Result<Trace<N>, SimError> {
        let mut trace = Trace {
            samples: Vec::with_capacity(samples),
        };
        for _ in 0..samples {
            trace.samples.push(self.step()?);
        }
        Ok(trace)
    }

    /// Runs `samples` samples and returns their metrics, without storing them (constant
    /// memory whatever `samples`). `progress` is called with the samples done every 4096
    /// samples.
    pub fn run_metrics(
        &mut self,
        samples: u64,
        progress: &dyn Fn(u64),
    ) -> Result<Metrics<N>, SimError> {
        let mut acc = MetricsAccumulator::new();
        for k in 0..samples {
            acc.push(&self.step()?);
            if (k + 1) % 4096 == 0 {
                progress(k + 1);
            }
        }
        Ok(acc.finish())
    }
}

/// Samples `0, T, ..., duration` of a run of `duration` (s) at period `T` (s).
pub fn sample_count(duration: f64, period: f64) -> u64 {
    (duration / period).round() as u64 + 1
}

/// Simulates the closed loop for `settings.duration` and returns the trace (samples at
/// `0, T, ..., duration`) and its metrics.
pub fn simulate<P: Plant<N>, const N: usize>(
    controller: &RegulatorConfig<N>,
    plant: P,
    sensor: &SensorConfig,
    actuator: &ActuatorConfig<N>,
    settings: &SimSettings<N>,
) -> Result<SimResult<N>, SimError> {
    let mut cl = ClosedLoop::from_config(controller, plant, sensor, actuator, settings)?;
    let samples = sample_count(settings.duration, cl.period()) as usize;
    let trace = cl.run(samples)?;
    let metrics = Metrics::of(&trace);
    Ok(SimResult { trace, metrics })
}

/// [`simulate`] without the trace: the metrics of the samples at `0, T, ..., duration`,
/// computed as the run goes, in constant memory (the same numbers, to the bit). `progress`
/// is called with the samples done every 4096 samples.
pub fn simulate_metrics<P: Plant<N>, const N: usize>(
    controller: &RegulatorConfig<N>,
    plant: P,
    sensor: &SensorConfig,
    actuator: &ActuatorConfig<N>,
    settings: &SimSettings<N>,
    progress: &dyn Fn(u64),
) -> Result<Metrics<N>, SimError> {
    let mut cl = ClosedLoop::from_config(controller, plant, sensor, actuator, settings)?;
    let samples = sample_count(settings.duration, cl.period());
    cl.run_metrics(samples, progress)
}
