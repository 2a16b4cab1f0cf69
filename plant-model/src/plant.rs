//! The [`Plant`] contract: the rigid-body model of an `N`-joint robot (eq. 1 of the paper).
//!
//! ```text
//! M(q) q'' + C(q, q') q' + D q' + f_c + G(q) = tau
//! ```
//!
//! A plant only *describes* the robot; integrating it (with stiction) is the job of
//! [`crate::RobotSim`]. The trait has no generic methods, so `dyn Plant<N>` works.

use crate::{Matrix, Vector};

/// Coulomb friction levels of each joint (N m, all `>= 0`).
///
/// A sliding joint feels `+positive[i]` (opposing motion) when `q'_i > 0` and
/// `-negative[i]` when `q'_i < 0`. A joint at rest sticks while the torque needed to hold it
/// lies in `[-negative[i], +positive[i]]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Coulomb<const N: usize> {
    /// Level when the joint moves in the positive direction (N m).
    pub positive: Vector<N>,
    /// Level (magnitude) when the joint moves in the negative direction (N m).
    pub negative: Vector<N>,
}

impl<const N: usize> Coulomb<N> {
    /// No Coulomb friction on any joint.
    pub fn zero() -> Self {
        Self {
            positive: Vector::zeros(),
            negative: Vector::zeros(),
        }
    }

    /// `true` if joint `i` has any Coulomb friction (so it can stick).
    pub fn has_friction(&self, i: usize) -> bool {
        self.positive[i] > 0.0 || self.negative[i] > 0.0
    }
}

/// How the dynamics of a robot of revolute joints depend on each joint angle: every entry of
/// `M(q)` and of `C(q, x)` (for fixed `x`) is a trigonometric polynomial of degree at most
/// `mass[k]` in `q_k`, and `U(q)` (so every entry of `G` and of `dG/dq`) one of degree at most
/// `potential[k]`. Bounds of the dynamics between grid points (`ofpid-gains`) rest on these
/// degrees (Bernstein's inequality), so a plant states them only when they are exact bounds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TrigDegrees<const N: usize> {
    /// Degree of `M` and `C` in each joint angle.
    pub mass: [u32; N],
    /// Degree of `U` (and of `G`, `dG/dq`) in each joint angle.
    pub potential: [u32; N],
}

impl<const N: usize> TrigDegrees<N> {
    /// A serial chain of revolute joints on a fixed base: `M` and `C` of degree 2 in every
    /// angle but the first (on which they do not depend: turning the whole chain about the
    /// first axis changes no kinetic energy), `U` of degree 1 in every angle. In the links'
    /// own frames each joint enters the Jacobian columns through one rigid motion about its
    /// axis, whose entries are of degree 1 in its angle (`R(q) = I + sin q K + (1 - cos q) K^2`,
    /// and its adjoint likewise), so `M = sum J^T I J` is of degree 2; a centre of mass is
    /// moved by each joint once, so `U = -sum m g.c` is of degree 1.
    pub fn serial_chain() -> Self {
        let mut mass = [2; N];
        if N > 0 {
            mass[0] = 0;
        }
        Self {
            mass,
            potential: [1; N],
        }
    }
}

/// Rigid `N`-joint robot: `M(q) q'' + C(q, q') q' + D q' + f_c(q') + G(q) = tau`.
///
/// Units: positions rad, velocities rad/s, torques N m, energy J.
pub trait Plant<const N: usize> {
    /// Inertia matrix `M(q)` (kg m^2), symmetric positive definite.
    fn mass_matrix(&self, q: &Vector<N>) -> Matrix<N>;

    /// Coriolis/centrifugal matrix `C(q, q')` (N m s) such that `M' - 2C` is skew-symmetric.
    fn coriolis_matrix(&self, q: &Vector<N>, dq: &Vector<N>) -> Matrix<N>;

    /// Gravity torque `G(q) = dU/dq` (N m).
    fn gravity(&self, q: &Vector<N>) -> Vector<N>;

    /// Potential energy `U(q)` (J), with `G = dU/dq`.
    fn potential_energy(&self, q: &Vector<N>) -> f64;

    /// Diagonal of the viscous friction matrix `D` (N m s), each `>= 0`.
    fn viscous_friction(&self) -> Vector<N>;

    /// Coulomb friction levels (N m); [`Coulomb::zero`] when the model has none.
    fn coulomb_friction(&self) -> Coulomb<N>;

    /// Coriolis/centrifugal torque `C(q, q') q'` (N m). Override when a direct formula is cheaper.
    fn coriolis_torque(&self, q: &Vector<N>, dq: &Vector<N>) -> Vector<N> {
        self.coriolis_matrix(q, dq) * dq
    }

    /// `M(q)` (kg m^2) and the bias torque `C(q, q') q' + D q' + G(q)` (N m) in one call: what
    /// the integrator evaluates at every RK4 stage. Override to share work such as
    /// trigonometry between the terms.
    fn mass_and_bias(&self, q: &Vector<N>, dq: &Vector<N>) -> (Matrix<N>, Vector<N>) {
        let bias = self.coriolis_torque(q, dq)
            + self.viscous_friction().component_mul(dq)
            + self.gravity(q);
        (self.mass_matrix(q), bias)
    }

    /// Kinetic energy `q'^T M(q) q' / 2` (J).
    fn kinetic_energy(&self, q: &Vector<N>, dq: &Vector<N>) -> f64 {
        0.5 * dq.dot(&(self.mass_matrix(q) * dq))
    }

    /// Total mechanical energy, kinetic plus potential (J).
    fn energy(&self, q: &Vector<N>, dq: &Vector<N>) -> f64 {
        self.kinetic_energy(q, dq) + self.potential_energy(q)
    }

    /// The trigonometric degrees of `M`, `C` and `U` in each joint angle ([`TrigDegrees`]), if
    /// the model guarantees them; `None` (the default) for a model that states nothing, whose
    /// bounds between grid points can then not be proven.
    fn trig_degrees(&self) -> Option<TrigDegrees<N>> {
        None
    }
}

impl<const N: usize, P: Plant<N> + ?Sized> Plant<N> for &P {
    fn mass_matrix(&self, q: &Vector<N>) -> Matrix<N> {
        (**self).mass_matrix(q)
    }
    fn coriolis_matrix(&self, q: &Vector<N>, dq: &Vector<N>) -> Matrix<N> {
        (**self).coriolis_matrix(q, dq)
    }
    fn gravity(&self, q: &Vector<N>) -> Vector<N> {
        (**self).gravity(q)
    }
    fn potential_energy(&self, q: &Vector<N>) -> f64 {
        (**self).potential_energy(q)
    }
    fn viscous_friction(&self) -> Vector<N> {
        (**self).viscous_friction()
    }
    fn coulomb_friction(&self) -> Coulomb<N> {
        (**self).coulomb_friction()
    }
    fn coriolis_torque(&self, q: &Vector<N>, dq: &Vector<N>) -> Vector<N> {
        (**self).coriolis_torque(q, dq)
    }
    fn mass_and_bias(&self, q: &Vector<N>, dq: &Vector<N>) -> (Matrix<N>, Vector<N>) {
        (**self).mass_and_bias(q, dq)
    }
    fn trig_degrees(&self) -> Option<TrigDegrees<N>> {
        (**self).trig_degrees()
    }
}
