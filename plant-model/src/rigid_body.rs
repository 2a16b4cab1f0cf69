//! [`UrdfPlant`]: the rigid-body dynamics of a serial chain of `N` revolute joints, a
//! [`Plant<N>`] built from a [`UrdfChain`].
//!
//! The standard algorithms of rigid-body dynamics (Featherstone, *Rigid Body Dynamics
//! Algorithms*, 2008), written on 3-vectors in each body's frame:
//!
//! * **recursive Newton-Euler** (RNEA) for the bias torque `C(q, q') q' + G(q)`: velocities
//!   and accelerations outward from the base (its acceleration set to `-g`, so gravity comes
//!   in as an upward acceleration of the base), the net force of each body inward, each
//!   joint's torque the projection on its axis; with `q' = 0` it gives `G(q)` alone, with
//!   `g = 0` the Coriolis/centrifugal torque alone;
//! * **composite rigid body** (CRBA) for `M(q)`: each body's inertia accumulated inward into
//!   the composite inertia of its subtree, `M_ij = s_i . (X I^c_j s_j)`;
//! * the Coriolis *matrix* `C(q, q')` by the factorisation of Echeandia and Wensing (2021),
//!   `C = sum_i J_i^T (I_i dJ_i/dt + B_i(v_i) J_i)` with `B_i` the body Coriolis matrix, which
//!   makes `M' - 2C` skew-symmetric (the property the paper's proof uses) and `C q'` equal to
//!   the RNEA's term. It costs more and is not on the integrator's path.
//!
//! Everything is precomputed at load ([`UrdfChain`]), stored in fixed-size arrays: an
//! evaluation allocates nothing. Friction is the model's: `D` from `<dynamics damping>` and
//! symmetric Coulomb levels from `<dynamics friction>`, each overridable; the stiction itself
//! is [`crate::RobotSim`]'s (the same code as for [`crate::TwoLinkArm`]).

use crate::plant::{Coulomb, Plant, TrigDegrees};
use crate::urdf::{BodyInertia, JointLimit, Transform, UrdfChain, UrdfError, MAX_JOINTS};
use crate::{Matrix, Vector};
use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};

/// Standard gravity along `-z` of the base frame (m/s^2): Pinocchio's default too.
pub const STANDARD_GRAVITY: [f64; 3] = [0.0, 0.0, -9.81];

/// One moving body, as the algorithms use it.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Body {
    /// Joint frame at `q = 0` in the parent body's frame.
    tree: Transform,
    /// Unit axis in the body frame.
    axis: Vector3<f64>,
    /// `axis axis^T`, for Rodrigues' formula.
    axis_outer: Matrix3<f64>,
    /// Cross-product matrix of `axis`.
    axis_cross: Matrix3<f64>,
    /// Inertia about the body origin.
    inertia: BodyInertia,
}

/// A serial chain of `N` revolute joints loaded from a URDF (`N <= 12`).
///
/// Units: rad, rad/s, N m, kg, m; gravity m/s^2 in the base frame.
#[derive(Debug, Clone, PartialEq)]
pub struct UrdfPlant<const N: usize> {
    bodies: [Body; N],
    gravity: Vector3<f64>,
    damping: Vector<N>,
    coulomb: Coulomb<N>,
    limits: [JointLimit; N],
    names: [String; N],
}

/// Cross-product matrix `[v]x` with `[v]x w = v x w`.
fn cross(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

impl<const N: usize> UrdfPlant<N> {
    /// The plant of a chain with exactly `N` actuated joints, with [`STANDARD_GRAVITY`] and the
    /// URDF's damping and friction. A chain edited by hand is checked again (finite numbers,
    /// bodies with mass, unit axes, friction `>= 0`).
    pub fn new(chain: &UrdfChain) -> Result<Self, UrdfError> {
        if chain.joints.len() != N {
            return Err(UrdfError::JointCount {
                expected: N,
                found: chain.joints.len(),
            });
        }
        if N > MAX_JOINTS {
            return Err(UrdfError::TooManyJoints {
                found: N,
                max: MAX_JOINTS,
            });
        }
        // the chain's fields are public: check what the algorithms rely on again
        for j in &chain.joints {
            let b = &j.inertia;
            let numbers = b
                .about_origin
                .iter()
                .chain(b.first_moment.iter())
                .chain(j.tree.rot.iter())
                .chain(j.tree.pos.iter())
                .chain(j.axis.iter());
            if numbers.chain([&b.mass]).any(|x| !x.is_finite()) {
                return Err(UrdfError::NonFinite {
                    element: "joint",
                    name: j.name.clone(),
                    field: "body",
                    value: f64::NAN,
                });
            }
            if b.mass <= 0.0 {
                return Err(UrdfError::MissingInertial {
                    link: j.link.clone(),
                    joint: j.name.clone(),
                });
            }
            if (j.axis.norm() - 1.0).abs() > 1e-12 {
                return Err(UrdfError::BadAxis {
                    joint: j.name.clone(),
                });
            }
            for (field, v) in [("damping", j.damping), ("friction", j.friction)] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(UrdfError::Negative {
                        element: "joint",
                        name: j.name.clone(),
                        field,
                        value: v,
                    });
                }
            }
        }
        let bodies = core::array::from_fn(|i| {
            let j = &chain.joints[i];
            Body {
                tree: j.tree,
                axis: j.axis,
                axis_outer: j.axis * j.axis.transpose(),
                axis_cross: cross(&j.axis),
                inertia: j.inertia,
            }
        });
        let friction = Vector::<N>::from_fn(|i, _| chain.joints[i].friction);
        Ok(Self {
            bodies,
            gravity: Vector3::from(STANDARD_GRAVITY),
            damping: Vector::<N>::from_fn(|i, _| chain.joints[i].damping),
            coulomb: Coulomb {
                positive: friction,
                negative: friction,
            },
            limits: core::array::from_fn(|i| chain.joints[i].limit),
            names: core::array::from_fn(|i| chain.joints[i].name.clone()),
        })
    }

    /// Replaces gravity (m/s^2, base frame; `[0, 0, 0]` for none). Each entry must be finite.
    pub fn with_gravity(mut self, g: [f64; 3]) -> Result<Self, UrdfError> {
        if let Some(&value) = g.iter().find(|x| !x.is_finite()) {
            return Err(UrdfError::BadOverride {
                field: "gravity",
                joint: 0,
                value,
            });
        }
        self.gravity = Vector3::from(g);
        Ok(self)
    }

    /// Replaces the viscous friction `D` (N m s per joint, each finite and `>= 0`).
    pub fn with_damping(mut self, d: Vector<N>) -> Result<Self, UrdfError> {
        check_levels("damping", &d)?;
        self.damping = d;
        Ok(self)
    }

    /// Replaces the Coulomb levels (N m, each finite and `>= 0`; they may differ by direction).
    pub fn with_coulomb(mut self, c: Coulomb<N>) -> Result<Self, UrdfError> {
        check_levels("friction_positive", &c.positive)?;
        check_levels("friction_negative", &c.negative)?;
        self.coulomb = c;
        Ok(self)
    }

    /// Gravity (m/s^2, base frame).
    pub fn gravity_vector(&self) -> [f64; 3] {
        self.gravity.into()
    }

    /// The URDF `<limit>` of each joint (rad, rad/s, N m).
    pub fn limits(&self) -> &[JointLimit; N] {
        &self.limits
    }

    /// The joints' names in the URDF, base to tip.
    pub fn joint_names(&self) -> &[String; N] {
        &self.names
    }

    /// Each body's frame relative to its parent's at positions `q` (rad).
    fn kinematics(&self, q: &Vector<N>) -> [Transform; N] {
        core::array::from_fn(|i| {
            let b = &self.bodies[i];
            let (s, c) = q[i].sin_cos();
            // Rodrigues: rotation by q about the unit axis
            let rot = Matrix3::identity() * c + b.axis_cross * s + b.axis_outer * (1.0 - c);
            Transform {
                rot: b.tree.rot * rot,
                pos: b.tree.pos,
            }
        })
    }

    /// RNEA with `q'' = 0`: `C(q, q') q' + G(q)` for gravity `g` (N m).
    fn rnea(&self, x: &[Transform; N], dq: &Vector<N>, g: &Vector3<f64>) -> Vector<N> {
        let mut n = [Vector3::zeros(); N];
        let mut f = [Vector3::zeros(); N];
        // the base: at rest, accelerating at -g
        let (mut wp, mut vp) = (Vector3::zeros(), Vector3::zeros());
        let (mut adp, mut alp) = (Vector3::zeros(), -g);
        for i in 0..N {
            let b = &self.bodies[i];
            let rt = x[i].rot.transpose();
            let p = &x[i].pos;
            let sq = b.axis * dq[i];
            let wi = rt * wp + sq;
            let vi = rt * (vp + wp.cross(p));
            let adi = rt * adp + wi.cross(&sq);
            let ali = rt * (alp + adp.cross(p)) + vi.cross(&sq);
            let m = b.inertia.mass;
            let h = &b.inertia.first_moment;
            let io = &b.inertia.about_origin;
            // momentum I v and the net force I a + v x* I v
            let nv = io * wi + h.cross(&vi);
            let fv = vi * m - h.cross(&wi);
            n[i] = io * adi + h.cross(&ali) + wi.cross(&nv) + vi.cross(&fv);
            f[i] = ali * m - h.cross(&adi) + wi.cross(&fv);
            (wp, vp, adp, alp) = (wi, vi, adi, ali);
        }
        let mut tau = Vector::<N>::zeros();
        for i in (0..N).rev() {
            tau[i] = self.bodies[i].axis.dot(&n[i]);
            if i > 0 {
                let rf = x[i].rot * f[i];
                n[i - 1] += x[i].rot * n[i] + x[i].pos.cross(&rf);
                f[i - 1] += rf;
            }
        }
        tau
    }

    /// CRBA: `M(q)` (kg m^2).
    fn crba(&self, x: &[Transform; N]) -> Matrix<N> {
        let mut comp: [BodyInertia; N] = core::array::from_fn(|i| self.bodies[i].inertia);
        for i in (1..N).rev() {
            let moved = comp[i].transformed(&x[i]);
            comp[i - 1] = comp[i - 1].plus(&moved);
        }
        let mut m = Matrix::<N>::zeros();
        for i in 0..N {
            let s = &self.bodies[i].axis;
            // the force I^c_i s_i, carried inward joint by joint
            let mut n = comp[i].about_origin * s;
            let mut f = s.cross(&comp[i].first_moment);
            m[(i, i)] = s.dot(&n);
            for j in (0..i).rev() {
                let rf = x[j + 1].rot * f;
                n = x[j + 1].rot * n + x[j + 1].pos.cross(&rf);
                f = rf;
                let mij = self.bodies[j].axis.dot(&n);
                m[(i, j)] = mij;
                m[(j, i)] = mij;
            }
        }
        m
    }

    /// Each body's pose in the base frame.
    fn world_poses(&self, x: &[Transform; N]) -> [Transform; N] {
        let mut out = [Transform::identity(); N];
        let mut t = Transform::identity();
        for i in 0..N {
            t = t.then(&x[i]);
            out[i] = t;
        }
        out
    }
}

fn check_levels<const N: usize>(field: &'static str, v: &Vector<N>) -> Result<(), UrdfError> {
    match v.iter().position(|x| !(x.is_finite() && *x >= 0.0)) {
        Some(joint) => Err(UrdfError::BadOverride {
            field,
            joint,
            value: v[joint],
        }),
        None => Ok(()),
    }
}

/// 6x6 spatial inertia `[[I_o, [h]x], [[h]x^T, m 1]]` (angular part first).
fn spatial_inertia(b: &BodyInertia) -> Matrix6<f64> {
    let hx = cross(&b.first_moment);
    let mut s = Matrix6::zeros();
    s.fixed_view_mut::<3, 3>(0, 0).copy_from(&b.about_origin);
    s.fixed_view_mut::<3, 3>(0, 3).copy_from(&hx);
    s.fixed_view_mut::<3, 3>(3, 0).copy_from(&hx.transpose());
    s.fixed_view_mut::<3, 3>(3, 3)
        .copy_from(&(Matrix3::identity() * b.mass));
    s
}

/// Motion cross product matrix `v x` of a spatial velocity `(w, v)`.
fn crm(v: &Vector6<f64>) -> Matrix6<f64> {
    let wx = cross(&v.fixed_rows::<3>(0).into());
    let vx = cross(&v.fixed_rows::<3>(3).into());
    let mut s = Matrix6::zeros();
    s.fixed_view_mut::<3, 3>(0, 0).copy_from(&wx);
    s.fixed_view_mut::<3, 3>(3, 0).copy_from(&vx);
    s.fixed_view_mut::<3, 3>(3, 3).copy_from(&wx);
    s
}

/// `f bar-x`: the matrix with `(f bar-x) v = v x* f` for a spatial force `f = (n, f)`.
fn crf_bar(f: &Vector6<f64>) -> Matrix6<f64> {
    let nx = cross(&f.fixed_rows::<3>(0).into());
    let fx = cross(&f.fixed_rows::<3>(3).into());
    let mut s = Matrix6::zeros();
    s.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-nx));
    s.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-fx));
    s.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-fx));
    s
}

impl<const N: usize> Plant<N> for UrdfPlant<N> {
    fn mass_matrix(&self, q: &Vector<N>) -> Matrix<N> {
        self.crba(&self.kinematics(q))
    }

    fn coriolis_matrix(&self, q: &Vector<N>, dq: &Vector<N>) -> Matrix<N> {
        let poses = self.world_poses(&self.kinematics(q));
        // in the base frame: joint motion subspaces S_i, body velocities V_i, dS_i/dt = V_i x S_i
        let mut s = [Vector6::zeros(); N];
        let mut sdot = [Vector6::zeros(); N];
        let mut p = [Vector6::zeros(); N]; // running sum of I_i dJ/dt + B_i J over bodies >= i
        let mut vel = Vector6::zeros();
        let mut inertia = [Matrix6::zeros(); N];
        let mut bmat = [Matrix6::zeros(); N];
        for i in 0..N {
            let w = poses[i].rot * self.bodies[i].axis;
            let lin = poses[i].pos.cross(&w);
            s[i] = Vector6::new(w.x, w.y, w.z, lin.x, lin.y, lin.z);
            vel += s[i] * dq[i];
            sdot[i] = crm(&vel) * s[i];
            let iw = spatial_inertia(&self.bodies[i].inertia.transformed(&poses[i]));
            let cm = crm(&vel);
            // B = (v x* I - I v x + (I v) bar-x) / 2, with v x* = -(v x)^T
            bmat[i] = (-cm.transpose() * iw - iw * cm + crf_bar(&(iw * vel))) * 0.5;
            inertia[i] = iw;
        }
        let mut c = Matrix::<N>::zeros();
        for k in 0..N {
            // P_k(i) = sum over bodies i' >= max(i, k) of I_i' dS_k + B_i' S_k
            let mut acc = Vector6::zeros();
            for i in (0..N).rev() {
                if i >= k {
                    acc += inertia[i] * sdot[k] + bmat[i] * s[k];
                }
                p[i] = acc;
            }
            for j in 0..N {
                c[(j, k)] = s[j].dot(&p[j.max(k)]);
            }
        }
        c
    }

    fn coriolis_torque(&self, q: &Vector<N>, dq: &Vector<N>) -> Vector<N> {
        self.rnea(&self.kinematics(q), dq, &Vector3::zeros())
    }

    fn gravity(&self, q: &Vector<N>) -> Vector<N> {
        self.rnea(&self.kinematics(q), &Vector::zeros(), &self.gravity)
    }

    fn mass_and_bias(&self, q: &Vector<N>, dq: &Vector<N>) -> (Matrix<N>, Vector<N>) {
        let x = self.kinematics(q);
        let bias = self.rnea(&x, dq, &self.gravity) + self.damping.component_mul(dq);
        (self.crba(&x), bias)
    }

    fn potential_energy(&self, q: &Vector<N>) -> f64 {
        let poses = self.world_poses(&self.kinematics(q));
        // U = -sum m_i g . c_i, with m_i c_i the first moment in the base frame
        (0..N)
            .map(|i| {
                -self
                    .gravity
                    .dot(&self.bodies[i].inertia.transformed(&poses[i]).first_moment)
            })
            .sum()
    }

    fn viscous_friction(&self) -> Vector<N> {
        self.damping
    }

    fn coulomb_friction(&self) -> Coulomb<N> {
        self.coulomb
    }

    /// A serial chain of revolute joints on a fixed base ([`TrigDegrees::serial_chain`]).
    fn trig_degrees(&self) -> Option<TrigDegrees<N>> {
        Some(TrigDegrees::serial_chain())
    }
}
