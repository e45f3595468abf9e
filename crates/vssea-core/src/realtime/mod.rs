//! The real-time layer (feature `std` except [`safety`]): the runner that hosts the loop
//! controllers on absolute deadlines ([`runner`]), the host's safety monitor ([`safety`], no_std)
//! and the thread's scheduling policy ([`sched`]).

#[cfg(feature = "std")]
pub mod runner;
pub mod safety;
#[cfg(feature = "std")]
pub mod sched;
