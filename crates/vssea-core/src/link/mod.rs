//! The link to a device: the wire protocol ([`protocol`], no_std), the UDP host and the device
//! emulator ([`udp`], std) and a bench's device configuration file ([`device`], std).

#[cfg(feature = "std")]
pub mod device;
pub mod protocol;
#[cfg(feature = "std")]
pub mod udp;
