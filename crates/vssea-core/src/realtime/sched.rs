//! Real-time scheduling of the calling thread (feature `std`): what a 1 kHz loop asks of the
//! OS so that other work on the machine cannot delay it by whole periods.
//!
//! Under Linux's default policy (`SCHED_OTHER`) a thread that sleeps until its next deadline
//! can wake milliseconds late when the scheduler gives its core to something else: on the
//! shared 2-core test machine, runs over loopback skipped 2-6 % of their deadlines that way
//! (reads that took 6.5 ms against a 0.8 ms timeout). Under `SCHED_FIFO` the same runs
//! skipped none (`tests/test_device_udp.py` measures it, docs/runner.md records it). This is
//! what real-time control stacks do (ros2_control's controller manager, `realtime_tools`).
//!
//! [`RealtimeGuard::request`] moves the calling thread to `SCHED_FIFO` at a priority and puts
//! the thread's previous policy back when dropped. Without the privilege (`CAP_SYS_NICE` or
//! an `RLIMIT_RTPRIO` of at least the priority) the OS refuses: the thread runs on under its
//! old policy and [`RealtimeStatus::Refused`] says so with the error number, so a run always
//! reports how it was scheduled. Linux throttles real-time threads to 95 % of each second by
//! default (`/proc/sys/kernel/sched_rt_runtime_us`), so a loop that never sleeps cannot lock
//! the machine up; the manager and the emulator sleep most of each period anyway.

// The pthread_getschedparam / pthread_setschedparam calls (and zero-initialised sched_param
// values) below are the whole unsafe surface; each is a plain POSIX call on the calling thread
// with valid, initialised arguments.
#![allow(unsafe_code)]

use core::fmt;

/// Lowest and highest `SCHED_FIFO` priority accepted (Linux's range; POSIX guarantees at
/// least 32 levels).
pub const PRIORITY_RANGE: (u8, u8) = (1, 99);

/// How a loop's thread was scheduled.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum RealtimeStatus {
    /// No real-time priority was asked for: the OS's normal policy.
    #[default]
    NotRequested,
    /// `SCHED_FIFO` at this priority.
    Fifo {
        /// The `SCHED_FIFO` priority (1 ..= 99).
        priority: u8,
    },
    /// Asked for and refused by the OS (`errno`: `EPERM` without the privilege): the thread
    /// ran under its previous policy.
    Refused {
        /// The OS error number.
        errno: i32,
    },
    /// Not available on this platform (not Unix).
    Unsupported,
}

impl RealtimeStatus {
    /// Stable `snake_case` name: `not_requested`, `fifo`, `refused`, `unsupported`.
    pub const fn name(&self) -> &'static str {
        match self {
            RealtimeStatus::NotRequested => "not_requested",
            RealtimeStatus::Fifo { .. } => "fifo",
            RealtimeStatus::Refused { .. } => "refused",
            RealtimeStatus::Unsupported => "unsupported",
        }
    }
}

impl fmt::Display for RealtimeStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RealtimeStatus::NotRequested => {
                write!(f, "normal scheduling (no real-time priority asked for)")
            }
            RealtimeStatus::Fifo { priority } => write!(f, "SCHED_FIFO priority {priority}"),
            RealtimeStatus::Refused { errno } => write!(
                f,
                "real-time priority refused by the OS (errno {errno}{}): normal scheduling",
                if is_eperm(*errno) {
                    ", EPERM: needs CAP_SYS_NICE or an RLIMIT_RTPRIO of at least the priority"
                } else {
                    ""
                }
            ),
            RealtimeStatus::Unsupported => {
                write!(f, "real-time priority not supported on this platform")
            }
        }
    }
}

#[cfg(unix)]
fn is_eperm(errno: i32) -> bool {
    errno == libc::EPERM
}

#[cfg(not(unix))]
fn is_eperm(_: i32) -> bool {
    false
}

/// The calling thread under `SCHED_FIFO` while this lives (see the module docs).
pub struct RealtimeGuard {
    status: RealtimeStatus,
    #[cfg(unix)]
    previous: Option<(libc::c_int, libc::sched_param)>,
    /// Not `Send`: the policy belongs to the thread that made the guard.
    _thread: core::marker::PhantomData<*const ()>,
}

impl RealtimeGuard {
    /// Move the calling thread to `SCHED_FIFO` at `priority` (`None`: change nothing). The
    /// priority must be in [`PRIORITY_RANGE`] (checked by the callers' option validation; a
    /// value outside it here is refused by the OS with `EINVAL`).
    pub fn request(priority: Option<u8>) -> RealtimeGuard {
        let Some(priority) = priority else {
            return RealtimeGuard {
                status: RealtimeStatus::NotRequested,
                #[cfg(unix)]
                previous: None,
                _thread: core::marker::PhantomData,
            };
        };
        Self::fifo(priority)
    }

    #[cfg(unix)]
    fn fifo(priority: u8) -> RealtimeGuard {
        let mut policy: libc::c_int = 0;
        // SAFETY: sched_param is a plain C struct; all-zero is a valid value of it.
        let mut param: libc::sched_param = unsafe { core::mem::zeroed() };
        // SAFETY: pthread_self() is always valid for the calling thread; both out-pointers
        // point at live, writable locals.
        let got =
            unsafe { libc::pthread_getschedparam(libc::pthread_self(), &mut policy, &mut param) };
        if got != 0 {
            return RealtimeGuard {
                status: RealtimeStatus::Refused { errno: got },
                previous: None,
                _thread: core::marker::PhantomData,
            };
        }
        // SAFETY: as above; an all-zero sched_param with its priority set is valid.
        let mut fifo: libc::sched_param = unsafe { core::mem::zeroed() };
        fifo.sched_priority = libc::c_int::from(priority);
        // SAFETY: the calling thread's handle and a pointer to a live sched_param.
        let set =
            unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &fifo) };
        if set != 0 {
            return RealtimeGuard {
                status: RealtimeStatus::Refused { errno: set },
                previous: None,
                _thread: core::marker::PhantomData,
            };
        }
        RealtimeGuard {
            status: RealtimeStatus::Fifo { priority },
            previous: Some((policy, param)),
            _thread: core::marker::PhantomData,
        }
    }

    #[cfg(not(unix))]
    fn fifo(_priority: u8) -> RealtimeGuard {
        RealtimeGuard {
            status: RealtimeStatus::Unsupported,
            _thread: core::marker::PhantomData,
        }
    }

    /// How the thread is scheduled now.
    pub fn status(&self) -> RealtimeStatus {
        self.status
    }
}

impl Drop for RealtimeGuard {
    fn drop(&mut self) {
        #[cfg(unix)]
        if let Some((policy, param)) = self.previous.take() {
            // SAFETY: the calling thread (a guard is not Send: it is dropped where it was
            // made) and the sched_param read from it before. Restoring the policy and its
            // static priority leaves the nice value alone (Linux keeps it across policies).
            // A failure cannot be reported from drop; the thread then stays SCHED_FIFO.
            let _ = unsafe { libc::pthread_setschedparam(libc::pthread_self(), policy, &param) };
        }
    }
}

/// The calling thread's scheduling policy and priority now (`None` off Unix or if the OS
/// does not say): for tests and diagnostics. `SCHED_FIFO` is [`libc::SCHED_FIFO`].
#[cfg(unix)]
pub fn current_policy() -> Option<(i32, i32)> {
    let mut policy: libc::c_int = 0;
    // SAFETY: as in `RealtimeGuard::fifo`.
    let mut param: libc::sched_param = unsafe { core::mem::zeroed() };
    // SAFETY: the calling thread's handle and pointers to live locals.
    let got = unsafe { libc::pthread_getschedparam(libc::pthread_self(), &mut policy, &mut param) };
    (got == 0).then_some((policy, param.sched_priority))
}

#[cfg(all(test, unix))]
mod tests {
    use super::*;
    use std::string::ToString;

    #[test]
    fn not_requested_changes_nothing() {
        let before = current_policy();
        let g = RealtimeGuard::request(None);
        assert_eq!(g.status(), RealtimeStatus::NotRequested);
        assert_eq!(current_policy(), before);
    }

    #[test]
    fn fifo_while_held_then_the_old_policy_or_a_named_refusal() {
        // Runs in its own thread, so the test harness's thread is never touched.
        std::thread::spawn(|| {
            let before = current_policy().expect("the OS reports the policy");
            {
                let g = RealtimeGuard::request(Some(10));
                match g.status() {
                    RealtimeStatus::Fifo { priority } => {
                        assert_eq!(priority, 10);
                        assert_eq!(current_policy(), Some((libc::SCHED_FIFO, 10)));
                    }
                    RealtimeStatus::Refused { errno } => {
                        // Without the privilege: EPERM, and nothing changed.
                        assert_eq!(errno, libc::EPERM);
                        assert_eq!(current_policy(), Some(before));
                        assert!(g.status().to_string().contains("CAP_SYS_NICE"));
                    }
                    s => panic!("unexpected {s:?}"),
                }
            }
            assert_eq!(
                current_policy(),
                Some(before),
                "the old policy is back after drop"
            );
        })
        .join()
        .unwrap();
    }

    #[test]
    fn an_impossible_priority_is_refused_not_applied() {
        std::thread::spawn(|| {
            let before = current_policy();
            let g = RealtimeGuard::request(Some(200));
            assert!(
                matches!(g.status(), RealtimeStatus::Refused { .. }),
                "{:?}",
                g.status()
            );
            assert_eq!(current_policy(), before);
        })
        .join()
        .unwrap();
    }
}
