//! # vssea-core
//!
//! The Rust core of vssea, a toolkit for the Variable Stiffness Series Elastic Actuator of
//! Sariyildiz et al. ("Design and Control of a Novel Variable Stiffness Series Elastic
//! Actuator"; equation numbers below are the paper's).
//!
//! - [`elastica`]: the large-deflection cantilever (Eqs. 5-7) and the roller contact.
//! - [`config`]: every physical parameter of the actuator, validated once.
//! - [`vsam`]: the variable stiffness mechanism: the paper's small deflection model (Eqs. 8,
//!   9, 11) and our large deflection model built on the roller contact.
//! - [`map`]: precomputed torque / stiffness / motor-2 load maps with allocation-free lookups.
//!
//! The crate is `#![no_std]`; the `alloc` feature adds owning map tables, `std` adds map
//! building conveniences, TOML and file I/O. Units are SI and radians throughout.
#![no_std]
#![deny(missing_docs)]

#[cfg(feature = "alloc")]
extern crate alloc;
#[cfg(feature = "std")]
extern crate std;

pub mod calibrate;
pub mod carlson;
pub mod config;
pub mod control;
#[cfg(feature = "std")]
pub mod device;
pub mod dynamics;
pub mod elastica;
pub mod error;
pub mod fault;
pub mod hardware;
pub mod map;
#[cfg(feature = "std")]
pub mod map_io;
pub mod profile;
pub mod protocol;
#[cfg(feature = "std")]
pub mod realtime;
#[cfg(feature = "std")]
pub mod runner;
pub mod safety;
pub mod sensors;
pub mod sim;
#[cfg(feature = "std")]
pub mod spec;
#[cfg(feature = "std")]
pub mod udp;
pub mod vsam;

pub use config::ActuatorConfig;
pub use error::{ConfigError, ElasticaError, MapError};
