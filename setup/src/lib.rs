//! `ofpid-setup`: the one configuration of an ofpid job, from the TOML file to the parts.
//!
//! Two stages, as ripgrep reads its flags:
//! - [`Config`]: the file as written (serde, `deny_unknown_fields`). It is never rewritten:
//!   what [`Config::to_toml`] prints is what the user wrote, with defaults filled in.
//! - [`Setup`]: the configuration resolved and validated once, with everything derived from
//!   it (the regulator, the arm, the bus's sensor and actuator models, the drives' COB-IDs and
//!   scalings, the driver's timing derived from the regulator's sample period `T`). Front ends
//!   and tests build the closed loop, the CAN driver and the virtual drive from it and from
//!   nothing else, so they cannot disagree.
//!
//! [`Preset`] holds the built-in configurations (the paper's example under both readings of
//! its gains).

#![deny(missing_docs, missing_debug_implementations, unsafe_op_in_unsafe_fn)]

pub mod config;
pub mod error;
pub mod preset;
pub mod setup;

pub use config::{describe, Config, Setting};
pub use error::SetupError;
pub use preset::Preset;
pub use setup::{CanSetup, Setup, JOINTS};
