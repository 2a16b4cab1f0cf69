//! Plants shared by the integration tests.
#![allow(dead_code)]

use ofpid_plant::{Coulomb, Matrix, Plant, Vector};

/// One joint with inertia `m`, Coulomb level `f`, no gravity or damping.
#[derive(Debug, Clone, Copy)]
pub struct Block {
    /// inertia (kg m^2)
    pub m: f64,
    /// Coulomb level (N m)
    pub f: f64,
}

impl Plant<1> for Block {
    fn mass_matrix(&self, _: &Vector<1>) -> Matrix<1> {
        Matrix::<1>::new(self.m)
    }
    fn coriolis_matrix(&self, _: &Vector<1>, _: &Vector<1>) -> Matrix<1> {
        Matrix::<1>::zeros()
    }
    fn gravity(&self, _: &Vector<1>) -> Vector<1> {
        Vector::<1>::zeros()
    }
    fn potential_energy(&self, _: &Vector<1>) -> f64 {
        0.0
    }
    fn viscous_friction(&self) -> Vector<1> {
        Vector::<1>::zeros()
    }
    fn coulomb_friction(&self) -> Coulomb<1> {
        Coulomb {
            positive: Vector::<1>::new(self.f),
            negative: Vector::<1>::new(self.f),
        }
    }
}
