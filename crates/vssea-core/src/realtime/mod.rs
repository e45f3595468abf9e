//! The real-time layer: the run manager that hosts the loop controllers on a clock
//! ([`manager`], std), its log ([`log`], std), the clocks ([`clock`]: the stepped clock is
//! no_std), the host's safety monitor ([`safety`], no_std) and the thread's scheduling policy
//! ([`sched`], std).

pub mod clock;
#[cfg(feature = "std")]
pub mod log;
#[cfg(feature = "std")]
pub mod manager;
pub mod safety;
#[cfg(feature = "std")]
pub mod sched;
