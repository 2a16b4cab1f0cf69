//! The `OfpidController` FMU binary: FMI 2.0 Co-Simulation symbols for
//! `OfpidController<JOINTS>`. The joint count is fixed at build time by the environment
//! variable `OFPID_FMU_JOINTS` (default 2), which `cargo xtask fmu --joints N` sets.
#![allow(non_snake_case)]

/// Number of joints of this build.
pub const JOINTS: usize = ofpid_fmu::controller::joints_from_env(option_env!("OFPID_FMU_JOINTS"));

ofpid_fmu::export_fmi2!(ofpid_fmu::controller::OfpidController<JOINTS>);
