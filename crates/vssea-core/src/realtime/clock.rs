//! Time as a dependency: the run manager (and the calibration it hosts) takes its time from a
//! [`Clock`] it is given, never from the OS directly. The device emulator keeps its own device
//! time on its link clock (`link::LinkClock`: the time since it was bound on the wall clock,
//! `periods * period` on the stepped one), which its watchdog reads.
//!
//! - [`WallClock`] (feature `std`): real time. Waiting sleeps, then spins the last part (a
//!   sleep overshoots by tens of µs).
//! - [`SteppedClock`]: virtual time. It moves only when the loop waits for a deadline, and
//!   then jumps to it; nothing in between takes time. A run on it gives the same bits under any
//!   load of the machine (timing channels read 0 lateness and 0 compute: virtual time does not
//!   pass while code runs). Against a backend with a stepped link it is the link's `Step`
//!   frames that pace the run.
//!
//! Times are [`Duration`]s since the clock's origin (its creation).

use core::time::Duration;

/// A source of time for a loop.
pub trait Clock {
    /// Time since the clock's origin.
    fn now(&self) -> Duration;
    /// Return at time `t` since the origin at the earliest (at once if it has passed).
    fn wait_until(&mut self, t: Duration);
    /// Whether time is virtual (moves only by [`wait_until`](Clock::wait_until)).
    fn is_virtual(&self) -> bool;
    /// The clock time of the instant `at`, for a wall clock (a backend's own clock is
    /// reported as an `Instant`); `None` for a virtual clock.
    #[cfg(feature = "std")]
    fn since_origin(&self, at: std::time::Instant) -> Option<Duration> {
        let _ = at;
        None
    }
}

/// Virtual time: starts at 0, jumps to each deadline waited for.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SteppedClock {
    now: Duration,
}

impl SteppedClock {
    /// A clock at time 0.
    pub const fn new() -> Self {
        SteppedClock {
            now: Duration::ZERO,
        }
    }
}

impl Clock for SteppedClock {
    fn now(&self) -> Duration {
        self.now
    }

    fn wait_until(&mut self, t: Duration) {
        if t > self.now {
            self.now = t;
        }
    }

    fn is_virtual(&self) -> bool {
        true
    }
}

/// Real time from the OS's monotonic clock.
#[cfg(feature = "std")]
#[derive(Clone, Copy, Debug)]
pub struct WallClock {
    origin: std::time::Instant,
    spin: Duration,
}

#[cfg(feature = "std")]
impl WallClock {
    /// A clock whose origin is now; waits sleep until `spin` before the deadline, then spin
    /// (Linux sleeps overshoot by ~50-80 µs with the default timer slack; 100 µs is the
    /// runner's default).
    pub fn new(spin: Duration) -> Self {
        WallClock {
            origin: std::time::Instant::now(),
            spin,
        }
    }

    /// The instant of clock time `t`.
    pub fn instant(&self, t: Duration) -> std::time::Instant {
        self.origin + t
    }
}

#[cfg(feature = "std")]
impl Clock for WallClock {
    fn now(&self) -> Duration {
        self.origin.elapsed()
    }

    fn wait_until(&mut self, t: Duration) {
        let due = self.origin + t;
        let now = std::time::Instant::now();
        if due > now + self.spin {
            std::thread::sleep(due - now - self.spin);
        }
        while std::time::Instant::now() < due {
            core::hint::spin_loop();
        }
    }

    fn is_virtual(&self) -> bool {
        false
    }

    fn since_origin(&self, at: std::time::Instant) -> Option<Duration> {
        Some(at.saturating_duration_since(self.origin))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_stepped_clock_moves_only_forward_and_only_when_waited_on() {
        let mut c = SteppedClock::new();
        assert_eq!(c.now(), Duration::ZERO);
        c.wait_until(Duration::from_millis(3));
        assert_eq!(c.now(), Duration::from_millis(3));
        c.wait_until(Duration::from_millis(1));
        assert_eq!(c.now(), Duration::from_millis(3));
        assert!(c.is_virtual());
    }
}
