//! `OfpidController`: the Su-Müller-Zheng regulator of `ofpid-core` as an FMI 2.0
//! Co-Simulation slave for `N` joints.
//!
//! Variables (value reference = table position; `i` = 1..N):
//!
//! | name | causality | variability | unit |
//! |---|---|---|---|
//! | `q[i]` measured position | input | continuous | rad |
//! | `q_d[i]` setpoint | input | continuous | rad |
//! | `tau[i]` torque | output | discrete | N.m |
//! | `T` sampling period | parameter | fixed | s |
//! | `lambda`, `alpha`, `beta`, `delta` | parameter | tunable | 1/s, 1, rad, rad |
//! | `kp[i]`, `ki[i]`, `kd[i]`, `a[i]`, `b[i]` | parameter | tunable | N.m/rad, N.m/rad, N.m.s/rad, 1/s, 1/s |
//! | `limit_torque`, `torque_limit[i]` | parameter | tunable | -, N.m |
//! | `zoh_filter`, `filter_init_zero` | parameter | fixed | - |
//!
//! Timing: the controller keeps its own sample clock `t0 + k T`. `tau` has direct
//! feedthrough from `q` and `q_d`: at a sample instant, reading `tau` returns the torque of
//! that sample for the `q` just set ([`Regulator::output`]); `fmi2DoStep(t, h)` runs every
//! sample `k` with `t <= t0 + k T < t + h` (to `1e-6 T`, so accumulated floating-point time
//! neither skips nor repeats a sample), each with the current `q`, and holds the last torque.
//! Between sample instants `tau` is that held torque. So `h` need not be a multiple of `T`.

use crate::bytes::{Reader, Writer};
use crate::model::{DefaultExperiment, Model, ModelInfo, Phase};
use crate::variables::{real, real_out, Causality, Kind, TableBuilder, Variability, Variable};
use ofpid_core::{
    ConfigError, Discretisation, FilterInit, Regulator, RegulatorConfig, RegulatorState, Vector,
};

/// Model identifier and shared library name.
pub const MODEL_IDENTIFIER: &str = "OfpidController";

/// Which controller value a variable is (joint indices are 0-based).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[allow(missing_docs)]
pub enum Key {
    Q(usize),
    Qd(usize),
    Tau(usize),
    SamplePeriod,
    Lambda,
    Alpha,
    Beta,
    Delta,
    Kp(usize),
    Ki(usize),
    Kd(usize),
    A(usize),
    B(usize),
    LimitTorque,
    TorqueLimit(usize),
    ZohFilter,
    FilterInitZero,
}

/// Default torque limit written as start value of `torque_limit[i]` (N m); only used when
/// `limit_torque` is set.
pub const DEFAULT_TORQUE_LIMIT: f64 = 200.0;

/// Start configuration for `n` joints: the paper preset for 2 joints, otherwise
/// [`RegulatorConfig::default`]'s per-joint values on every joint and `q_d = 0`.
fn start(n: usize) -> (RegulatorConfig<1>, Vec<[f64; 6]>) {
    let base = RegulatorConfig::<1>::default();
    let per_joint: Vec<[f64; 6]> = if n == 2 {
        let p = RegulatorConfig::<2>::paper();
        (0..2)
            .map(|j| [p.setpoint[j], p.kp[j], p.ki[j], p.kd[j], p.a[j], p.b[j]])
            .collect()
    } else {
        (0..n)
            .map(|_| {
                [
                    0.0, base.kp[0], base.ki[0], base.kd[0], base.a[0], base.b[0],
                ]
            })
            .collect()
    };
    (base, per_joint)
}

/// The variable table of an `n`-joint controller.
pub fn variables(n: usize) -> Vec<Variable<Key>> {
    use Causality::*;
    use Variability::*;
    let (base, pj) = start(n);
    let mut t = TableBuilder::default();
    let q: Vec<u32> = (0..n)
        .map(|j| {
            t.push(
                format!("q[{}]", j + 1),
                format!("Measured position of joint {} (rad)", j + 1),
                Input,
                Continuous,
                real(Some("rad"), 0.0),
                Key::Q(j),
            )
        })
        .collect();
    let qd: Vec<u32> = (0..n)
        .map(|j| {
            t.push(
                format!("q_d[{}]", j + 1),
                format!("Desired position of joint {} (rad)", j + 1),
                Input,
                Continuous,
                real(Some("rad"), pj[j][0]),
                Key::Qd(j),
            )
        })
        .collect();
    let tau: Vec<u32> = (0..n)
        .map(|j| {
            t.push(
                format!("tau[{}]", j + 1),
                format!(
                    "Torque command of joint {} (N m), held between samples",
                    j + 1
                ),
                Output,
                Discrete,
                real_out(Some("N.m")),
                Key::Tau(j),
            )
        })
        .collect();
    t.push(
        "T",
        "Sampling period (s)",
        Parameter,
        Fixed,
        real(Some("s"), base.sample_period),
        Key::SamplePeriod,
    );
    t.push(
        "lambda",
        "Integral weight lambda (1/s)",
        Parameter,
        Tunable,
        real(Some("1/s"), base.lambda),
        Key::Lambda,
    );
    t.push(
        "alpha",
        "Exponent alpha of the saturated function s",
        Parameter,
        Tunable,
        real(None, base.alpha),
        Key::Alpha,
    );
    t.push(
        "beta",
        "Saturation point beta of s (rad)",
        Parameter,
        Tunable,
        real(Some("rad"), base.beta),
        Key::Beta,
    );
    t.push(
        "delta",
        "End delta of the linear part of s (rad)",
        Parameter,
        Tunable,
        real(Some("rad"), base.delta),
        Key::Delta,
    );
    type Mk = fn(usize) -> Key;
    let gains: [(&str, &str, &'static str, usize, Mk); 5] = [
        ("kp", "Proportional gain Kp", "N.m/rad", 1, Key::Kp),
        ("ki", "Integral gain Ki", "N.m/rad", 2, Key::Ki),
        (
            "kd",
            "Derivative gain Kd on the filtered velocity",
            "N.m.s/rad",
            3,
            Key::Kd,
        ),
        ("a", "Velocity filter pole A", "1/s", 4, Key::A),
        ("b", "Velocity filter gain B", "1/s", 5, Key::B),
    ];
    let mut per_joint_params: Vec<Vec<u32>> = vec![Vec::new(); n];
    for (name, desc, unit, col, mk) in gains {
        for j in 0..n {
            let vr = t.push(
                format!("{name}[{}]", j + 1),
                format!("{desc} of joint {} ({unit})", j + 1),
                Parameter,
                Tunable,
                real(Some(unit), pj[j][col]),
                mk(j),
            );
            per_joint_params[j].push(vr);
        }
    }
    let lim_on = t.push(
        "limit_torque",
        "Clamp the torque to torque_limit[i] (and freeze the integral of a clamped joint)",
        Parameter,
        Tunable,
        Kind::Boolean { start: Some(false) },
        Key::LimitTorque,
    );
    for (j, params) in per_joint_params.iter_mut().enumerate() {
        let vr = t.push(
            format!("torque_limit[{}]", j + 1),
            format!(
                "Symmetric torque limit of joint {} (N m), used when limit_torque",
                j + 1
            ),
            Parameter,
            Tunable,
            real(Some("N.m"), DEFAULT_TORQUE_LIMIT),
            Key::TorqueLimit(j),
        );
        params.push(vr);
    }
    t.push(
        "zoh_filter",
        "Exact (zero-order-hold) discretisation of the velocity filter instead of forward Euler",
        Parameter,
        Fixed,
        Kind::Boolean { start: Some(false) },
        Key::ZohFilter,
    );
    let init_zero = t.push(
        "filter_init_zero",
        "Start the filter at qc(0) = 0 (the paper's literal choice) instead of qc(0) = -B q(0)",
        Parameter,
        Fixed,
        Kind::Boolean { start: Some(false) },
        Key::FilterInitZero,
    );
    for j in 0..n {
        let mut params = per_joint_params[j].clone();
        params.push(lim_on);
        params.push(init_zero);
        t.depends(tau[j], &[q[j], qd[j]], &params);
    }
    t.build()
}

/// Model identity of an `n`-joint controller.
pub fn info(n: usize) -> ModelInfo {
    ModelInfo {
        model_name: if n == 2 { MODEL_IDENTIFIER.to_string() } else { format!("{MODEL_IDENTIFIER} ({n} joints)") },
        model_identifier: MODEL_IDENTIFIER.to_string(),
        description: format!(
            "Su-Mueller-Zheng output-feedback PID regulator (ICRA 2007) for {n} joints: saturated integral, dirty-derivative velocity filter, no robot model; sampled with period T, torque held between samples"
        ),
        default_experiment: DefaultExperiment { start_time: 0.0, stop_time: 2.0, step_size: RegulatorConfig::<1>::default().sample_period },
    }
}

/// A config error with the FMU's variable names (1-based joints, `q_d`, `T`).
fn fmu_error(e: ConfigError) -> String {
    let field = match e.field {
        "setpoint" => "q_d",
        "sample_period" => "T",
        f => f,
    };
    match e.joint {
        Some(j) => format!("parameter {field}[{}] = {}: {}", j + 1, e.value, e.reason),
        None => format!("parameter {field} = {}: {}", e.value, e.reason),
    }
}

/// The controller slave for `N` joints.
#[derive(Debug, Clone)]
pub struct OfpidController<const N: usize> {
    /// Parameters and setpoint as set by the master (the torque limit apart).
    cfg: RegulatorConfig<N>,
    limit_on: bool,
    limit: Vector<N>,
    /// Parameters changed since the last commit.
    dirty: bool,
    /// The running regulator, from `fmi2ExitInitializationMode` on.
    reg: Option<Regulator<N>>,
    q: Vector<N>,
    held: Vector<N>,
    t0: f64,
    time: f64,
    next_sample: u64,
}

impl<const N: usize> OfpidController<N> {
    fn effective(&self) -> RegulatorConfig<N> {
        RegulatorConfig {
            torque_limit: self.limit_on.then_some(self.limit),
            ..self.cfg
        }
    }

    fn at_sample_instant(&self) -> bool {
        let t = self.cfg.sample_period;
        (self.t0 + self.next_sample as f64 * t - self.time).abs() <= 1e-6 * t
    }

    /// Torque output (N m): live at a sample instant, held between samples.
    fn tau(&self) -> Result<Vector<N>, String> {
        match &self.reg {
            None => {
                let reg = Regulator::new(self.effective()).map_err(fmu_error)?;
                reg.output(&self.q).map_err(|e| e.to_string())
            }
            Some(reg) if self.at_sample_instant() => reg.output(&self.q).map_err(|e| e.to_string()),
            Some(_) => Ok(self.held),
        }
    }
}

impl<const N: usize> Model for OfpidController<N> {
    type Key = Key;

    fn info() -> ModelInfo {
        info(N)
    }

    fn variables() -> Vec<Variable<Key>> {
        variables(N)
    }

    fn new() -> Self {
        Self {
            cfg: RegulatorConfig::default(),
            limit_on: false,
            limit: Vector::repeat(DEFAULT_TORQUE_LIMIT),
            dirty: true,
            reg: None,
            q: Vector::zeros(),
            held: Vector::zeros(),
            t0: 0.0,
            time: 0.0,
            next_sample: 0,
        }
    }

    fn setup_experiment(&mut self, start_time: f64) {
        self.t0 = start_time;
        self.time = start_time;
    }

    fn get_real(&self, key: Key) -> Result<f64, String> {
        let c = &self.cfg;
        Ok(match key {
            Key::Q(j) => self.q[j],
            Key::Qd(j) => c.setpoint[j],
            Key::Tau(j) => self.tau()?[j],
            Key::SamplePeriod => c.sample_period,
            Key::Lambda => c.lambda,
            Key::Alpha => c.alpha,
            Key::Beta => c.beta,
            Key::Delta => c.delta,
            Key::Kp(j) => c.kp[j],
            Key::Ki(j) => c.ki[j],
            Key::Kd(j) => c.kd[j],
            Key::A(j) => c.a[j],
            Key::B(j) => c.b[j],
            Key::TorqueLimit(j) => self.limit[j],
            Key::LimitTorque | Key::ZohFilter | Key::FilterInitZero => {
                return Err(format!("{key:?} is Boolean"))
            }
        })
    }

    fn set_real(&mut self, key: Key, v: f64) -> Result<(), String> {
        let c = &mut self.cfg;
        match key {
            Key::Q(j) => {
                self.q[j] = v;
                return Ok(());
            }
            Key::Qd(j) => c.setpoint[j] = v,
            Key::Tau(_) => return Err("tau is an output".into()),
            Key::SamplePeriod => c.sample_period = v,
            Key::Lambda => c.lambda = v,
            Key::Alpha => c.alpha = v,
            Key::Beta => c.beta = v,
            Key::Delta => c.delta = v,
            Key::Kp(j) => c.kp[j] = v,
            Key::Ki(j) => c.ki[j] = v,
            Key::Kd(j) => c.kd[j] = v,
            Key::A(j) => c.a[j] = v,
            Key::B(j) => c.b[j] = v,
            Key::TorqueLimit(j) => self.limit[j] = v,
            Key::LimitTorque | Key::ZohFilter | Key::FilterInitZero => {
                return Err(format!("{key:?} is Boolean"))
            }
        }
        self.dirty = true;
        Ok(())
    }

    fn get_boolean(&self, key: Key) -> Result<bool, String> {
        match key {
            Key::LimitTorque => Ok(self.limit_on),
            Key::ZohFilter => Ok(self.cfg.discretisation == Discretisation::ZeroOrderHold),
            Key::FilterInitZero => Ok(self.cfg.filter_init == FilterInit::Zero),
            _ => Err(format!("{key:?} is not Boolean")),
        }
    }

    fn set_boolean(&mut self, key: Key, v: bool) -> Result<(), String> {
        match key {
            Key::LimitTorque => self.limit_on = v,
            Key::ZohFilter => {
                self.cfg.discretisation = if v {
                    Discretisation::ZeroOrderHold
                } else {
                    Discretisation::ForwardEuler
                }
            }
            Key::FilterInitZero => {
                self.cfg.filter_init = if v {
                    FilterInit::Zero
                } else {
                    FilterInit::FirstMeasurement
                }
            }
            _ => return Err(format!("{key:?} is not Boolean")),
        }
        self.dirty = true;
        Ok(())
    }

    fn commit(&mut self, phase: Phase) -> Result<(), String> {
        match (phase, &mut self.reg) {
            (Phase::ExitInitialization, _) => {
                self.reg = Some(Regulator::new(self.effective()).map_err(fmu_error)?);
                self.held = Vector::zeros();
                self.next_sample = 0;
                self.time = self.t0;
            }
            (Phase::BetweenSteps, Some(reg)) => {
                if self.dirty {
                    let cfg = RegulatorConfig {
                        torque_limit: self.limit_on.then_some(self.limit),
                        ..self.cfg
                    };
                    reg.set_config(cfg).map_err(fmu_error)?;
                }
            }
            (Phase::BetweenSteps, None) => return Err("controller is not initialised".into()),
        }
        self.dirty = false;
        Ok(())
    }

    fn do_step(&mut self, t: f64, h: f64) -> Result<(), String> {
        let reg = self.reg.as_mut().ok_or("controller is not initialised")?;
        let period = reg.config().sample_period;
        let end = t + h;
        let tol = 1e-6 * period;
        while self.t0 + self.next_sample as f64 * period < end - tol {
            self.held = reg.step(&self.q).map_err(|e| e.to_string())?;
            self.next_sample += 1;
        }
        self.time = end;
        Ok(())
    }

    fn write_state(&self, out: &mut Vec<u8>) {
        let c = &self.cfg;
        let mut w = Writer::new(out);
        w.u16(N as u16)
            .f64(c.sample_period)
            .f64(c.lambda)
            .f64(c.alpha)
            .f64(c.beta)
            .f64(c.delta)
            .f64s(c.setpoint.as_slice())
            .f64s(c.kp.as_slice())
            .f64s(c.ki.as_slice())
            .f64s(c.kd.as_slice())
            .f64s(c.a.as_slice())
            .f64s(c.b.as_slice())
            .f64s(self.limit.as_slice())
            .bool(self.limit_on)
            .bool(c.discretisation == Discretisation::ZeroOrderHold)
            .bool(c.filter_init == FilterInit::Zero)
            .bool(self.dirty)
            .f64s(self.q.as_slice())
            .f64s(self.held.as_slice())
            .f64(self.t0)
            .f64(self.time)
            .u64(self.next_sample);
        match &self.reg {
            Some(reg) => {
                let mut bytes = vec![0u8; RegulatorState::<N>::BYTES];
                let len = reg.state().write_bytes(&mut bytes).unwrap_or(0);
                w.u8(1).block(&bytes[..len]);
            }
            None => {
                w.u8(0);
            }
        }
    }

    fn read_state(bytes: &[u8]) -> Result<Self, String> {
        let mut r = Reader::new(bytes);
        let n = r.u16()? as usize;
        if n != N {
            return Err(format!(
                "FMU state is for {n} joints, this controller has {N}"
            ));
        }
        let mut m = Self::new();
        let c = &mut m.cfg;
        c.sample_period = r.f64("T")?;
        c.lambda = r.f64("lambda")?;
        c.alpha = r.f64("alpha")?;
        c.beta = r.f64("beta")?;
        c.delta = r.f64("delta")?;
        r.f64s("q_d", c.setpoint.as_mut_slice())?;
        r.f64s("kp", c.kp.as_mut_slice())?;
        r.f64s("ki", c.ki.as_mut_slice())?;
        r.f64s("kd", c.kd.as_mut_slice())?;
        r.f64s("a", c.a.as_mut_slice())?;
        r.f64s("b", c.b.as_mut_slice())?;
        r.f64s("torque_limit", m.limit.as_mut_slice())?;
        m.limit_on = r.bool("limit_torque")?;
        c.discretisation = if r.bool("zoh_filter")? {
            Discretisation::ZeroOrderHold
        } else {
            Discretisation::ForwardEuler
        };
        c.filter_init = if r.bool("filter_init_zero")? {
            FilterInit::Zero
        } else {
            FilterInit::FirstMeasurement
        };
        m.dirty = r.bool("dirty")?;
        r.f64s("q", m.q.as_mut_slice())?;
        r.f64s("tau", m.held.as_mut_slice())?;
        m.t0 = r.f64("t0")?;
        m.time = r.f64("time")?;
        m.next_sample = r.u64()?;
        if r.bool("initialised")? {
            let mut reg = Regulator::new(m.effective()).map_err(fmu_error)?;
            let st = RegulatorState::<N>::read_bytes(r.block()?).map_err(|e| e.to_string())?;
            reg.restore(st).map_err(|e| e.to_string())?;
            m.reg = Some(reg);
        }
        r.finish()?;
        Ok(m)
    }
}

/// Parses the joint count of an N-joint build (`OFPID_FMU_JOINTS`), 2 when unset; usable in
/// a `const`. Fails to compile for anything but 1..=64.
pub const fn joints_from_env(v: Option<&str>) -> usize {
    let Some(s) = v else { return 2 };
    let b = s.as_bytes();
    assert!(!b.is_empty(), "OFPID_FMU_JOINTS is empty");
    let mut n = 0usize;
    let mut i = 0;
    while i < b.len() {
        assert!(
            b[i] >= b'0' && b[i] <= b'9',
            "OFPID_FMU_JOINTS must be a number"
        );
        n = n * 10 + (b[i] - b'0') as usize;
        i += 1;
    }
    assert!(n >= 1 && n <= 64, "OFPID_FMU_JOINTS must be in 1..=64");
    n
}
