//! The variable table: one Rust list per model that drives `fmi2Get*`/`fmi2Set*` and the
//! generated `modelDescription.xml`.
//!
//! A [`Variable`] carries everything the XML needs (name, causality, variability, unit,
//! start, dependencies) and a model-specific `key` that the model matches on to read or
//! write the value. Value references are the positions in the table, so a lookup is an index.
//! Start values in the table are applied to every new instance by the glue, so the XML and
//! the instance cannot disagree.

/// `causality` attribute.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Causality {
    /// Set by the user before or during the simulation.
    Parameter,
    /// Set by the master at communication points.
    Input,
    /// Read by the master.
    Output,
}

/// `variability` attribute.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variability {
    /// Settable only before `fmi2ExitInitializationMode`.
    Fixed,
    /// Settable between steps.
    Tunable,
    /// Changes only at sample instants.
    Discrete,
    /// Changes continuously in time.
    Continuous,
}

/// Type and start value of a variable.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Kind {
    /// `<Real>` with a unit and, for inputs and parameters, a start value.
    Real {
        /// Unit name from [`crate::description::UNITS`] or `None` for dimensionless.
        unit: Option<&'static str>,
        /// Start value (`None` for calculated outputs).
        start: Option<f64>,
    },
    /// `<Integer>`.
    Integer {
        /// Start value.
        start: Option<i32>,
        /// Smallest legal value (`min` attribute), if the model refuses anything below it.
        min: Option<i32>,
    },
    /// `<Boolean>`.
    Boolean {
        /// Start value.
        start: Option<bool>,
    },
}

impl Kind {
    /// XML element name.
    pub fn type_name(&self) -> &'static str {
        match self {
            Kind::Real { .. } => "Real",
            Kind::Integer { .. } => "Integer",
            Kind::Boolean { .. } => "Boolean",
        }
    }
}

/// One scalar variable of a model.
#[derive(Debug, Clone, PartialEq)]
pub struct Variable<K> {
    /// Value reference (= position in the table).
    pub vr: u32,
    /// Structured name, e.g. `q[1]`.
    pub name: String,
    /// Human description with the unit spelled out.
    pub description: String,
    /// Causality.
    pub causality: Causality,
    /// Variability.
    pub variability: Variability,
    /// Type, unit and start value.
    pub kind: Kind,
    /// For outputs: value references of the inputs it depends on directly (feedthrough).
    pub output_dependencies: Vec<u32>,
    /// For outputs: value references of inputs/parameters it depends on at initialisation.
    pub initial_dependencies: Vec<u32>,
    /// The model's own handle for this variable.
    pub key: K,
}

impl<K> Variable<K> {
    /// Whether the master may set this variable in the given phase.
    pub fn settable(&self, initialised: bool) -> Result<(), &'static str> {
        match (self.causality, self.variability, initialised) {
            (Causality::Output, _, _) => Err("is an output and cannot be set"),
            (Causality::Parameter, Variability::Fixed, true) => {
                Err("is a fixed parameter and can only be set before fmi2ExitInitializationMode")
            }
            _ => Ok(()),
        }
    }

    /// The `initial` attribute written into the XML.
    pub fn initial(&self) -> &'static str {
        match self.causality {
            Causality::Output => "calculated",
            _ => "exact",
        }
    }
}

/// Builds a table with value references assigned in order.
#[derive(Debug)]
pub struct TableBuilder<K> {
    vars: Vec<Variable<K>>,
}

impl<K> Default for TableBuilder<K> {
    fn default() -> Self {
        Self { vars: Vec::new() }
    }
}

impl<K> TableBuilder<K> {
    /// Adds a variable and returns its value reference.
    pub fn push(
        &mut self,
        name: impl Into<String>,
        description: impl Into<String>,
        causality: Causality,
        variability: Variability,
        kind: Kind,
        key: K,
    ) -> u32 {
        let vr = self.vars.len() as u32;
        self.vars.push(Variable {
            vr,
            name: name.into(),
            description: description.into(),
            causality,
            variability,
            kind,
            output_dependencies: Vec::new(),
            initial_dependencies: Vec::new(),
            key,
        });
        vr
    }

    /// Declares that output `output` depends directly on `inputs` (and at initialisation on
    /// `inputs` plus `parameters`).
    pub fn depends(&mut self, output: u32, inputs: &[u32], parameters: &[u32]) {
        let v = &mut self.vars[output as usize];
        v.output_dependencies = inputs.to_vec();
        let mut init: Vec<u32> = inputs.iter().chain(parameters).copied().collect();
        init.sort_unstable();
        init.dedup();
        v.initial_dependencies = init;
    }

    /// The finished table.
    pub fn build(self) -> Vec<Variable<K>> {
        self.vars
    }
}

/// A real-valued variable with a unit and a start value.
pub fn real(unit: Option<&'static str>, start: f64) -> Kind {
    Kind::Real {
        unit,
        start: Some(start),
    }
}

/// A calculated real output.
pub fn real_out(unit: Option<&'static str>) -> Kind {
    Kind::Real { unit, start: None }
}
