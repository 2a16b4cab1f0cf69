//! [`RobotPlant`]: the robot a configuration describes, as one [`Plant<N>`] type that every
//! front end simulates: the paper's two-link arm (`[plant]` Table I, the default), or a
//! serial chain read from a URDF file (`[plant] urdf`).
//!
//! The two-link arm is a `Plant<2>`; behind a `RobotPlant<N>` (built only when `N = 2`) each
//! call copies its vectors to and from the arm's fixed size, which changes no value, so a run
//! of the arm gives the same bits as the arm alone.

use std::path::Path;

use ofpid_core::Vector;
use ofpid_plant::{
    ArmParams, ChainSpec, Coulomb, Matrix, Plant, SimError, TrigDegrees, TwoLinkArm, UrdfChain,
    UrdfError, UrdfPlant,
};

use crate::config::PlantConfig;
use crate::error::SetupError;

/// The configured robot: the paper's arm or a URDF chain, with `N` joints.
#[derive(Debug, Clone, PartialEq)]
pub enum RobotPlant<const N: usize> {
    /// The paper's two-link arm (`N` is 2).
    Arm(TwoLinkArm),
    /// A serial chain of revolute joints from a URDF file.
    Urdf(Box<UrdfPlant<N>>),
}

impl<const N: usize> RobotPlant<N> {
    /// The plant of `[plant]`; a relative `urdf` path is taken from `dir` (the configuration
    /// file's folder).
    pub fn new(config: &PlantConfig, dir: Option<&Path>) -> Result<Self, SetupError> {
        let Some(file) = &config.urdf else {
            if N != 2 {
                return Err(SetupError::ArmJoints { joints: N });
            }
            let arm = TwoLinkArm::new(config.arm()).map_err(SimError::config("plant"))?;
            return Ok(RobotPlant::Arm(arm));
        };
        let path = match dir {
            Some(d) if file.is_relative() => d.join(file),
            _ => file.clone(),
        };
        let spec = ChainSpec {
            base: config.base_link.clone(),
            tip: config.tip_link.clone(),
        };
        let urdf = |error: UrdfError| SetupError::Urdf {
            path: path.clone(),
            error,
        };
        let chain = UrdfChain::from_file(&path, &spec).map_err(urdf)?;
        if chain.joint_count() != N {
            return Err(SetupError::UrdfJoints {
                path: path.clone(),
                found: chain.joint_count(),
                expected: N,
            });
        }
        let mut plant = UrdfPlant::<N>::new(&chain).map_err(urdf)?;
        let vector = |field, v: &[f64]| crate::error::joint_vector::<N>("plant", field, v);
        if let Some(d) = &config.damping {
            plant = plant.with_damping(vector("damping", d)?).map_err(urdf)?;
        }
        if let Some(f) = &config.friction {
            let l = vector("friction", f)?;
            plant = plant
                .with_coulomb(Coulomb {
                    positive: l,
                    negative: l,
                })
                .map_err(urdf)?;
        }
        // `coulomb = false` switches the Coulomb friction off, as for the arm
        if !config.coulomb {
            plant = plant.with_coulomb(Coulomb::zero()).map_err(urdf)?;
        }
        Ok(RobotPlant::Urdf(Box::new(plant)))
    }

    /// The two-link arm's parameters, if this is the arm.
    pub fn arm_params(&self) -> Option<ArmParams> {
        match self {
            RobotPlant::Arm(a) => Some(*a.params()),
            RobotPlant::Urdf(_) => None,
        }
    }

    /// The URDF plant, if this is one.
    pub fn urdf(&self) -> Option<&UrdfPlant<N>> {
        match self {
            RobotPlant::Arm(_) => None,
            RobotPlant::Urdf(u) => Some(u),
        }
    }
}

// The arm is only built for N = 2 (`RobotPlant::new`), so these copies keep every value.
fn to2<const N: usize>(v: &Vector<N>) -> Vector<2> {
    Vector::<2>::from_column_slice(v.as_slice())
}
fn from2<const N: usize>(v: Vector<2>) -> Vector<N> {
    Vector::<N>::from_column_slice(v.as_slice())
}
fn from2m<const N: usize>(m: Matrix<2>) -> Matrix<N> {
    Matrix::<N>::from_column_slice(m.as_slice())
}

impl<const N: usize> Plant<N> for RobotPlant<N> {
    fn mass_matrix(&self, q: &Vector<N>) -> Matrix<N> {
        match self {
            RobotPlant::Arm(a) => from2m(a.mass_matrix(&to2(q))),
            RobotPlant::Urdf(u) => u.mass_matrix(q),
        }
    }
    fn coriolis_matrix(&self, q: &Vector<N>, dq: &Vector<N>) -> Matrix<N> {
        match self {
            RobotPlant::Arm(a) => from2m(a.coriolis_matrix(&to2(q), &to2(dq))),
            RobotPlant::Urdf(u) => u.coriolis_matrix(q, dq),
        }
    }
    fn gravity(&self, q: &Vector<N>) -> Vector<N> {
        match self {
            RobotPlant::Arm(a) => from2(a.gravity(&to2(q))),
            RobotPlant::Urdf(u) => u.gravity(q),
        }
    }
    fn potential_energy(&self, q: &Vector<N>) -> f64 {
        match self {
            RobotPlant::Arm(a) => a.potential_energy(&to2(q)),
            RobotPlant::Urdf(u) => u.potential_energy(q),
        }
    }
    fn viscous_friction(&self) -> Vector<N> {
        match self {
            RobotPlant::Arm(a) => from2(a.viscous_friction()),
            RobotPlant::Urdf(u) => u.viscous_friction(),
        }
    }
    fn coulomb_friction(&self) -> Coulomb<N> {
        match self {
            RobotPlant::Arm(a) => {
                let c = a.coulomb_friction();
                Coulomb {
                    positive: from2(c.positive),
                    negative: from2(c.negative),
                }
            }
            RobotPlant::Urdf(u) => u.coulomb_friction(),
        }
    }
    fn trig_degrees(&self) -> Option<TrigDegrees<N>> {
        match self {
            RobotPlant::Arm(a) => a.trig_degrees().map(|d| {
                let mut out = TrigDegrees {
                    mass: [0; N],
                    potential: [0; N],
                };
                out.mass.copy_from_slice(&d.mass);
                out.potential.copy_from_slice(&d.potential);
                out
            }),
            RobotPlant::Urdf(u) => u.trig_degrees(),
        }
    }
    fn coriolis_torque(&self, q: &Vector<N>, dq: &Vector<N>) -> Vector<N> {
        match self {
            RobotPlant::Arm(a) => from2(a.coriolis_torque(&to2(q), &to2(dq))),
            RobotPlant::Urdf(u) => u.coriolis_torque(q, dq),
        }
    }
    fn mass_and_bias(&self, q: &Vector<N>, dq: &Vector<N>) -> (Matrix<N>, Vector<N>) {
        match self {
            RobotPlant::Arm(a) => {
                let (m, b) = a.mass_and_bias(&to2(q), &to2(dq));
                (from2m(m), from2(b))
            }
            RobotPlant::Urdf(u) => u.mass_and_bias(q, dq),
        }
    }
    fn kinetic_energy(&self, q: &Vector<N>, dq: &Vector<N>) -> f64 {
        match self {
            RobotPlant::Arm(a) => a.kinetic_energy(&to2(q), &to2(dq)),
            RobotPlant::Urdf(u) => u.kinetic_energy(q, dq),
        }
    }
    fn energy(&self, q: &Vector<N>, dq: &Vector<N>) -> f64 {
        match self {
            RobotPlant::Arm(a) => a.energy(&to2(q), &to2(dq)),
            RobotPlant::Urdf(u) => u.energy(q, dq),
        }
    }
}
