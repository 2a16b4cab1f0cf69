//! The `OfpidArm2` FMU binary: FMI 2.0 Co-Simulation symbols for the paper's two-link arm.
#![allow(non_snake_case)]

ofpid_fmu::export_fmi2!(ofpid_fmu::arm::OfpidArm2);
