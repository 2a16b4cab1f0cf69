//! The configuration file as written: one TOML file for `ofpid simulate`, `drive`,
//! `virtual-drive` and `gains`.
//!
//! ```toml
//! [controller]   # ofpid_core::RegulatorConfig<N>, flat; default = preset paper
//! [plant]        # the paper's arm (ofpid_plant::ArmParams, Table I), or `urdf = "FILE"`
//! [sensor]       # ofpid_plant::SensorConfig
//! [actuator]     # ofpid_plant::ActuatorConfig<N>
//! [simulation]   # ofpid_plant::SimSettings<N>
//! [approach]     # optional: the rate- and acceleration-limited move to the setpoint
//! [can]          # ofpid_can::CanConfig: the drives (`ofpid drive`, `ofpid virtual-drive`)
//! ```
//!
//! The file changes a preset (the paper's, unless the command names another): a missing
//! section or field keeps the preset's value, and `--set section.field=value` changes one
//! more. This stage only parses: values are checked, and the bus models derived, by
//! [`crate::Setup::new`]. A [`Config`] is never rewritten with
//! derived values, so [`Config::to_toml`] gives back what the user wrote.
//!
//! The joint count `N` is the length of the per-joint arrays ([`PER_JOINT`]): the file's
//! arrays must agree with each other, and a preset's arrays that the file leaves unset must
//! have that length too ([`joint_count`] finds `N` before the file is read as a
//! `Config<N>`). The front ends dispatch on it once ([`crate::dispatch_joints`]).

use std::path::Path;

use ofpid_core::RegulatorConfig;
use ofpid_plant::{ActuatorConfig, ArmParams, SensorConfig, SimSettings};
use serde::{Deserialize, Serialize};

use crate::error::{SetupError, TomlError};
use crate::preset::Preset;

/// Fewest and most joints a configuration may have.
pub const JOINT_RANGE: core::ops::RangeInclusive<usize> = 1..=ofpid_plant::MAX_JOINTS;

/// The per-joint settings (section, field): arrays with one value per joint.
pub const PER_JOINT: &[(&str, &str)] = &[
    ("controller", "setpoint"),
    ("controller", "kp"),
    ("controller", "ki"),
    ("controller", "kd"),
    ("controller", "a"),
    ("controller", "b"),
    ("controller", "torque_limit"),
    ("plant", "damping"),
    ("plant", "friction"),
    ("actuator", "torque_step"),
    ("actuator", "torque_limit"),
    ("simulation", "initial_q"),
    ("simulation", "initial_dq"),
    ("approach", "velocity"),
    ("approach", "acceleration"),
];

/// The whole configuration file of an `N`-joint robot, as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config<const N: usize = 2> {
    /// Regulator gains, saturation, sampling period `T` (s) and setpoint `q_d` (rad).
    pub controller: RegulatorConfig<N>,
    /// The robot: the paper's two-link arm (Table I), or a URDF file.
    #[serde(default)]
    pub plant: PlantConfig,
    /// Position sensor: noise amplitude (rad) of the noisy case, seed, encoder.
    #[serde(default)]
    pub sensor: SensorConfig,
    /// Torque actuator: quantisation, limit (N m), delay. With `[can]` the bus defines it.
    #[serde(default)]
    pub actuator: ActuatorConfig<N>,
    /// Duration (s), initial state (rad, rad/s), integrator (adaptive at a tolerance, or
    /// fixed RK4 with a substep).
    #[serde(default)]
    pub simulation: SimSettings<N>,
    /// The move from the first measured position to `q_d` (every front end); absent: the
    /// paper's step to `q_d`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub approach: Option<ApproachConfig>,
    /// CAN drives (`ofpid drive`, `ofpid virtual-drive`); with it, the simulation models the
    /// bus's encoder counts, per-mille torques and one sample of delay.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub can: Option<ofpid_can::CanConfig>,
}

/// `[approach]`: the limits of the move from wherever the joints are at the first sample to
/// the setpoint `q_d` (a synchronised trapezoidal profile, `ofpid_core::Approach`). Checked
/// by [`crate::Setup::new`]: one value per joint, each finite and > 0.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ApproachConfig {
    /// Largest setpoint velocity per joint (rad/s).
    pub velocity: Vec<f64>,
    /// Largest setpoint acceleration per joint (rad/s^2).
    pub acceleration: Vec<f64>,
}

/// `[plant]`: the paper's two-link arm (the default, Table I), or a serial chain of revolute
/// joints read from a URDF file. Every field is optional.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlantConfig {
    /// URDF file of the robot (relative to the configuration file's folder); absent: the
    /// paper's two-link arm of Table I (`theta1` ... `theta9`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub urdf: Option<std::path::PathBuf>,
    /// The URDF link fixed in the world; absent: the tree's root.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub base_link: Option<String>,
    /// The URDF link that ends the chain; absent: followed along the moving joints.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tip_link: Option<String>,
    /// Viscous friction per joint (N m s/rad), instead of the URDF's `<dynamics damping>`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub damping: Option<Vec<f64>>,
    /// Coulomb level per joint (N m), instead of the URDF's `<dynamics friction>`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub friction: Option<Vec<f64>>,
    /// Two-link arm: inertia `t1` (kg m^2), Table I.
    pub theta1: f64,
    /// Two-link arm: coupling inertia `t2` (kg m^2).
    pub theta2: f64,
    /// Two-link arm: link-2 inertia `t3` (kg m^2).
    pub theta3: f64,
    /// Two-link arm: gravity coefficient of joint 1 `t4` (N m).
    pub theta4: f64,
    /// Two-link arm: gravity coefficient of link 2 `t5` (N m).
    pub theta5: f64,
    /// Two-link arm: viscous friction of joint 1 `t6` (N m s).
    pub theta6: f64,
    /// Two-link arm: viscous friction of joint 2 `t7` (N m s).
    pub theta7: f64,
    /// Two-link arm: Coulomb level of joint 1 moving forward (N m).
    pub theta8_positive: f64,
    /// Two-link arm: Coulomb level of joint 1 moving backward (N m).
    pub theta8_negative: f64,
    /// Two-link arm: Coulomb level of joint 2 (N m).
    pub theta9: f64,
    /// Whether Coulomb friction and stiction are simulated (the arm's and the URDF's).
    pub coulomb: bool,
}

impl PlantConfig {
    /// The two-link arm's parameters (`theta1` ... `theta9`, `coulomb`).
    pub fn arm(&self) -> ArmParams {
        ArmParams {
            theta1: self.theta1,
            theta2: self.theta2,
            theta3: self.theta3,
            theta4: self.theta4,
            theta5: self.theta5,
            theta6: self.theta6,
            theta7: self.theta7,
            theta8_positive: self.theta8_positive,
            theta8_negative: self.theta8_negative,
            theta9: self.theta9,
            coulomb: self.coulomb,
        }
    }
}

impl Default for PlantConfig {
    fn default() -> Self {
        Self::from(ArmParams::paper())
    }
}

impl From<ArmParams> for PlantConfig {
    fn from(a: ArmParams) -> Self {
        PlantConfig {
            urdf: None,
            base_link: None,
            tip_link: None,
            damping: None,
            friction: None,
            theta1: a.theta1,
            theta2: a.theta2,
            theta3: a.theta3,
            theta4: a.theta4,
            theta5: a.theta5,
            theta6: a.theta6,
            theta7: a.theta7,
            theta8_positive: a.theta8_positive,
            theta8_negative: a.theta8_negative,
            theta9: a.theta9,
            coulomb: a.coulomb,
        }
    }
}

/// The joint count of `text` and `settings` over `base` (a preset of `base_joints` joints):
/// the length of every per-joint array they write ([`PER_JOINT`], and `[can] joints`),
/// which must agree; `base_joints` if they write none.
pub fn joint_count(
    base_joints: usize,
    text: &str,
    settings: &[Setting],
) -> Result<usize, SetupError> {
    let user: toml::Table =
        toml::from_str(text).map_err(|e| SetupError::Toml(TomlError::locate(text, &e)))?;
    // (where, count): the first per-joint array sets N, every other must agree
    let mut first: Option<(String, usize)> = None;
    let mut check = |at: String, n: usize, line: Option<usize>| -> Result<(), SetupError> {
        match &first {
            None => {
                if !JOINT_RANGE.contains(&n) {
                    return Err(SetupError::Toml(TomlError {
                        line,
                        section: at.split_once('.').map(|(s, _)| s.to_string()),
                        field: at.split_once('.').map(|(_, f)| f.to_string()),
                        reason: format!(
                            "{n} values given: a robot has {} to {} joints",
                            JOINT_RANGE.start(),
                            JOINT_RANGE.end()
                        ),
                    }));
                }
                first = Some((at, n));
                Ok(())
            }
            Some((where_, m)) if *m != n => Err(SetupError::Toml(TomlError {
                line,
                section: at.split_once('.').map(|(s, _)| s.to_string()),
                field: at.split_once('.').map(|(_, f)| f.to_string()),
                reason: format!(
                    "{n} value{} given, expected {m}: one per joint, and {where_} gives {m} joints",
                    if n == 1 { "" } else { "s" }
                ),
            })),
            Some(_) => Ok(()),
        }
    };
    for &(section, field) in PER_JOINT {
        if let Some(toml::Value::Array(a)) = user
            .get(section)
            .and_then(|s| s.as_table())
            .and_then(|s| s.get(field))
        {
            check(
                format!("{section}.{field}"),
                a.len(),
                find_line(text, section, Some(field)),
            )?;
        }
    }
    if let Some(toml::Value::Array(a)) = user
        .get("can")
        .and_then(|s| s.as_table())
        .and_then(|s| s.get("joints"))
    {
        check("can.joints".into(), a.len(), find_line(text, "can", None))?;
    }
    for s in settings {
        if let (Some(toml::Value::Array(a)), [section, field]) = (Some(&s.value), &s.path[..]) {
            if PER_JOINT.contains(&(section.as_str(), field.as_str())) {
                check(format!("{section}.{field}"), a.len(), None)?;
            }
        }
    }
    Ok(first.map_or(base_joints, |(_, n)| n))
}

impl Config<2> {
    /// Reads a configuration file over the paper preset; errors name the file.
    pub fn load(path: &Path) -> Result<Self, SetupError> {
        Self::load_over(&Preset::Paper.config(), path, &[])
    }

    /// Parses TOML text over the paper preset (no value checks: see [`crate::Setup::new`]);
    /// the error names the section, the field and the line.
    pub fn parse(text: &str) -> Result<Self, SetupError> {
        Self::parse_over(&Preset::Paper.config(), text, &[])
    }
}

/// The text of a configuration file; an empty one (only comments) is refused.
pub fn read(path: &Path) -> Result<String, SetupError> {
    let text = std::fs::read_to_string(path).map_err(|error| SetupError::Read {
        path: path.to_path_buf(),
        error,
    })?;
    if toml::from_str::<toml::Table>(&text).is_ok_and(|t| t.is_empty()) {
        return Err(SetupError::Empty.in_file(path));
    }
    Ok(text)
}

/// The arm's Table I parameters mean nothing for a URDF robot: refused beside `urdf`.
fn refuse_arm_fields_with_urdf(user: &toml::Table, text: &str) -> Result<(), SetupError> {
    let Some(plant) = user.get("plant").and_then(|p| p.as_table()) else {
        return Ok(());
    };
    if !plant.contains_key("urdf") {
        for key in ["damping", "friction", "base_link", "tip_link"] {
            if plant.contains_key(key) {
                return Err(SetupError::Toml(TomlError {
                    line: find_line(text, "plant", Some(key)),
                    section: Some("plant".into()),
                    field: Some(key.into()),
                    reason: "only with `urdf`: the two-link arm's friction is theta6 ... theta9"
                        .into(),
                }));
            }
        }
        return Ok(());
    }
    match plant.keys().find(|k| k.starts_with("theta")) {
        Some(k) => Err(SetupError::Toml(TomlError {
            line: find_line(text, "plant", Some(k)),
            section: Some("plant".into()),
            field: Some(k.clone()),
            reason: "a parameter of the two-link arm, meaningless beside `urdf` (the URDF gives the robot; `damping` and `friction` override its <dynamics>)".into(),
        })),
        None => Ok(()),
    }
}

/// After merging a file of `N` joints over a base of another count: every per-joint array
/// left from the base has the base's length, so the file must set it.
fn check_inherited<const N: usize>(merged: &toml::Table) -> Result<(), SetupError> {
    for &(section, field) in PER_JOINT {
        if let Some(toml::Value::Array(a)) = merged
            .get(section)
            .and_then(|s| s.as_table())
            .and_then(|s| s.get(field))
        {
            if a.len() != N {
                let n = a.len();
                return Err(SetupError::Toml(TomlError {
                    line: None,
                    section: Some(section.into()),
                    field: Some(field.into()),
                    reason: format!(
                        "{n} value{} from the preset, expected {N}: the configuration has {N} joints, so set it for each (the preset is the {}-joint arm)",
                        if n == 1 { "" } else { "s" },
                        n
                    ),
                }));
            }
        }
    }
    Ok(())
}

impl<const N: usize> Config<N> {
    /// Reads a configuration file as changes to `base` (a preset), then applies `settings`
    /// (`--set`). A file without any setting is refused: it would silently run `base`.
    pub fn load_over(
        base: &Config<N>,
        path: &Path,
        settings: &[Setting],
    ) -> Result<Self, SetupError> {
        Self::load_joints(base, path, settings)
    }

    /// [`Config::load_over`] for a file whose joint count `N` may differ from `base`'s `M`
    /// (see [`Config::parse_joints`]).
    pub fn load_joints<const M: usize>(
        base: &Config<M>,
        path: &Path,
        settings: &[Setting],
    ) -> Result<Self, SetupError> {
        let text = read(path)?;
        Self::parse_joints(base, &text, settings).map_err(|e| e.in_file(path))
    }

    /// Parses TOML text as changes to `base`, then applies `settings`.
    ///
    /// Each section of `text` changes only the fields it names (`[controller] lambda = 0.5`
    /// alone keeps every other gain of `base`); `[can]` is taken whole. Per-joint arrays
    /// must have `N` values.
    pub fn parse_over(
        base: &Config<N>,
        text: &str,
        settings: &[Setting],
    ) -> Result<Self, SetupError> {
        Self::parse_joints(base, text, settings)
    }

    /// [`Config::parse_over`] for a text of `N` joints over a `base` of `M`: where they
    /// differ, every per-joint array of `base` must be given anew (the error names the first
    /// one that is not).
    pub fn parse_joints<const M: usize>(
        base: &Config<M>,
        text: &str,
        settings: &[Setting],
    ) -> Result<Self, SetupError> {
        let user: toml::Table =
            toml::from_str(text).map_err(|e| SetupError::Toml(TomlError::locate(text, &e)))?;
        refuse_arm_fields_with_urdf(&user, text)?;
        let mut merged = toml::Table::try_from(base).expect("a Config is a TOML table");
        for (section, value) in user {
            overlay::<N>(&mut merged, section, value, Some(text))?;
        }
        for s in settings {
            let mut value = s.value.clone();
            for key in s.path[1..].iter().rev() {
                let mut t = toml::Table::new();
                t.insert(key.clone(), value);
                value = toml::Value::Table(t);
            }
            overlay::<N>(&mut merged, s.path[0].clone(), value, None)?;
        }
        if N != M {
            check_inherited::<N>(&merged)?;
        }
        serde_path_to_error::deserialize(toml::Value::Table(merged)).map_err(|e| {
            let path = e.path().to_string();
            let reason = e.into_inner().message().trim().to_string();
            SetupError::Toml(located(text, &path, reason))
        })
    }

    /// [`Config::to_toml`] with the meaning, unit and allowed values of each setting as a
    /// comment on its line ([`describe`]).
    pub fn to_commented_toml(&self) -> String {
        let plain = self.to_toml();
        let width = plain.lines().map(str::len).max().unwrap_or(0).min(60);
        let mut section = String::new();
        let mut seen: Vec<String> = Vec::new();
        let mut out = String::new();
        // the settings a section leaves unset, as comments, so that every one can be found
        let unset = |section: &str, seen: &[String], out: &mut String| {
            for (_, f, d) in SETTINGS
                .iter()
                .filter(|(s, f, _)| *s == section && !seen.iter().any(|k| k == f))
            {
                // before the blank line that ends the section
                let blank = out.ends_with("\n\n");
                if blank {
                    out.pop();
                }
                out.push_str(&format!("# {f}: {d} (not set)\n"));
                if blank {
                    out.push('\n');
                }
            }
        };
        for line in plain.lines() {
            let t = line.trim();
            if let Some(h) = t.strip_prefix('[').and_then(|h| h.strip_suffix(']')) {
                unset(&section, &seen, &mut out);
                section = h.trim_matches(['[', ']']).to_string();
                seen.clear();
            }
            if let Some((k, _)) = t.split_once('=') {
                seen.push(k.trim().to_string());
            }
            let doc = t
                .split_once('=')
                .and_then(|(k, _)| describe(&section, k.trim()));
            match doc {
                Some(d) => out.push_str(&format!("{line:<width$}  # {d}\n")),
                None => {
                    out.push_str(line);
                    out.push('\n');
                }
            }
        }
        unset(&section, &seen, &mut out);
        // optional sections the configuration leaves out, so that they can be found too
        let mut absent: Vec<&str> = Vec::new();
        for (sec, _, _) in SETTINGS {
            let header = format!("[{sec}]");
            if !absent.contains(sec) && !plain.lines().any(|l| l.trim() == header) {
                absent.push(sec);
            }
        }
        for sec in absent {
            out.push_str(&format!("\n# [{sec}] (not set)\n"));
            unset(sec, &[], &mut out);
        }
        out
    }

    /// The configuration as TOML text (it parses back to the same value). With `[plant]
    /// urdf` the two-link arm's `theta*` are left out: beside a URDF the file refuses them.
    pub fn to_toml(&self) -> String {
        // every field is a number, a bool, a string or an array of them
        if self.plant.urdf.is_some() {
            if let Ok(toml::Value::Table(mut t)) = toml::Value::try_from(self) {
                if let Some(toml::Value::Table(p)) = t.get_mut("plant") {
                    p.retain(|k, _| !k.starts_with("theta"));
                }
                if let Ok(text) = toml::to_string(&t) {
                    return text;
                }
            }
        }
        toml::to_string(self).expect("a Config always serialises to TOML")
    }
}

/// Every setting of the file's sections with its meaning, unit and allowed values: the
/// comments of [`Config::to_commented_toml`] (and of `ofpid preset`).
pub const SETTINGS: &[(&str, &str, &str)] = &[
    ("controller", "sample_period", "T: sampling period (s)"),
    (
        "controller",
        "setpoint",
        "q_d: desired joint positions (rad)",
    ),
    (
        "controller",
        "lambda",
        "weight of the saturated integral, > 0 (1/s)",
    ),
    (
        "controller",
        "alpha",
        "exponent of the saturated function s, > 0",
    ),
    ("controller", "beta", "saturation point of s, > delta (rad)"),
    (
        "controller",
        "delta",
        "end of the linear part of s, > 0 (rad)",
    ),
    (
        "controller",
        "kp",
        "Kp: proportional gains (N m/rad); Kp + Ki is the stiffness",
    ),
    ("controller", "ki", "Ki: integral gains (N m/rad)"),
    (
        "controller",
        "kd",
        "Kd: gains on the velocity estimate v (N m s/rad)",
    ),
    (
        "controller",
        "a",
        "A: poles of the dirty-derivative filter (1/s)",
    ),
    (
        "controller",
        "b",
        "B: input gains of the filter (1/s); v = qc + B q",
    ),
    (
        "controller",
        "torque_limit",
        "largest |tau| per joint (N m); optional, required by `ofpid drive`",
    ),
    (
        "controller",
        "discretisation",
        "\"forward-euler\" or \"zero-order-hold\" (the filter)",
    ),
    (
        "controller",
        "filter_init",
        "qc(0): \"first-measurement\" (v(0) = 0) or \"zero\" (the paper's qc(0) = 0)",
    ),
    (
        "plant",
        "urdf",
        "URDF file of a serial revolute chain (relative to this file); its joint limits guard drives without position_limits; absent: the paper's two-link arm (theta1 ... theta9)",
    ),
    (
        "plant",
        "base_link",
        "URDF link fixed in the world (with urdf; absent: the root)",
    ),
    (
        "plant",
        "tip_link",
        "URDF link ending the chain (with urdf; absent: along the moving joints)",
    ),
    (
        "plant",
        "damping",
        "viscous friction per joint (N m s/rad), instead of the URDF's <dynamics damping>",
    ),
    (
        "plant",
        "friction",
        "Coulomb level per joint (N m), instead of the URDF's <dynamics friction>",
    ),
    ("plant", "theta1", "inertia (kg m^2), Table I"),
    ("plant", "theta2", "coupling inertia (kg m^2), Table I"),
    ("plant", "theta3", "link-2 inertia (kg m^2), Table I"),
    (
        "plant",
        "theta4",
        "gravity coefficient of joint 1 (N m), Table I",
    ),
    (
        "plant",
        "theta5",
        "gravity coefficient of link 2 (N m), Table I",
    ),
    (
        "plant",
        "theta6",
        "viscous friction of joint 1 (N m s/rad), Table I",
    ),
    (
        "plant",
        "theta7",
        "viscous friction of joint 2 (N m s/rad), Table I",
    ),
    (
        "plant",
        "theta8_positive",
        "Coulomb level of joint 1 moving forward (N m), Table I",
    ),
    (
        "plant",
        "theta8_negative",
        "Coulomb level of joint 1 moving backward (N m), Table I",
    ),
    ("plant", "theta9", "Coulomb level of joint 2 (N m), Table I"),
    (
        "plant",
        "coulomb",
        "simulate Coulomb friction and stiction: true or false",
    ),
    (
        "sensor",
        "noise",
        "amplitude of uniform position noise of the noisy case (rad); 0 = none",
    ),
    ("sensor", "seed", "seed of the noise, a whole number >= 0"),
    (
        "sensor",
        "counts_per_rev",
        "encoder counts per revolution; absent = no quantisation",
    ),
    (
        "sensor",
        "counts_per_rad",
        "encoder counts per rad (instead of counts_per_rev)",
    ),
    (
        "actuator",
        "torque_step",
        "torque resolution per joint (N m); absent = continuous",
    ),
    (
        "actuator",
        "torque_limit",
        "drive torque limit per joint (N m); absent = none",
    ),
    (
        "actuator",
        "delay_samples",
        "samples between command and application, >= 0",
    ),
    ("simulation", "duration", "simulated time (s), at least T"),
    ("simulation", "initial_q", "initial joint positions (rad)"),
    (
        "simulation",
        "initial_dq",
        "initial joint velocities (rad/s)",
    ),
    (
        "simulation",
        "integrator",
        "\"adaptive\" (Dormand-Prince 5(4) at `tolerance`, stick-slip located as events) or \"fixed-rk4\" (RK4 substeps of at most `substep`)",
    ),
    (
        "simulation",
        "tolerance",
        "local error tolerance per step of the adaptive integrator (rad), > 0",
    ),
    (
        "simulation",
        "substep",
        "largest RK4 substep inside a period of the fixed-rk4 integrator (s), at most T and at least T / max_steps",
    ),
    (
        "simulation",
        "error_bound",
        "a run stops as diverged when some |q - q_d| exceeds this (rad), > 0",
    ),
    (
        "simulation",
        "max_steps",
        "a run stops as diverged when the integrator needs more steps than this for one sample period (RK4 substeps or Dormand-Prince steps tried), a whole number > 0",
    ),
    (
        "approach",
        "velocity",
        "largest setpoint velocity per joint of the move from the first measured q to q_d (rad/s), > 0; no [approach]: the paper's step to q_d",
    ),
    (
        "approach",
        "acceleration",
        "largest setpoint acceleration per joint of that move (rad/s^2), > 0",
    ),
    (
        "can",
        "master_node_id",
        "this master's node id 1..=127, unlike every drive's; its heartbeat is 0x700 + id",
    ),
    (
        "can",
        "master_heartbeat_period",
        "period of the master's heartbeat (s)",
    ),
    (
        "can",
        "master_heartbeat_timeout",
        "consumer time written to each drive's 0x1016:01 (s, whole ms, > 2 x master_heartbeat_period)",
    ),
    (
        "can",
        "sdo_timeout",
        "boot: wait for each SDO answer (s)",
    ),
    (
        "can",
        "sdo_retries",
        "boot: SDO requests repeated after a timeout",
    ),
    (
        "can",
        "boot_timeout",
        "boot: wait for the boot-up message after NMT reset communication (s)",
    ),
    (
        "can.joints",
        "vendor_id",
        "expected 0x1018:01 vendor id; the boot refuses another drive",
    ),
    (
        "can.joints",
        "product_code",
        "expected 0x1018:02 product code; the boot refuses another drive",
    ),
    (
        "can.joints",
        "heartbeat_period",
        "the drive's heartbeat written to 0x1017 (s, whole ms; 0 = none)",
    ),
    (
        "can.joints",
        "abort_connection",
        "0x6007 on a lost master heartbeat: \"quick-stop\", \"disable-voltage\" or \"fault\" (\"none\" is refused)",
    ),
    ("can.joints", "polarity", "0x607E polarity written at boot: 0 only (flip a joint with sign)"),
    (
        "can.joints",
        "eds",
        "the vendor's EDS/DCF file: identity checked at boot, the boot checked against its objects",
    ),
];

/// What the setting `section.field` means ([`SETTINGS`]).
pub fn describe(section: &str, field: &str) -> Option<&'static str> {
    SETTINGS
        .iter()
        .find(|(s, f, _)| *s == section && *f == field)
        .map(|(_, _, d)| *d)
}

/// `--set SECTION.FIELD=VALUE`: one setting changed after the file is read, as FMPy's start
/// values change an FMU's parameters. `VALUE` is TOML (`0.5`, `[1.0, 2.0]`, `true`, `"x"`);
/// a bare word is a string (`--set controller.discretisation=tustin`).
#[derive(Debug, Clone, PartialEq)]
pub struct Setting {
    /// Section, then field (and sub-table) names.
    pub path: Vec<String>,
    /// The new value.
    pub value: toml::Value,
}

impl std::str::FromStr for Setting {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let (key, value) = s
            .split_once('=')
            .ok_or_else(|| format!("{s:?}: expected SECTION.FIELD=VALUE"))?;
        let path: Vec<String> = key
            .trim()
            .split('.')
            .map(|k| k.trim().to_string())
            .collect();
        if path.len() < 2 || path.iter().any(String::is_empty) {
            return Err(format!(
                "{key:?}: expected SECTION.FIELD, e.g. controller.lambda"
            ));
        }
        let value = value.trim();
        let value = match toml::from_str::<toml::Table>(&format!("v = {value}")) {
            Ok(mut t) => t.remove("v").expect("the key just parsed"),
            Err(_) if !value.is_empty() && !value.contains(['"', '[', ']', '{', '}', '=']) => {
                toml::Value::String(value.to_string())
            }
            Err(_) => return Err(format!("{value:?}: not a TOML value")),
        };
        Ok(Setting { path, value })
    }
}

/// Puts `value` at `merged[section]`: tables field by field (the file changes the preset's
/// fields it names), `[can]` and plain values whole.
fn overlay<const N: usize>(
    merged: &mut toml::Table,
    section: String,
    value: toml::Value,
    text: Option<&str>,
) -> Result<(), SetupError> {
    match (merged.get_mut(&section), value) {
        (Some(toml::Value::Table(base)), toml::Value::Table(user)) if section != "can" => {
            for (field, v) in user {
                if let toml::Value::Array(u) = &v {
                    if PER_JOINT.contains(&(section.as_str(), field.as_str())) && u.len() != N {
                        let n = u.len();
                        let reason = format!(
                            "{n} value{} given, expected {N}: one per joint, and the robot has {N} joints",
                            if n == 1 { "" } else { "s" }
                        );
                        let at = format!("{section}.{field}");
                        return Err(SetupError::Toml(located(text.unwrap_or(""), &at, reason)));
                    }
                }
                base.insert(field, v);
            }
        }
        (_, v) => {
            merged.insert(section, v);
        }
    }
    Ok(())
}

/// A deserialisation error at `path` (`plant.theta3`, `controller.kp[1]`) located in `text`.
fn located(text: &str, path: &str, reason: String) -> TomlError {
    let (section, field) = match path.split_once('.') {
        Some((s, f)) => (s.to_string(), Some(f.to_string())),
        None if path.is_empty() || path == "?" => ("top level".to_string(), None),
        None => (path.to_string(), None),
    };
    let key = field
        .as_deref()
        .map(|f| f.split(['.', '[']).next().unwrap_or(f).to_string());
    // the field's name is in the reason already for unknown fields
    let field = field.filter(|f| !reason.contains(&format!("`{f}`")));
    TomlError {
        line: find_line(text, &section, key.as_deref()),
        section: Some(section),
        field,
        reason,
    }
}

/// 1-based line of `key` in table `[section]` of `text` (of the header without a key).
fn find_line(text: &str, section: &str, key: Option<&str>) -> Option<usize> {
    let mut current = String::new();
    for (i, line) in text.lines().enumerate() {
        let l = line.split('#').next().unwrap_or("").trim();
        if let Some(h) = l.strip_prefix('[').and_then(|h| h.strip_suffix(']')) {
            current = h.trim_matches(['[', ']']).trim().to_string();
            if key.is_none() && current == section {
                return Some(i + 1);
            }
            continue;
        }
        if let (Some(k), Some((lhs, _))) = (key, l.split_once('=')) {
            if current == section && lhs.trim() == k {
                return Some(i + 1);
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> String {
        Config::parse(text).unwrap_err().to_string()
    }

    /// A URDF configuration written out (e.g. by `ofpid gains design`) loads again: the
    /// arm's `theta*`, which the file refuses beside `urdf`, are left out.
    #[test]
    fn a_urdf_configuration_round_trips_through_toml() {
        let paper = Preset::Paper.config();
        let text = "[plant]\nurdf = \"robot.urdf\"\n[controller]\nsetpoint = [0.1, 0.2, 0.3]\n\
kp = [1.0, 2.0, 3.0]\nki = [1.0, 1.0, 1.0]\nkd = [1.0, 1.0, 1.0]\na = [9.0, 9.0, 9.0]\n\
b = [9.0, 9.0, 9.0]\n[simulation]\ninitial_q = [0.0, 0.0, 0.0]\ninitial_dq = [0.0, 0.0, 0.0]\n";
        let c = Config::<3>::parse_joints(&paper, text, &[]).unwrap();
        let out = c.to_toml();
        assert!(!out.contains("theta"), "{out}");
        assert_eq!(Config::<3>::parse_joints(&paper, &out, &[]).unwrap(), c);
    }

    #[test]
    fn a_partial_section_changes_only_its_fields() {
        let c = Config::parse("[controller]\nlambda = 0.5\n").unwrap();
        let paper = Preset::Paper.config();
        assert_eq!(c.controller.lambda, 0.5);
        assert_eq!(c.controller.kp, paper.controller.kp);
        assert_eq!(c.controller.sample_period, paper.controller.sample_period);
        assert_eq!(c.plant, paper.plant);
        // over another preset, its values are kept
        let kp150 = Preset::PaperKp150.config();
        let c = Config::parse_over(&kp150, "[plant]\ncoulomb = false\n", &[]).unwrap();
        assert_eq!(c.controller.kp, kp150.controller.kp);
        assert!(!c.plant.coulomb);
    }

    #[test]
    fn a_per_joint_array_of_the_wrong_length_names_the_joint_count() {
        for n in [1, 3, 7] {
            let values = vec!["0.1"; n].join(", ");
            let e = err(&format!(
                "# a comment\n[controller]\nsetpoint = [{values}]\n"
            ));
            assert!(
                e.contains("[controller] setpoint")
                    && e.contains("given, expected 2")
                    && e.contains("2 joints")
                    && e.contains("(line 3)"),
                "{e}"
            );
        }
    }

    #[test]
    fn type_and_name_errors_point_at_the_line() {
        let e = err("[plant]\ncoulomb = true\ntheta3 = \"heavy\"\n");
        assert!(
            e.contains("[plant] theta3: invalid type") && e.contains("(line 3)"),
            "{e}"
        );
        let e = err("[sensor]\n\nnoize = 0.1\n");
        assert!(
            e.contains("[sensor]") && e.contains("unknown field `noize`") && e.contains("(line 3)"),
            "{e}"
        );
        let e = err("[sensors]\nnoise = 0.1\n");
        assert!(e.contains("unknown field `sensors`"), "{e}");
        let e = err("[plant\n");
        assert!(e.contains("(line 1)"), "{e}");
    }

    #[test]
    fn settings_change_one_field_after_the_file() {
        let sets: Vec<Setting> = [
            "controller.lambda=0.25",
            "controller.kd=[1.0, 2.0]",
            "plant.coulomb=false",
        ]
        .iter()
        .map(|s| s.parse().unwrap())
        .collect();
        let c = Config::parse_over(
            &Preset::Paper.config(),
            "[controller]\nlambda = 0.5\n",
            &sets,
        )
        .unwrap();
        assert_eq!(c.controller.lambda, 0.25);
        assert_eq!(c.controller.kd.as_slice(), [1.0, 2.0]);
        assert!(!c.plant.coulomb);
        let s: Setting = "controller.discretisation=tustin".parse().unwrap();
        assert_eq!(s.value, toml::Value::String("tustin".into()));
        for bad in [
            "lambda=1",
            "controller.=1",
            "controller.lambda",
            "controller.lambda=[1,",
        ] {
            assert!(bad.parse::<Setting>().is_err(), "{bad}");
        }
        let unknown: Setting = "controller.lambdaa=1.0".parse().unwrap();
        let e = Config::parse_over(&Preset::Paper.config(), "", &[unknown])
            .unwrap_err()
            .to_string();
        assert!(e.contains("unknown field `lambdaa`"), "{e}");
        let short: Setting = "controller.kd=[1.0]".parse().unwrap();
        let e = Config::parse_over(&Preset::Paper.config(), "", &[short])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("[controller] kd: 1 value given, expected 2"),
            "{e}"
        );
    }

    #[test]
    fn an_empty_file_is_refused() {
        let dir = std::env::temp_dir().join(format!("ofpid-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for (name, text) in [("empty.toml", ""), ("comments.toml", "# nothing\n\n")] {
            let p = dir.join(name);
            std::fs::write(&p, text).unwrap();
            let e = Config::load(&p).unwrap_err().to_string();
            assert!(e.contains(name) && e.contains("no settings"), "{e}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
