//! `ofpid-plant`: robot models and the closed loop for the ofpid regulator.
//!
//! * [`Plant`]: the rigid-body contract of an `N`-joint robot (`M`, `C`, `G`, `U`, `D`,
//!   Coulomb levels), and [`TwoLinkArm`], the paper's example arm with Table I
//!   ([`ArmParams`]) as defaults.
//! * [`UrdfPlant`]: any serial chain of up to [`MAX_JOINTS`] revolute joints read from a URDF
//!   ([`UrdfChain`]), by recursive Newton-Euler and composite rigid body; `data/arm2.urdf` is
//!   the paper's arm.
//! * [`RobotSim`]: integration under a torque held over each step ([`Integrator`]: fixed-step
//!   RK4 with substeps, 10 us by default, or adaptive Dormand-Prince 5(4) at a tolerance, the
//!   default of [`SimSettings`]), Coulomb friction with exact stiction (stops and breakaways
//!   located as events), and a brake. [`ArmSim`] is the arm's.
//! * [`Sensor`] (seeded uniform noise, encoder quantisation) and [`Actuator`] (torque
//!   quantisation, delay in samples).
//! * [`ClosedLoop`] and [`simulate`]: regulator + robot + sensor + actuator, sample by sample,
//!   giving a [`Trace`] and its [`Metrics`].
//!
//! Units throughout: rad, rad/s, N m, s.

pub mod actuator;
pub mod arm;
pub mod closed_loop;
pub mod error;
pub mod metrics;
pub mod plant;
pub mod rigid_body;
pub mod robot;
pub mod sensor;
pub mod trace;
pub mod urdf;
pub mod wire;

pub use actuator::{Actuator, ActuatorConfig};
pub use arm::{ArmParams, TwoLinkArm};
pub use closed_loop::{
    sample_count, simulate, simulate_metrics, ClosedLoop, IntegratorKind, SimResult, SimSettings,
    DEFAULT_ERROR_BOUND, DEFAULT_MAX_STEPS,
};
pub use error::{Divergence, SimError};
pub use metrics::{Metrics, MetricsAccumulator};
pub use plant::{Coulomb, Plant, TrigDegrees};
pub use rigid_body::{UrdfPlant, STANDARD_GRAVITY};
pub use robot::{
    Integrator, PlantState, RobotSim, DEFAULT_SUBSTEP, DEFAULT_TOLERANCE, VELOCITY_ERROR_TIME,
};
pub use sensor::{Sensor, SensorConfig};
pub use trace::{Sample, Trace};
pub use urdf::{ChainSpec, JointLimit, UrdfChain, UrdfError, MAX_JOINTS};
pub use wire::FloatWire;

pub use ofpid_core::Vector;

/// An `N` x `N` matrix (kg m^2 for inertia, N m s for damping).
pub type Matrix<const N: usize> = nalgebra::SMatrix<f64, N, N>;

/// The paper's two-link arm being integrated.
pub type ArmSim = RobotSim<TwoLinkArm, 2>;

impl ArmSim {
    /// An arm simulator from parameters (validated) and an initial state.
    pub fn from_params(params: ArmParams, state: PlantState<2>) -> Result<Self, SimError> {
        let arm = TwoLinkArm::new(params).map_err(SimError::config("plant"))?;
        RobotSim::new(arm, state)
    }
}
