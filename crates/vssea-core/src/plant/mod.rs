//! The plant: the three-body dynamics of Eq. 1 ([`dynamics`]), the sensors as the controller
//! sees them ([`sensors`]), and the hardware interfaces the loops drive ([`hardware`]: the
//! simulated actuator behind them).

pub mod dynamics;
pub mod hardware;
pub mod sensors;
