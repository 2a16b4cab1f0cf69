//! The contract between the FMI glue ([`crate::glue`]) and one model.
//!
//! A model describes itself ([`Model::info`], [`Model::variables`]) and reads, writes and
//! steps its own values; the glue does everything else: the C ABI, the state machine,
//! argument checks, logging, start values, FMU state framing and panic containment.

use crate::variables::Variable;

/// `<DefaultExperiment>` of the model description.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DefaultExperiment {
    /// Start time (s).
    pub start_time: f64,
    /// Stop time (s).
    pub stop_time: f64,
    /// Suggested communication step size (s).
    pub step_size: f64,
}

/// Identity of a model, as written into `modelDescription.xml`.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelInfo {
    /// `modelName`.
    pub model_name: String,
    /// `modelIdentifier`: also the shared library name `binaries/linux64/<id>.so`.
    pub model_identifier: String,
    /// Human description.
    pub description: String,
    /// Suggested experiment.
    pub default_experiment: DefaultExperiment,
}

/// In which phase [`Model::commit`] is called.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// `fmi2ExitInitializationMode`: all parameters are final, build the run-time objects.
    ExitInitialization,
    /// After a batch of `fmi2Set*` calls between steps (inputs and tunable parameters).
    BetweenSteps,
}

/// A co-simulation model on top of the FMI 2.0 glue.
///
/// All methods return `Err(reason)` instead of panicking; the reason is logged by the glue,
/// which also undoes a failed batch of sets (it keeps a clone), so a model need not be atomic.
pub trait Model: Clone + 'static {
    /// The model's handle for a variable, stored in its table.
    type Key: Copy + core::fmt::Debug + 'static;

    /// Name, identifier, description and default experiment.
    fn info() -> ModelInfo;

    /// The variable table; value references are positions in it.
    fn variables() -> Vec<Variable<Self::Key>>;

    /// A fresh instance; the glue then applies every start value of the table.
    fn new() -> Self;

    /// `fmi2SetupExperiment`: the simulation starts at `start_time` (s).
    fn setup_experiment(&mut self, start_time: f64);

    /// Reads a Real variable.
    fn get_real(&self, key: Self::Key) -> Result<f64, String>;
    /// Writes a Real variable (already checked finite and settable by the glue).
    fn set_real(&mut self, key: Self::Key, value: f64) -> Result<(), String>;
    /// Reads an Integer variable.
    fn get_integer(&self, key: Self::Key) -> Result<i32, String> {
        Err(format!("{key:?} is not an Integer variable"))
    }
    /// Writes an Integer variable.
    fn set_integer(&mut self, key: Self::Key, _value: i32) -> Result<(), String> {
        Err(format!("{key:?} is not an Integer variable"))
    }
    /// Reads a Boolean variable.
    fn get_boolean(&self, key: Self::Key) -> Result<bool, String> {
        Err(format!("{key:?} is not a Boolean variable"))
    }
    /// Writes a Boolean variable.
    fn set_boolean(&mut self, key: Self::Key, _value: bool) -> Result<(), String> {
        Err(format!("{key:?} is not a Boolean variable"))
    }

    /// Validates and applies what was set (see [`Phase`]); on error the glue restores the
    /// model as it was before the batch.
    fn commit(&mut self, phase: Phase) -> Result<(), String>;

    /// `fmi2DoStep` from `t` over `h` (s); `t` is checked against the previous end by the glue.
    fn do_step(&mut self, t: f64, h: f64) -> Result<(), String>;

    /// Appends the model's full state (parameters, inputs, dynamic state) as plain bytes.
    fn write_state(&self, out: &mut Vec<u8>);

    /// Rebuilds a model from bytes written by [`Model::write_state`]; refuses bad bytes.
    fn read_state(bytes: &[u8]) -> Result<Self, String>;
}
