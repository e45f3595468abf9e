//! # vssea-core
//!
//! The Rust core of vssea, a toolkit for the Variable Stiffness Series Elastic Actuator of
//! Sariyildiz et al. ("Design and Control of a Novel Variable Stiffness Series Elastic
//! Actuator"; equation numbers below are the paper's).
//!
//! The folders are the layers, in order from the mechanism up; a layer uses those before it
//! (and `link::protocol`'s plain data types: the calibration and the device status a reading
//! carries):
//!
//! - [`mechanism`]: the leaf as an elastica (Eqs. 5-7, the roller contact) and the variable
//!   stiffness mechanism (the paper's small deflection model, Eqs. 8, 9, 11, and the large one).
//! - [`config`]: every physical parameter of the actuator, validated once.
//! - [`map`]: precomputed torque / stiffness / motor-2 load maps with allocation-free lookups.
//! - [`plant`]: the three-body dynamics of Eq. 1, the sensors, the hardware interfaces.
//! - [`control`]: the PIDs of Eqs. 12-14, the stiffness loop, references, calibration.
//! - [`sim`]: scenarios (an experiment as plain data) run in virtual time.
//! - [`realtime`]: the manager on absolute deadlines, the host's safety monitor, scheduling.
//! - [`link`]: the wire protocol, the UDP host and device emulator, the bench's device file.
//!
//! The crate is `#![no_std]`; the `alloc` feature adds owning map tables, `std` adds map
//! building conveniences, TOML and file I/O. Units are SI and radians throughout.
#![no_std]
#![deny(missing_docs)]

#[cfg(feature = "alloc")]
extern crate alloc;
#[cfg(feature = "std")]
extern crate std;

pub mod config;
pub mod control;
#[cfg(feature = "std")]
pub mod diag;
pub mod error;
pub mod fault;
pub mod link;
pub mod map;
pub mod mechanism;
#[cfg(feature = "std")]
pub mod overlay;
#[cfg(feature = "std")]
pub mod par;
pub mod plant;
pub mod realtime;
pub mod sim;

pub use config::ActuatorConfig;
pub use error::{ConfigError, ElasticaError, MapError};
