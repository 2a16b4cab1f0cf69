//! `OfpidArm2`: the paper's two-link arm (`ofpid-plant`, Table I) as an FMI 2.0
//! Co-Simulation slave.
//!
//! Variables (`i` = 1, 2):
//!
//! | name | causality | variability | unit |
//! |---|---|---|---|
//! | `tau[i]` applied torque | input | continuous | N.m |
//! | `q[i]` position | output | continuous | rad |
//! | `qdot[i]` velocity | output | continuous | rad/s |
//! | `q_meas[i]` measured position (noise) | output | discrete | rad |
//! | `theta1` .. `theta9` (Table I), `coulomb` | parameter | fixed | kg.m2, N.m, N.m.s/rad, - |
//! | `noise` amplitude, `seed` | parameter | fixed | rad, - |
//! | `q0[i]`, `qdot0[i]` initial state, `substep` | parameter | fixed | rad, rad/s, s |
//!
//! `fmi2DoStep(t, h)` integrates over any `h` with `tau` held ([`ofpid_plant::RobotSim::advance`],
//! RK4 substeps of at most `substep`, exact stiction). No output depends directly on an input.
//! `q_meas` is drawn once per communication point (after initialisation and after every
//! step) by the seeded sensor of `ofpid-plant`, so with communication step `T` it sees the
//! same noise sequence as the in-process closed loop with the same seed.

use crate::bytes::{Reader, Writer};
use crate::model::{DefaultExperiment, Model, ModelInfo, Phase};
use crate::variables::{real, real_out, Causality, Kind, TableBuilder, Variability, Variable};
use ofpid_core::{ConfigError, Vector};
use ofpid_plant::{ArmParams, ArmSim, PlantState, Sensor, SensorConfig, DEFAULT_SUBSTEP};

/// Model identifier and shared library name.
pub const MODEL_IDENTIFIER: &str = "OfpidArm2";

type V2 = Vector<2>;

/// Which arm value a variable is (joint indices 0-based).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[allow(missing_docs)]
pub enum Key {
    Tau(usize),
    Q(usize),
    Qdot(usize),
    QMeas(usize),
    Theta(usize),
    Theta8Negative,
    Coulomb,
    Noise,
    Seed,
    Q0(usize),
    Qdot0(usize),
    Substep,
}

fn theta_get(p: &ArmParams, i: usize) -> f64 {
    [
        p.theta1,
        p.theta2,
        p.theta3,
        p.theta4,
        p.theta5,
        p.theta6,
        p.theta7,
        p.theta8_positive,
        p.theta9,
    ][i]
}

fn theta_set(p: &mut ArmParams, i: usize, v: f64) {
    let slot = match i {
        0 => &mut p.theta1,
        1 => &mut p.theta2,
        2 => &mut p.theta3,
        3 => &mut p.theta4,
        4 => &mut p.theta5,
        5 => &mut p.theta6,
        6 => &mut p.theta7,
        7 => &mut p.theta8_positive,
        _ => &mut p.theta9,
    };
    *slot = v;
}

/// Names, units and descriptions of `theta1..theta9` (`theta8` is its positive level).
const THETAS: [(&str, &str, &str); 9] = [
    ("theta1", "kg.m2", "Inertia t1 (kg m^2)"),
    ("theta2", "kg.m2", "Coupling inertia t2 (kg m^2)"),
    ("theta3", "kg.m2", "Link-2 inertia t3 (kg m^2)"),
    ("theta4", "N.m", "Gravity coefficient of joint 1, t4 (N m)"),
    ("theta5", "N.m", "Gravity coefficient of link 2, t5 (N m)"),
    (
        "theta6",
        "N.m.s/rad",
        "Viscous friction of joint 1, t6 (N m s/rad)",
    ),
    (
        "theta7",
        "N.m.s/rad",
        "Viscous friction of joint 2, t7 (N m s/rad)",
    ),
    (
        "theta8",
        "N.m",
        "Coulomb level of joint 1 while q1' > 0, t8 (N m)",
    ),
    ("theta9", "N.m", "Coulomb level of joint 2, t9 (N m)"),
];

/// The arm's variable table.
pub fn variables() -> Vec<Variable<Key>> {
    use Causality::*;
    use Variability::*;
    let p = ArmParams::paper();
    let s = SensorConfig::default();
    let mut t = TableBuilder::default();
    for j in 0..2 {
        t.push(
            format!("tau[{}]", j + 1),
            format!(
                "Torque applied to joint {} (N m), held over the step",
                j + 1
            ),
            Input,
            Continuous,
            real(Some("N.m"), 0.0),
            Key::Tau(j),
        );
    }
    let q: Vec<u32> = (0..2)
        .map(|j| {
            t.push(
                format!("q[{}]", j + 1),
                format!("Position of joint {} (rad)", j + 1),
                Output,
                Continuous,
                real_out(Some("rad")),
                Key::Q(j),
            )
        })
        .collect();
    let qdot: Vec<u32> = (0..2)
        .map(|j| {
            t.push(
                format!("qdot[{}]", j + 1),
                format!("Velocity of joint {} (rad/s)", j + 1),
                Output,
                Continuous,
                real_out(Some("rad/s")),
                Key::Qdot(j),
            )
        })
        .collect();
    let qm: Vec<u32> = (0..2)
        .map(|j| {
            t.push(
                format!("q_meas[{}]", j + 1),
                format!("Measured position of joint {} with uniform noise of amplitude 'noise' (rad), drawn at each communication point", j + 1),
                Output,
                Discrete,
                real_out(Some("rad")),
                Key::QMeas(j),
            )
        })
        .collect();
    for (i, (name, unit, desc)) in THETAS.iter().enumerate() {
        t.push(
            *name,
            format!("{desc}, Table I"),
            Parameter,
            Fixed,
            real(Some(unit), theta_get(&p, i)),
            Key::Theta(i),
        );
    }
    t.push(
        "theta8_negative",
        "Coulomb level of joint 1 while q1' < 0, t8 (N m), Table I",
        Parameter,
        Fixed,
        real(Some("N.m"), p.theta8_negative),
        Key::Theta8Negative,
    );
    t.push(
        "coulomb",
        "Simulate Coulomb friction (theta8, theta9) with stiction",
        Parameter,
        Fixed,
        Kind::Boolean {
            start: Some(p.coulomb),
        },
        Key::Coulomb,
    );
    let noise = t.push(
        "noise",
        "Amplitude of the uniform noise on q_meas (rad); 0 = none",
        Parameter,
        Fixed,
        real(Some("rad"), s.noise),
        Key::Noise,
    );
    let seed = t.push(
        "seed",
        "Seed of the noise generator (>= 0)",
        Parameter,
        Fixed,
        Kind::Integer {
            start: Some(s.seed as i32),
            min: Some(0),
        },
        Key::Seed,
    );
    let q0: Vec<u32> = (0..2)
        .map(|j| {
            t.push(
                format!("q0[{}]", j + 1),
                format!("Initial position of joint {} (rad)", j + 1),
                Parameter,
                Fixed,
                real(Some("rad"), 0.0),
                Key::Q0(j),
            )
        })
        .collect();
    let qdot0: Vec<u32> = (0..2)
        .map(|j| {
            t.push(
                format!("qdot0[{}]", j + 1),
                format!("Initial velocity of joint {} (rad/s)", j + 1),
                Parameter,
                Fixed,
                real(Some("rad/s"), 0.0),
                Key::Qdot0(j),
            )
        })
        .collect();
    t.push(
        "substep",
        "Largest RK4 substep inside a communication step (s)",
        Parameter,
        Fixed,
        real(Some("s"), DEFAULT_SUBSTEP),
        Key::Substep,
    );
    for j in 0..2 {
        t.depends(q[j], &[], &[q0[j]]);
        t.depends(qdot[j], &[], &[qdot0[j]]);
        t.depends(qm[j], &[], &[q0[j], noise, seed]);
    }
    t.build()
}

/// The arm's model identity.
pub fn info() -> ModelInfo {
    ModelInfo {
        model_name: MODEL_IDENTIFIER.to_string(),
        model_identifier: MODEL_IDENTIFIER.to_string(),
        description: "Two-link planar arm of Su, Mueller and Zheng (ICRA 2007), Table I: inertia, Coriolis, gravity, viscous and Coulomb friction with exact stiction; RK4 with the torque held over each step; noisy measured position".into(),
        default_experiment: DefaultExperiment { start_time: 0.0, stop_time: 2.0, step_size: 1e-3 },
    }
}

fn fmu_error(e: ConfigError) -> String {
    match e.joint {
        Some(j) => format!(
            "parameter {}[{}] = {}: {}",
            e.field,
            j + 1,
            e.value,
            e.reason
        ),
        None => format!("parameter {} = {}: {}", e.field, e.value, e.reason),
    }
}

/// The arm slave.
#[derive(Debug, Clone)]
pub struct OfpidArm2 {
    params: ArmParams,
    sensor_cfg: SensorConfig,
    q0: V2,
    qdot0: V2,
    substep: f64,
    tau: V2,
    /// The running simulation and sensor, from `fmi2ExitInitializationMode` on.
    run: Option<(ArmSim, Sensor<2>)>,
    q_meas: V2,
    /// Measurements drawn since the sensor was seeded (to restore its generator).
    measurements: u64,
}

impl OfpidArm2 {
    fn build(&self) -> Result<(ArmSim, Sensor<2>), String> {
        let sim = ArmSim::from_params(
            self.params,
            PlantState {
                q: self.q0,
                dq: self.qdot0,
            },
        )
        .and_then(|s| s.with_substep(self.substep))
        .map_err(|e| e.to_string())?;
        let sensor = Sensor::new(self.sensor_cfg).map_err(fmu_error)?;
        Ok((sim, sensor))
    }

    fn state(&self) -> PlantState<2> {
        match &self.run {
            Some((sim, _)) => sim.state(),
            None => PlantState {
                q: self.q0,
                dq: self.qdot0,
            },
        }
    }
}

impl Model for OfpidArm2 {
    type Key = Key;

    fn info() -> ModelInfo {
        info()
    }

    fn variables() -> Vec<Variable<Key>> {
        variables()
    }

    fn new() -> Self {
        Self {
            params: ArmParams::paper(),
            sensor_cfg: SensorConfig::default(),
            q0: V2::zeros(),
            qdot0: V2::zeros(),
            substep: DEFAULT_SUBSTEP,
            tau: V2::zeros(),
            run: None,
            q_meas: V2::zeros(),
            measurements: 0,
        }
    }

    fn setup_experiment(&mut self, _start_time: f64) {}

    fn get_real(&self, key: Key) -> Result<f64, String> {
        Ok(match key {
            Key::Tau(j) => self.tau[j],
            Key::Q(j) => self.state().q[j],
            Key::Qdot(j) => self.state().dq[j],
            Key::QMeas(j) => match &self.run {
                Some(_) => self.q_meas[j],
                // Before the run starts: the first measurement it will draw.
                None => self.build()?.1.measure(&self.q0)[j],
            },
            Key::Theta(i) => theta_get(&self.params, i),
            Key::Theta8Negative => self.params.theta8_negative,
            Key::Noise => self.sensor_cfg.noise,
            Key::Q0(j) => self.q0[j],
            Key::Qdot0(j) => self.qdot0[j],
            Key::Substep => self.substep,
            Key::Coulomb | Key::Seed => return Err(format!("{key:?} is not Real")),
        })
    }

    fn set_real(&mut self, key: Key, v: f64) -> Result<(), String> {
        match key {
            Key::Tau(j) => self.tau[j] = v,
            Key::Theta(i) => theta_set(&mut self.params, i, v),
            Key::Theta8Negative => self.params.theta8_negative = v,
            Key::Noise => self.sensor_cfg.noise = v,
            Key::Q0(j) => self.q0[j] = v,
            Key::Qdot0(j) => self.qdot0[j] = v,
            Key::Substep => self.substep = v,
            _ => return Err(format!("{key:?} cannot be set as Real")),
        }
        Ok(())
    }

    fn get_integer(&self, key: Key) -> Result<i32, String> {
        match key {
            Key::Seed => i32::try_from(self.sensor_cfg.seed)
                .map_err(|_| "seed out of Integer range".to_string()),
            _ => Err(format!("{key:?} is not Integer")),
        }
    }

    fn set_integer(&mut self, key: Key, v: i32) -> Result<(), String> {
        match key {
            Key::Seed if v >= 0 => self.sensor_cfg.seed = v as u64,
            Key::Seed => return Err(format!("seed = {v}: must be >= 0")),
            _ => return Err(format!("{key:?} is not Integer")),
        }
        Ok(())
    }

    fn get_boolean(&self, key: Key) -> Result<bool, String> {
        match key {
            Key::Coulomb => Ok(self.params.coulomb),
            _ => Err(format!("{key:?} is not Boolean")),
        }
    }

    fn set_boolean(&mut self, key: Key, v: bool) -> Result<(), String> {
        match key {
            Key::Coulomb => self.params.coulomb = v,
            _ => return Err(format!("{key:?} is not Boolean")),
        }
        Ok(())
    }

    fn commit(&mut self, phase: Phase) -> Result<(), String> {
        if phase == Phase::ExitInitialization {
            let (sim, mut sensor) = self.build()?;
            self.q_meas = sensor.measure(&sim.q());
            self.measurements = 1;
            self.run = Some((sim, sensor));
        }
        Ok(())
    }

    fn do_step(&mut self, _t: f64, h: f64) -> Result<(), String> {
        let (sim, sensor) = self.run.as_mut().ok_or("arm is not initialised")?;
        sim.advance(&self.tau, h).map_err(|e| e.to_string())?;
        self.q_meas = sensor.measure(&sim.q());
        self.measurements += 1;
        Ok(())
    }

    fn write_state(&self, out: &mut Vec<u8>) {
        let p = &self.params;
        let mut w = Writer::new(out);
        w.f64s(&[
            p.theta1,
            p.theta2,
            p.theta3,
            p.theta4,
            p.theta5,
            p.theta6,
            p.theta7,
            p.theta8_positive,
            p.theta8_negative,
            p.theta9,
        ])
        .bool(p.coulomb)
        .f64(self.sensor_cfg.noise)
        .u64(self.sensor_cfg.seed)
        .f64s(self.q0.as_slice())
        .f64s(self.qdot0.as_slice())
        .f64(self.substep)
        .f64s(self.tau.as_slice())
        .f64s(self.q_meas.as_slice())
        .u64(self.measurements);
        match &self.run {
            Some((sim, _)) => {
                let s = sim.state();
                w.u8(1).f64s(s.q.as_slice()).f64s(s.dq.as_slice());
            }
            None => {
                w.u8(0);
            }
        }
    }

    fn read_state(bytes: &[u8]) -> Result<Self, String> {
        let mut r = Reader::new(bytes);
        let mut m = Self::new();
        let mut th = [0.0; 10];
        r.f64s("theta", &mut th)?;
        let p = &mut m.params;
        [
            p.theta1,
            p.theta2,
            p.theta3,
            p.theta4,
            p.theta5,
            p.theta6,
            p.theta7,
            p.theta8_positive,
            p.theta8_negative,
            p.theta9,
        ] = th;
        p.coulomb = r.bool("coulomb")?;
        m.sensor_cfg.noise = r.f64("noise")?;
        m.sensor_cfg.seed = r.u64()?;
        r.f64s("q0", m.q0.as_mut_slice())?;
        r.f64s("qdot0", m.qdot0.as_mut_slice())?;
        m.substep = r.f64("substep")?;
        r.f64s("tau", m.tau.as_mut_slice())?;
        r.f64s("q_meas", m.q_meas.as_mut_slice())?;
        m.measurements = r.u64()?;
        if r.bool("initialised")? {
            let (mut sim, mut sensor) = m.build()?;
            let mut s = PlantState::<2>::default();
            r.f64s("q", s.q.as_mut_slice())?;
            r.f64s("qdot", s.dq.as_mut_slice())?;
            sim.set_state(s).map_err(|e| e.to_string())?;
            // The generator's state is its seed plus the number of draws: replay them.
            for _ in 0..m.measurements {
                sensor.measure(&s.q);
            }
            m.run = Some((sim, sensor));
        }
        r.finish()?;
        Ok(m)
    }
}
