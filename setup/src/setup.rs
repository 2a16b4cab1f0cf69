//! [`Setup`]: a [`Config`] resolved and validated once, and the builders of every part.
//!
//! Everything derived lives here and only here: the regulator (its sample period `T` is the
//! one source of timing for the simulation, the driver and the virtual drive), the arm, the
//! effective sensor and actuator models (with `[can]`, the bus's encoder quantisation,
//! per-mille torque step and one sample of delay, derived from the drives and never written
//! back into the [`Config`]), and the drives resolved to COB-IDs and scalings.

use std::path::{Path, PathBuf};

use ofpid_can::driver::{self, Driver, DriverSettings};
use ofpid_can::telemetry::{TelemetryOptions, TelemetrySender};
use ofpid_can::transport::Transport;
use ofpid_can::virtual_drive::VirtualDrive;
use ofpid_can::{sim, CanConfig, Drive, JointSetup};
use ofpid_core::{Approach, ApproachLimits, Regulator, RegulatorConfig};
use ofpid_plant::{
    ActuatorConfig, ClosedLoop, Metrics, RobotSim, Sensor, SensorConfig, SimError, SimResult,
    SimSettings,
};

use crate::config::{ApproachConfig, Config};
use crate::error::SetupError;
use crate::plant::RobotPlant;

/// Joints of the default robot (the paper's two-link arm).
pub const JOINTS: usize = 2;

/// A configuration of an `N`-joint robot resolved and validated once: what every front end
/// and test builds from.
#[derive(Debug, Clone)]
pub struct Setup<const N: usize = JOINTS> {
    config: Config<N>,
    regulator: Regulator<N>,
    plant: RobotPlant<N>,
    sensor: SensorConfig,
    actuator: ActuatorConfig<N>,
    approach: Option<Approach<N>>,
    /// An ODrive bus's single-precision rounding, applied by the simulation's sensor and
    /// actuator (the virtual drive rounds by itself, on the wire).
    wire: Option<ofpid_plant::FloatWire<N>>,
    can: Option<CanSetup>,
}

/// The `[can]` section resolved: the drives in joint order.
#[derive(Debug, Clone, PartialEq)]
pub struct CanSetup {
    /// The section as written.
    pub config: CanConfig,
    /// Each joint's drive: node id, COB-IDs, PDO layouts, scaling.
    pub joints: Vec<JointSetup>,
}

impl Setup<JOINTS> {
    /// Reads, parses and resolves a configuration file of the two-link arm; errors name the
    /// file.
    pub fn load(path: &Path) -> Result<Self, SetupError> {
        Self::new_in(Config::load(path)?, path.parent()).map_err(|e| e.in_file(path))
    }

    /// Parses and resolves TOML text over the paper preset.
    pub fn parse(text: &str) -> Result<Self, SetupError> {
        Self::new(Config::parse(text)?)
    }
}

impl<const N: usize> Setup<N> {
    /// Validates every section of `config` and derives the parts; the error names the
    /// section and the field. A relative `[plant] urdf` is taken from the working folder.
    pub fn new(config: Config<N>) -> Result<Self, SetupError> {
        Self::new_in(config, None)
    }

    /// [`Setup::new`] for a configuration read from a file in folder `dir`: a relative
    /// `[plant] urdf` path is taken from there.
    pub fn new_in(config: Config<N>, dir: Option<&Path>) -> Result<Self, SetupError> {
        let regulator =
            Regulator::new(config.controller).map_err(SimError::config("controller"))?;
        let plant = RobotPlant::new(&config.plant, dir)?;
        config
            .sensor
            .validate()
            .map_err(SimError::config("sensor"))?;
        config
            .actuator
            .validate()
            .map_err(SimError::config("actuator"))?;
        config
            .simulation
            .validate()
            .map_err(SimError::config("simulation"))?;
        let period = config.controller.sample_period;
        check_timing(&config.simulation, period)?;
        let approach = config
            .approach
            .as_ref()
            .map(|a| resolve_approach(a, &config.controller))
            .transpose()?;
        let (sensor, actuator, wire, can) = match &config.can {
            None => (config.sensor, config.actuator, None, None),
            Some(can) => {
                let mut joints = can.resolve(N, period)?;
                // a URDF's joint limits guard the drives whose position_limits are unset
                if let Some(u) = plant.urdf() {
                    for (s, l) in joints.iter_mut().zip(u.limits()) {
                        if s.position_limits.is_none()
                            && l.lower.is_finite()
                            && l.upper.is_finite()
                            && l.lower < l.upper
                        {
                            s.position_limits = Some((l.lower, l.upper));
                        }
                    }
                }
                // the drives' own torque limit 0x6072, as a second limit inside the drive
                if let Some(limit) = &config.controller.torque_limit {
                    for (j, s) in joints.iter_mut().enumerate() {
                        s.set_torque_limit(limit[j]);
                    }
                    ofpid_can::config::check_model_torque_limits(limit.as_slice(), &joints)?;
                }
                // A bus quantises positions to encoder counts and torques to per mille of
                // rated torque, with one sample of delay: simulate exactly that.
                let (sensor, actuator) =
                    sim::bus_models(can, period, &config.sensor, &config.actuator)?;
                let wire = sim::float_wire::<N>(can, &joints);
                let can = CanSetup {
                    config: can.clone(),
                    joints,
                };
                (sensor, actuator, wire, Some(can))
            }
        };
        Ok(Setup {
            config,
            regulator,
            plant,
            sensor,
            actuator,
            approach,
            wire,
            can,
        })
    }

    /// The configuration as written (no derived values).
    pub fn config(&self) -> &Config<N> {
        &self.config
    }

    /// The regulator's settings.
    pub fn controller(&self) -> &RegulatorConfig<N> {
        &self.config.controller
    }

    /// The sample period `T` (s): the one period of the simulation, the driver and the
    /// virtual drive.
    pub fn period(&self) -> f64 {
        self.config.controller.sample_period
    }

    /// A fresh regulator (sample k = 0).
    pub fn regulator(&self) -> Regulator<N> {
        self.regulator.clone()
    }

    /// The robot: the paper's arm or the URDF chain.
    pub fn plant(&self) -> &RobotPlant<N> {
        &self.plant
    }

    /// The sensor model the simulation uses: `[sensor]`, with the bus's encoder with `[can]`.
    pub fn sensor(&self) -> &SensorConfig {
        &self.sensor
    }

    /// The actuator model the simulation uses: `[actuator]`, or the bus's with `[can]`.
    pub fn actuator(&self) -> &ActuatorConfig<N> {
        &self.actuator
    }

    /// The move from the first measured position to `q_d` (`[approach]`), not yet planned;
    /// `None`: the paper's step to `q_d`. The closed loop and the driver both run it.
    pub fn approach(&self) -> Option<&Approach<N>> {
        self.approach.as_ref()
    }

    /// Duration, initial state and integrator.
    pub fn simulation(&self) -> &SimSettings<N> {
        &self.config.simulation
    }

    /// Samples of a run of `duration` (s, default the configured one): t = 0, T, ...,
    /// duration. At least 2 (a duration below `T` is refused by [`Setup::new`]).
    pub fn samples(&self, duration: Option<f64>) -> u64 {
        let d = duration.unwrap_or(self.config.simulation.duration);
        (d / self.period()).round() as u64 + 1
    }

    /// The arm at the configured initial state, integrated with the configured integrator
    /// (`[simulation] integrator`, with its `tolerance` or `substep`) and at most
    /// `[simulation] max_steps` integrator steps per sample period.
    pub fn robot(&self) -> RobotSim<RobotPlant<N>, N> {
        let s = &self.config.simulation;
        RobotSim::new(self.plant.clone(), s.initial_state())
            .and_then(|r| r.with_integrator(s.integrator()))
            .and_then(|r| r.with_max_steps(s.max_steps))
            // all were validated in `new`
            .expect("validated initial state, integrator and max_steps")
    }

    /// The closed loop at t = 0 with measurement noise amplitude `noise` (rad) instead of
    /// the configured one (the noise-free and noisy cases of the paper).
    pub fn closed_loop(&self, noise: f64) -> Result<ClosedLoop<RobotPlant<N>, N>, SimError> {
        let sensor = SensorConfig {
            noise,
            ..self.sensor
        };
        let mut sensor = Sensor::new(sensor).map_err(SimError::config("sensor"))?;
        let mut actuator =
            ofpid_plant::Actuator::new(self.actuator).map_err(SimError::config("actuator"))?;
        if let Some(w) = self.wire {
            // what an ODrive bus rounds to f32, as the virtual drive and the driver do
            sensor = sensor.with_float_wire(w);
            actuator = actuator.with_float_wire(w);
        }
        let cl = ClosedLoop::new(self.regulator(), self.robot(), sensor, actuator)
            .with_error_bound(self.config.simulation.error_bound)?;
        // the same move as the driver's (`Setup::driver`), planned from the first measurement
        Ok(match self.approach {
            Some(a) => cl.with_approach(a),
            None => cl,
        })
    }

    /// Simulates the closed loop with noise amplitude `noise` (rad) for `duration` (s,
    /// default the configured one): samples at t = 0, T, ..., duration, and their metrics.
    pub fn simulate(&self, noise: f64, duration: Option<f64>) -> Result<SimResult<N>, SimError> {
        // the same closed loop as `closed_loop`, run and kept whole
        let trace = self
            .closed_loop(noise)?
            .run(self.samples(duration) as usize)?;
        let metrics = Metrics::of(&trace);
        Ok(SimResult { trace, metrics })
    }

    /// The drives, or an error saying that `what` needs them.
    pub fn can(&self, what: &'static str) -> Result<&CanSetup, SetupError> {
        self.can.as_ref().ok_or(SetupError::NoCan(what))
    }

    /// Checks that the setup may drive hardware: a `[can]` section, and a per-joint
    /// `controller.torque_limit` (N m) that every drive can command (safety).
    pub fn check_drivable(&self) -> Result<&CanSetup, SetupError> {
        let can = self.can("`ofpid drive` needs the drives")?;
        driver::check_torque_limit(self.config.controller.torque_limit.as_ref(), &can.joints)?;
        Ok(can)
    }

    /// The driver's timing and safety settings, derived from the regulator's `T` and
    /// `[can]`; `duration` (s) ends the run after the samples 0, T, ..., duration.
    pub fn driver_settings(
        &self,
        lockstep: bool,
        duration: Option<f64>,
    ) -> Result<DriverSettings, SetupError> {
        let can = self.can("the driver needs the drives")?;
        Ok(DriverSettings::new(
            &can.config,
            self.period(),
            lockstep,
            duration,
        )?)
    }

    /// CAN IDs the driver receives (kernel filter of its socket).
    pub fn driver_receive_ids(&self) -> Result<Vec<u16>, SetupError> {
        let can = self.can("the driver needs the drives")?;
        Ok(driver::receive_ids(
            &Drive::for_joints::<N>(&can.joints)?,
            can.config.sync_id,
        ))
    }

    /// The telemetry of a driver run on `iface`: candump log and CSV files.
    pub fn telemetry_options(
        &self,
        iface: &str,
        log: Option<PathBuf>,
        csv: Option<PathBuf>,
    ) -> TelemetryOptions {
        TelemetryOptions {
            iface: iface.into(),
            log,
            csv,
            period: self.period(),
            print_events: true,
            protocol: self
                .can
                .as_ref()
                .map_or_else(Default::default, |c| c.config.protocol),
            joint_names: self
                .can
                .as_ref()
                .map(|c| c.config.joint_names())
                .unwrap_or_default(),
        }
    }

    /// The driver over `transport` (filtered to [`Setup::driver_receive_ids`]), after
    /// [`Setup::check_drivable`].
    pub fn driver<T: Transport>(
        &self,
        transport: T,
        settings: DriverSettings,
        telemetry: TelemetrySender<N>,
    ) -> Result<Driver<T, Drive, N>, SetupError> {
        let can = self.check_drivable()?;
        let driver = Driver::new(
            transport,
            Drive::for_joints::<N>(&can.joints)?,
            self.regulator(),
            settings,
            telemetry,
        )?;
        // the same move as the simulation's (`Setup::closed_loop`)
        Ok(match self.approach {
            Some(a) => driver.with_approach(a),
            None => driver,
        })
    }

    /// CAN IDs the virtual drive receives.
    pub fn virtual_drive_receive_ids(&self) -> Result<Vec<u16>, SetupError> {
        let can = self.can("the virtual drive emulates the drives")?;
        Ok(VirtualDrive::<
            RobotPlant<N>,
            ofpid_can::transport::SocketTransport,
            N,
        >::receive_ids(&can.joints, can.config.sync_id))
    }

    /// The drives emulated over `transport` with the configured arm and sensor: one period
    /// per SYNC (lock-step), or with the wall clock (`realtime`).
    pub fn virtual_drive<T: Transport>(
        &self,
        transport: T,
        realtime: bool,
    ) -> Result<VirtualDrive<RobotPlant<N>, T, N>, SetupError> {
        let can = self.can("the virtual drive emulates the drives")?;
        let sensor = Sensor::new(self.sensor).map_err(SimError::config("sensor"))?;
        VirtualDrive::new(
            transport,
            &can.joints,
            self.robot(),
            sensor,
            self.period(),
            can.config.sync_id,
            realtime,
        )
        .map_err(SetupError::VirtualDrive)
    }
}

/// `[approach]` against the regulator: one finite, positive limit per joint; the move ends
/// at the regulator's `q_d` and is sampled at its `T`.
fn resolve_approach<const N: usize>(
    a: &ApproachConfig,
    controller: &RegulatorConfig<N>,
) -> Result<Approach<N>, SetupError> {
    let vector = |field, v: &[f64]| crate::error::joint_vector::<N>("approach", field, v);
    let limits = ApproachLimits::new(
        vector("velocity", &a.velocity)?,
        vector("acceleration", &a.acceleration)?,
    )
    .map_err(SimError::config("approach"))?;
    // the controller was validated first: its setpoint and period are finite
    Ok(
        Approach::new(limits, controller.setpoint, controller.sample_period)
            .map_err(SimError::config("controller"))?,
    )
}

/// The most samples one run may have: sample times `k T` stay exact integers times `T`.
pub const MAX_SAMPLES: f64 = 9.007_199_254_740_992e15; // 2^53

/// `[simulation]` against the regulator's period `T` (s): a run has at least one period, the
/// integration substep is at most `T`, and the samples can be counted.
fn check_timing<const N: usize>(sim: &SimSettings<N>, period: f64) -> Result<(), SetupError> {
    let refuse = |field, value, reason| {
        SetupError::Section(SimError::Config {
            section: "simulation",
            error: ofpid_core::ConfigError {
                field,
                joint: None,
                value,
                reason,
            },
        })
    };
    if sim.duration < period {
        return Err(refuse(
            "duration",
            sim.duration,
            "shorter than one sample period (controller.sample_period): a run needs at least two samples",
        ));
    }
    if sim.duration / period >= MAX_SAMPLES {
        return Err(refuse(
            "duration",
            sim.duration,
            "more than 2^53 sample periods: the sample count and times would no longer be exact",
        ));
    }
    // the substep at most T, and (fixed-rk4) at least T / max_steps
    sim.check_period(period)
        .map_err(|error| SetupError::Section(SimError::config("simulation")(error)))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use ofpid_plant::ArmParams;

    fn example() -> String {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/arm2-cia402.toml");
        std::fs::read_to_string(p).unwrap()
    }

    #[test]
    fn empty_file_is_the_paper_preset() {
        let s = Setup::parse("").unwrap();
        assert_eq!(*s.controller(), RegulatorConfig::paper());
        assert_eq!(s.config().plant, ArmParams::paper().into());
        assert!(s.can("test").is_err());
    }

    #[test]
    fn round_trip() {
        let mut c = Config::parse("").unwrap();
        c.sensor.noise = 0.01;
        assert_eq!(Config::parse(&c.to_toml()).unwrap(), c);
    }

    #[test]
    fn errors_name_section_field_and_reason() {
        let base = Config::parse("").unwrap().to_toml();
        let cases = [
            (
                base.replace("theta3 = 0.102", "theta3 = \"heavy\""),
                "[plant] theta3",
                "invalid type",
            ),
            (
                base.replace("theta3 = 0.102", "theta3 = -0.102"),
                "[plant] theta3",
                "must be finite and > 0",
            ),
            (
                base.replace("theta3 = 0.102", "theta33 = 0.102"),
                "theta33",
                "unknown field",
            ),
            (
                base.replace("lambda = 1.0", "lambda = 0.0"),
                "[controller] lambda",
                "> 0",
            ),
            (
                base.replace("kd = [20.0, 15.0]", "kd = [20.0]"),
                "[controller] kd",
                "",
            ),
            (
                base.replace("duration = 10.0", "duration = -1.0"),
                "[simulation] duration",
                "> 0",
            ),
            (
                format!("{base}\n[sensors]\nnoise = 1.0\n"),
                "sensors",
                "unknown field",
            ),
        ];
        for (text, field, reason) in cases {
            let e = Setup::parse(&text).unwrap_err().to_string();
            assert!(
                e.contains(field) && e.contains(reason),
                "want {field:?} / {reason:?} in: {e}"
            );
        }
    }

    #[test]
    fn the_bus_models_are_derived_not_written_back() {
        let text = example();
        let s = Setup::parse(&text).unwrap();
        let can = s.can("test").unwrap();
        // derived: the encoder and the per-mille step of the drives, one sample of delay
        assert_eq!(
            s.sensor().counts_per_rad,
            Some(can.joints[0].scaling.counts_per_rad)
        );
        assert_eq!(s.actuator().delay_samples, 1);
        assert_eq!(
            s.actuator().torque_step.unwrap()[1],
            can.joints[1].scaling.nm_per_permille
        );
        // ... and the configuration stays as written: written out and read back, it
        // resolves to the same setup
        assert_eq!(s.config().sensor.counts_per_rad, None);
        assert_eq!(s.config().actuator, Config::parse("").unwrap().actuator);
        let again = Setup::parse(&s.config().to_toml()).unwrap();
        assert_eq!(again.config(), s.config());
        assert_eq!(again.sensor(), s.sensor());
        assert_eq!(again.actuator(), s.actuator());
    }

    #[test]
    fn the_driver_runs_at_the_regulators_period() {
        let text = example().replace("sample_period = 0.001", "sample_period = 0.002");
        let s = Setup::parse(&text).unwrap();
        assert_eq!(s.period(), 0.002);
        let d = s.driver_settings(true, Some(1.0)).unwrap();
        assert_eq!(d.period_ns, 2_000_000);
        assert_eq!(d.samples, Some(501));
        assert_eq!(s.telemetry_options("vcan0", None, None).period, 0.002);
    }

    #[test]
    fn commands_that_need_the_drives_say_so() {
        let s = Setup::parse("").unwrap();
        let e = s.check_drivable().unwrap_err().to_string();
        assert!(e.contains("[can] section missing"), "{e}");
        let e = s.driver_settings(false, None).unwrap_err().to_string();
        assert!(e.contains("[can] section missing"), "{e}");
    }

    #[test]
    fn hardware_needs_a_torque_limit() {
        let text = example();
        let line = text
            .lines()
            .find(|l| l.trim_start().starts_with("torque_limit"))
            .unwrap()
            .to_string();
        let s = Setup::parse(&text.replace(&line, "")).unwrap();
        let e = s.check_drivable().unwrap_err().to_string();
        assert!(e.contains("controller.torque_limit: required"), "{e}");
        // the simulation does not need one
        assert!(s.simulate(0.0, Some(0.01)).is_ok());
    }

    #[test]
    fn runs_shorter_than_a_period_or_substeps_longer_are_refused() {
        for (set, want) in [
            (
                "duration = 1e-9",
                "[simulation] duration = 0.000000001: shorter than one sample period",
            ),
            (
                "duration = 1e20",
                "[simulation] duration = 100000000000000000000: more than 2^53",
            ),
            (
                "substep = 0.01",
                "[simulation] substep = 0.01: longer than the sample period",
            ),
            (
                "integrator = \"fixed-rk4\"\nsubstep = 1e-9",
                "[simulation] substep = 0.000000001: shorter than sample_period / max_steps",
            ),
            (
                "integrator = \"fixed-rk4\"\nsubstep = 1e-6\nmax_steps = 999",
                "[simulation] substep = 0.000001: shorter than sample_period / max_steps",
            ),
            (
                "max_steps = 0",
                "[simulation] max_steps = 0: must be a whole number > 0",
            ),
            (
                "error_bound = -1",
                "[simulation] error_bound = -1: must be finite and > 0",
            ),
            ("max_steps = -1", "max_steps"),
        ] {
            let e = Setup::parse(&format!("[simulation]\n{set}\n"))
                .unwrap_err()
                .to_string();
            assert!(e.contains(want), "{set}: {e}");
        }
        // the adaptive integrator ignores the substep, so a short one is no refusal there
        Setup::parse("[simulation]\nsubstep = 1e-9\n").unwrap();
        // the divergence settings reach the robot and the closed loop
        let s = Setup::parse("[simulation]\nmax_steps = 1234\nerror_bound = 5.0\n").unwrap();
        assert_eq!(s.robot().max_steps(), Some(1234));
        assert_eq!(s.closed_loop(0.0).unwrap().error_bound(), 5.0);
        let s = Setup::parse("[simulation]\nduration = 0.001\nsubstep = 0.001\n").unwrap();
        assert_eq!(s.samples(None), 2);
        assert_eq!(s.samples(Some(10.0)), 10_001);
    }

    #[test]
    fn the_integrator_setting_reaches_the_robot() {
        use ofpid_plant::Integrator;
        let s = Setup::parse("").unwrap();
        assert_eq!(
            s.robot().integrator(),
            Integrator::Adaptive {
                tolerance: ofpid_plant::DEFAULT_TOLERANCE
            }
        );
        let s = Setup::parse("[simulation]\ntolerance = 1e-12\n").unwrap();
        assert_eq!(
            s.robot().integrator(),
            Integrator::Adaptive { tolerance: 1e-12 }
        );
        let s = Setup::parse("[simulation]\nintegrator = \"fixed-rk4\"\nsubstep = 5e-6\n").unwrap();
        assert_eq!(
            s.robot().integrator(),
            Integrator::FixedRk4 { substep: 5e-6 }
        );
        for (set, want) in [
            (
                "integrator = \"euler\"",
                "unknown variant `euler`, expected `adaptive` or `fixed-rk4`",
            ),
            (
                "tolerance = 0.0",
                "[simulation] tolerance = 0: must be finite and > 0",
            ),
            (
                "tolerance = -1e-9",
                "[simulation] tolerance = -0.000000001: must be finite and > 0",
            ),
        ] {
            let e = Setup::parse(&format!("[simulation]\n{set}\n"))
                .unwrap_err()
                .to_string();
            assert!(e.contains(want), "{set}: {e}");
        }
    }

    #[test]
    fn approach_errors_name_the_field_and_the_joint_count() {
        for (set, want) in [
            (
                "velocity = [1.0, 2.0, 3.0]\nacceleration = [1.0, 1.0]",
                "[approach] velocity: 3 values given, expected 2: one per joint, and the robot has 2 joints",
            ),
            (
                "velocity = [1.0, 1.0]\nacceleration = [1.0]",
                "[approach] acceleration: 1 value given, expected 2",
            ),
            (
                "velocity = [1.0, 0.0]\nacceleration = [1.0, 1.0]",
                "[approach] velocity[1] = 0: must be finite and > 0",
            ),
            (
                "velocity = [1.0, 1.0]\nacceleration = [-2.0, 1.0]",
                "[approach] acceleration[0] = -2: must be finite and > 0",
            ),
            ("velocity = [1.0, 1.0]", "missing field `acceleration`"),
        ] {
            let e = Setup::parse(&format!("[approach]\n{set}\n"))
                .unwrap_err()
                .to_string();
            assert!(e.contains(want), "{set}: {e}");
        }
        // absent: the paper's step, as before
        assert!(Setup::parse("").unwrap().approach().is_none());
        assert!(Setup::parse("")
            .unwrap()
            .closed_loop(0.0)
            .unwrap()
            .approach()
            .is_none());
    }

    /// The simulation runs the move of `[approach]`: each sample's setpoint is the profile
    /// planned from the first measurement, evaluated at k T, and q_d from its end on.
    #[test]
    fn the_closed_loop_follows_the_move_from_the_first_measurement() {
        let s = Setup::parse(
            "[simulation]\ninitial_q = [0.3, -0.2]\nduration = 2.0\n\
             [approach]\nvelocity = [1.0, 2.0]\nacceleration = [2.0, 4.0]\n",
        )
        .unwrap();
        let a = s.approach().unwrap();
        let qd = s.controller().setpoint;
        assert_eq!(a.target(), &qd);
        let mut cl = s.closed_loop(0.0).unwrap();
        let first = cl.step().unwrap();
        assert_eq!(first.setpoint, first.q_measured);
        let profile = *cl.approach().unwrap().profile().unwrap();
        assert_eq!(profile.start(), &first.q_measured);
        let end = profile.samples(s.period());
        assert!(end > 100 && end < 2000, "{end}");
        for k in 1..=end + 10 {
            let x = cl.step().unwrap();
            assert_eq!(x.setpoint, profile.at(k as f64 * s.period()));
            assert_eq!(x.setpoint == qd, k >= end, "k {k}");
        }
        // the move is gentler than the paper's step: the same run without it peaks higher
        let with = s.simulate(0.0, Some(2.0)).unwrap().metrics.peak_torque;
        let step = Setup::parse("[simulation]\ninitial_q = [0.3, -0.2]\n")
            .unwrap()
            .simulate(0.0, Some(2.0))
            .unwrap()
            .metrics
            .peak_torque;
        assert!(with[0] < step[0] && with[1] < step[1], "{with} vs {step}");
    }

    #[test]
    fn the_example_moves_to_the_setpoint_and_the_paper_presets_do_not() {
        let s = Setup::parse(&example()).unwrap();
        let a = s.approach().expect("the example has [approach]");
        assert_eq!(a.limits().velocity().as_slice(), [2.0, 2.0]);
        assert_eq!(a.limits().acceleration().as_slice(), [4.0, 4.0]);
        for p in [crate::Preset::Paper, crate::Preset::PaperKp150] {
            assert!(Setup::new(p.config()).unwrap().approach().is_none());
            // ... and the commented preset shows where to set it
            assert!(p.to_toml().contains("# [approach] (not set)\n# velocity: "));
        }
    }

    #[test]
    fn file_errors_name_the_file() {
        let dir = std::env::temp_dir().join(format!("ofpid-setup-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("bad.toml");
        std::fs::write(&p, "[controller]\nlambda = 0.0\n").unwrap();
        let e = Setup::load(&p).unwrap_err().to_string();
        assert!(e.starts_with(&p.display().to_string()), "{e}");
        let e = Setup::load(&dir.join("missing.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("missing.toml: cannot read"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    fn plant_data(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../plant-model/data")
            .join(name)
    }

    /// A 4-joint configuration of `plant-model/data/spatial4.urdf`.
    fn spatial4(extra: &str) -> String {
        format!(
            "[plant]\nurdf = {:?}\ncoulomb = false\n{extra}\n\
             [controller]\nsetpoint = [0.3, -0.2, 0.4, 0.1]\nkp = [40.0, 40.0, 20.0, 10.0]\n\
             ki = [20.0, 20.0, 10.0, 5.0]\nkd = [8.0, 8.0, 4.0, 2.0]\na = [50.0, 50.0, 50.0, 50.0]\n\
             b = [50.0, 50.0, 50.0, 50.0]\n\
             [simulation]\nduration = 0.5\ninitial_q = [0.0, 0.0, 0.0, 0.0]\ninitial_dq = [0.0, 0.0, 0.0, 0.0]\n",
            plant_data("spatial4.urdf").display().to_string()
        )
    }

    #[test]
    fn the_joint_count_comes_from_the_per_joint_arrays() {
        let text = spatial4("");
        assert_eq!(crate::joint_count(2, &text, &[]).unwrap(), 4);
        assert_eq!(
            crate::joint_count(2, "[controller]\nlambda = 0.5\n", &[]).unwrap(),
            2
        );
        let c = Config::<4>::parse_joints(&crate::Preset::Paper.config(), &text, &[]).unwrap();
        let s = Setup::new(c).unwrap();
        assert!(s.plant().urdf().is_some());
        // the 4-joint chain moves towards its setpoint
        let r = s.simulate(0.0, None).unwrap();
        let last = r.trace.samples.last().unwrap();
        let start = s.controller().setpoint.norm();
        assert!(
            (last.q - s.controller().setpoint).norm() < 0.5 * start,
            "{}",
            last.q
        );
        // arrays that disagree name both
        let e = crate::joint_count(
            2,
            &text.replace("kd = [8.0, 8.0, 4.0, 2.0]", "kd = [8.0, 8.0]"),
            &[],
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("[controller] kd: 2 values given, expected 4")
                && e.contains("controller.setpoint gives 4 joints"),
            "{e}"
        );
        // more than 12 joints is refused
        let e = crate::joint_count(2, "[controller]\nsetpoint = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]\n", &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("1 to 12 joints"), "{e}");
    }

    #[test]
    fn the_urdfs_joint_limits_guard_the_drives_without_their_own() {
        let mut text = spatial4("");
        text.push_str("\n[can]\nsync_id = 0x080\n");
        for node in 1..=4 {
            text.push_str(&format!("\n[[can.joints]]\nnode_id = {node}\ncounts_per_rev = 4096\ngear_ratio = 10.0\nrated_torque = 1.0\n"));
            if node == 2 {
                text.push_str("position_limits = [-1.0, 1.0]\n");
            }
        }
        let c = Config::<4>::parse_joints(&crate::Preset::Paper.config(), &text, &[]).unwrap();
        let s = Setup::new(c).unwrap();
        let limits: Vec<_> = s
            .can("test")
            .unwrap()
            .joints
            .iter()
            .map(|j| j.position_limits)
            .collect();
        // j1 from the URDF, j2 its own, j3 continuous (none), j4 from the URDF
        assert_eq!(
            limits,
            [
                Some((-2.9, 2.9)),
                Some((-1.0, 1.0)),
                None,
                Some((-2.0, 2.0))
            ]
        );
    }

    #[test]
    fn urdf_errors_name_the_file_and_the_count() {
        // the URDF has 4 joints, the arrays 3
        let text = spatial4("")
            .replace("[0.3, -0.2, 0.4, 0.1]", "[0.3, -0.2, 0.4]")
            .replace(", 10.0]", "]")
            .replace(", 5.0]", "]")
            .replace(", 2.0]", "]")
            .replace("[50.0, 50.0, 50.0, 50.0]", "[50.0, 50.0, 50.0]")
            .replace("[0.0, 0.0, 0.0, 0.0]", "[0.0, 0.0, 0.0]");
        let c = Config::<3>::parse_joints(&crate::Preset::Paper.config(), &text, &[]).unwrap();
        let e = Setup::new(c).unwrap_err().to_string();
        assert!(
            e.contains("spatial4.urdf: the chain has 4 moving joints") && e.contains("arrays 3"),
            "{e}"
        );
        // a 4-joint file without a URDF: the arm has 2 joints
        let text = spatial4("").replace("urdf = ", "# urdf = ");
        let c = Config::<4>::parse_joints(&crate::Preset::Paper.config(), &text, &[]).unwrap();
        let e = Setup::new(c).unwrap_err().to_string();
        assert!(e.contains("4 joints, the paper's two-link arm 2"), "{e}");
        // a missing file
        let text = spatial4("").replace("spatial4.urdf", "nothing.urdf");
        let c = Config::<4>::parse_joints(&crate::Preset::Paper.config(), &text, &[]).unwrap();
        let e = Setup::new(c).unwrap_err().to_string();
        assert!(
            e.contains("nothing.urdf") && e.contains("cannot read"),
            "{e}"
        );
        // the arm's parameters beside a URDF, or URDF overrides without one
        let e = Config::parse("[plant]\nurdf = \"a.urdf\"\ntheta3 = 1.0\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("[plant] theta3") && e.contains("meaningless beside `urdf`"),
            "{e}"
        );
        let e = Config::parse("[plant]\ndamping = [1.0, 1.0]\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("[plant] damping") && e.contains("only with `urdf`"),
            "{e}"
        );
        // an override of the wrong length
        let c =
            Config::<4>::parse_joints(&crate::Preset::Paper.config(), &spatial4(""), &[]).unwrap();
        let mut c2 = c.clone();
        c2.plant.damping = Some(vec![1.0; 3]);
        let e = Setup::new(c2).unwrap_err().to_string();
        assert!(
            e.contains("[plant] damping: 3 values given, expected 4"),
            "{e}"
        );
        let mut c3 = c;
        c3.plant.friction = Some(vec![-1.0; 4]);
        assert!(Setup::new(c3).is_err());
    }

    #[test]
    fn the_arm_as_a_urdf_gives_the_arms_trajectory() {
        // Table I's arm without Coulomb friction (a URDF's friction is symmetric), both ways
        let arm = Setup::parse("[plant]\ncoulomb = false\n[simulation]\nduration = 1.0\n").unwrap();
        let text = format!(
            "[plant]\nurdf = {:?}\ncoulomb = false\n[simulation]\nduration = 1.0\n",
            plant_data("arm2.urdf").display().to_string()
        );
        let urdf = Setup::parse(&text).unwrap();
        assert!(urdf.plant().urdf().is_some() && arm.plant().arm_params().is_some());
        let (a, u) = (
            arm.simulate(0.0, None).unwrap(),
            urdf.simulate(0.0, None).unwrap(),
        );
        assert_eq!(a.trace.samples.len(), u.trace.samples.len());
        let mut worst = 0.0f64;
        for (x, y) in a.trace.samples.iter().zip(&u.trace.samples) {
            worst = worst
                .max((x.q - y.q).abs().max())
                .max((x.tau - y.tau).abs().max() * 1e-3);
        }
        assert!(worst < 1e-9, "arm vs arm2.urdf: {worst}");
        assert!(
            a.trace.samples.last().unwrap().q.norm() > 1.0,
            "the arm moved"
        );
    }

    #[test]
    fn a_relative_urdf_is_found_beside_the_file() {
        let dir = std::env::temp_dir().join(format!("ofpid-urdf-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::copy(plant_data("spatial4.urdf"), dir.join("robot.urdf")).unwrap();
        let text = spatial4("").replace(
            &plant_data("spatial4.urdf").display().to_string(),
            "robot.urdf",
        );
        std::fs::write(dir.join("robot.toml"), &text).unwrap();
        let c =
            Config::<4>::load_joints(&crate::Preset::Paper.config(), &dir.join("robot.toml"), &[])
                .unwrap();
        assert!(Setup::new_in(c.clone(), Some(&dir)).is_ok());
        // from elsewhere, the relative name is not found
        assert!(Setup::new_in(c, Some(Path::new("/"))).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
