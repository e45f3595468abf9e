//! Guided calibration: zero offsets of the gear and link encoders, and roller homing against an
//! end stop for the motor-2 zero. The procedure is a `no_std` state machine ([`Calibrator`]):
//! feed it one [`Reading`] per tick, send the commands it returns, until it returns the new
//! [`Calibration`] and a [`CalibrationReport`], or a [`CalibrationError`] that says in plain
//! words what went wrong. It is a [`LoopController`]: the run manager
//! (`realtime::manager::run_calibration`, feature `std`) hosts it on any backend and clock,
//! with the same cycle, safety checks, log and safe stop as a scenario.
//!
//! # The procedure
//!
//! 1. **Preconditions** (`rest_time`, drivers enabled at zero current): fresh readings (the
//!    encoders are alive), the device reports itself enabled and neither a watchdog trip nor
//!    a driver, encoder or e-stop fault, and the gear and the link are at rest (estimated
//!    speeds below `rest_speed`). There must be no load on the link: at rest and unloaded the
//!    spring is relaxed, so zero deflection is where the gear and link angles are zeroed.
//! 2. **Gear and link zero**: their present counts become the zero offsets.
//! 3. **Roller homing**: motor 2 is driven at the bounded current `current` toward the end
//!    stop `toward`. If the encoder does not move within `move_timeout`, the rollers may
//!    already be at that stop: the motor backs off by `backoff` and seeks again; if it moves
//!    in neither direction the driver is not applying current. Moving the wrong way means the
//!    motor or its encoder is reversed. The stop is reached when the motor-2 speed stays below
//!    `stall_speed` for `stall_time`; travelling farther than the screw allows (the configured
//!    roller travel plus 2 mm) before that means the stop is missing or the encoder scale is
//!    wrong. The whole procedure must end within `timeout`.
//! 4. **Motor-2 zero**: chosen so that `x_r = eta q_m2` reads the stop's configured position
//!    (`config.rollers.max` or `.min`). Motor 2 is then left at zero current, disabled.
//!
//! # Where calibration lives
//!
//! In the device configuration (`device::DeviceConfig`, `[calibration]`), never in
//! [`ActuatorConfig`]: torque maps embed the actuator configuration they were built from and
//! refuse another one (`SetupError::MapConfigMismatch`), so recalibrating a bench (new zero
//! offsets after every power-up) must not change it. The actuator's physics and one bench's
//! encoders are different things.

use crate::config::ActuatorConfig;
use crate::control::Commands;
use crate::fault::{check, SetupError};
use crate::link::protocol::{Calibration, DeviceStatus};
use crate::plant::hardware::{BackendError, Reading};
use core::fmt;

/// Which roller end stop to home against.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum EndStop {
    /// `config.rollers.max`, the soft end (the leaves' axial force pushes this way). Default.
    #[default]
    Max,
    /// `config.rollers.min`, the stiff end.
    Min,
}

/// Homing and precondition settings (SI units).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct HomingOptions {
    /// The end stop to home against. Default [`EndStop::Max`].
    pub toward: EndStop,
    /// Motor-2 current magnitude while homing, A, in `(0, 2]`. Default 0.5 A (3 % of the
    /// driver's 15 A peak: 26 mNm, the rollers move at a few cm/s and stall gently).
    pub current: f64,
    /// Motor-2 speed below which it counts as stalled, rad/s. Default 1 rad/s (0.6 mm/s of
    /// roller travel).
    pub stall_speed: f64,
    /// How long the stall must last, s. Default 0.05 s.
    pub stall_time: f64,
    /// Time without motion before the motor backs off (or fails), s. Default 0.3 s.
    pub move_timeout: f64,
    /// Roller travel that counts as motion, m. Default 1e-4 (0.1 mm).
    pub min_motion: f64,
    /// Back-off travel when the rollers start at the stop, m. Default 2e-3.
    pub backoff: f64,
    /// Length of the at-rest check, s. Default 0.1 s.
    pub rest_time: f64,
    /// Largest gear and link speed that counts as at rest, rad/s. Default 0.01 rad/s.
    pub rest_speed: f64,
    /// Longest the whole procedure may take, s. Default 10 s.
    pub timeout: f64,
}

impl Default for HomingOptions {
    fn default() -> Self {
        HomingOptions {
            toward: EndStop::Max,
            current: 0.5,
            stall_speed: 1.0,
            stall_time: 0.05,
            move_timeout: 0.3,
            min_motion: 1e-4,
            backoff: 2e-3,
            rest_time: 0.1,
            rest_speed: 0.01,
            timeout: 10.0,
        }
    }
}

impl HomingOptions {
    /// Check every field (errors name it: `homing.current`).
    pub fn validate(&self) -> Result<(), SetupError> {
        check("homing.current", self.current, 1e-6, 2.0)?;
        check("homing.stall_speed", self.stall_speed, 1e-6, 1e3)?;
        check("homing.stall_time", self.stall_time, 1e-4, 10.0)?;
        check("homing.move_timeout", self.move_timeout, 1e-3, 60.0)?;
        check("homing.min_motion", self.min_motion, 1e-7, 0.01)?;
        check("homing.backoff", self.backoff, self.min_motion, 0.1)?;
        check("homing.rest_time", self.rest_time, 1e-4, 60.0)?;
        check("homing.rest_speed", self.rest_speed, 1e-6, 10.0)?;
        check("homing.timeout", self.timeout, 1e-3, 600.0)?;
        Ok(())
    }
}

/// What the calibration found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CalibrationReport {
    /// The new zero offsets `[motor 1, link, motor 2]`, counts.
    pub zero_counts: [i64; 3],
    /// Motor-2 counts at the end stop.
    pub stop_counts: i64,
    /// The stop homed against and its configured position, m.
    pub stop: EndStop,
    /// Configured position of that stop, m.
    pub stop_position: f64,
    /// Roller travel while seeking the stop, m (signed, toward the stop positive).
    pub travel: f64,
    /// Whether the rollers started at the stop and backed off first.
    pub backed_off: bool,
    /// Largest `|w_g|` and `|w_l|` during the at-rest check, rad/s.
    pub rest_speed: [f64; 2],
    /// Ticks the procedure took.
    pub ticks: u64,
}

/// Why the calibration failed, in plain words.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CalibrationError {
    /// The options or the nominal calibration are invalid.
    Setup(SetupError),
    /// The backend failed.
    Backend(BackendError),
    /// No fresh reading for `missed` ticks: the encoders or the link are dead.
    NoReadings {
        /// Consecutive stale readings.
        missed: u32,
    },
    /// The device never reported itself enabled.
    NotEnabled,
    /// The device watchdog is tripped (reset it first).
    WatchdogTripped,
    /// A host safety check stopped the calibration at `tick` (the manager's monitor: the
    /// link was lost, the device reported a trip or a fault, a speed or current limit).
    Safety {
        /// The fault.
        fault: crate::realtime::safety::SafetyFault,
        /// The tick it was raised at (0: on the first reading, so it was there before).
        tick: u64,
    },
    /// The device reports a driver, encoder or e-stop fault.
    DeviceFault {
        /// Status bits.
        status: u16,
    },
    /// The gear or the link moves: `signal` at `value` rad/s, above `limit`.
    NotAtRest {
        /// `"gear"` or `"link"`.
        signal: &'static str,
        /// Its speed, rad/s.
        value: f64,
        /// The limit, rad/s.
        limit: f64,
    },
    /// Motor 2 did not move in either direction at `current` A.
    NoMotion {
        /// The homing current, A.
        current: f64,
    },
    /// Motor 2 moved the rollers away from the stop it was driven toward.
    WrongDirection {
        /// Travel measured, m (negative: away from the stop).
        travel: f64,
    },
    /// The rollers travelled farther than the screw allows without reaching the stop.
    TravelTooLong {
        /// Travel measured, m.
        travel: f64,
        /// Travel the screw allows, m.
        allowed: f64,
    },
    /// The procedure did not finish in time.
    Timeout {
        /// The limit, s.
        seconds: f64,
        /// The phase it was in.
        phase: &'static str,
    },
    /// The stop flag was set.
    Stopped,
}

impl CalibrationError {
    /// Stable `snake_case` name.
    pub const fn name(&self) -> &'static str {
        match self {
            CalibrationError::Setup(_) => "setup",
            CalibrationError::Backend(_) => "backend",
            CalibrationError::NoReadings { .. } => "no_readings",
            CalibrationError::NotEnabled => "not_enabled",
            CalibrationError::WatchdogTripped => "watchdog_tripped",
            CalibrationError::Safety { fault, .. } => match fault {
                crate::realtime::safety::SafetyFault::WatchdogTripped => "watchdog_tripped",
                crate::realtime::safety::SafetyFault::LinkLost { .. } => "no_readings",
                crate::realtime::safety::SafetyFault::DeviceFault { .. } => "device_fault",
                crate::realtime::safety::SafetyFault::DeviceDisabled => "not_enabled",
                f => f.name(),
            },
            CalibrationError::DeviceFault { .. } => "device_fault",
            CalibrationError::NotAtRest { .. } => "not_at_rest",
            CalibrationError::NoMotion { .. } => "no_motion",
            CalibrationError::WrongDirection { .. } => "wrong_direction",
            CalibrationError::TravelTooLong { .. } => "travel_too_long",
            CalibrationError::Timeout { .. } => "timeout",
            CalibrationError::Stopped => "stopped",
        }
    }
}

impl fmt::Display for CalibrationError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            CalibrationError::Setup(e) => write!(f, "calibration set-up: {e}"),
            CalibrationError::Backend(e) => write!(f, "calibration aborted: {e}"),
            CalibrationError::NoReadings { missed } => write!(
                f,
                "no fresh reading for {missed} ticks: are the encoders powered and the device connected?"
            ),
            CalibrationError::NotEnabled => write!(
                f,
                "the device does not report its drivers enabled: check the enable input and the e-stop"
            ),
            CalibrationError::WatchdogTripped => write!(
                f,
                "the device watchdog is tripped: send a watchdog reset before calibrating"
            ),
            CalibrationError::Safety {
                fault: crate::realtime::safety::SafetyFault::WatchdogTripped,
                tick: 0,
            } => write!(
                f,
                "the device watchdog was already tripped before the calibration began (latched \
                 by an earlier session): send a watchdog reset (`vssea device reset ADDR`) first"
            ),
            CalibrationError::Safety {
                fault: crate::realtime::safety::SafetyFault::WatchdogTripped,
                tick,
            } => write!(
                f,
                "the device watchdog tripped during the calibration, at tick {tick}: the host's \
                 commands stopped reaching the device in time (a stalled host or a lossy link)"
            ),
            CalibrationError::Safety {
                fault: crate::realtime::safety::SafetyFault::LinkLost { missed },
                tick,
            } => write!(
                f,
                "calibration stopped at tick {tick}: no fresh reading for {missed} consecutive \
                 ticks (limits.max_missed_reads), link lost: are the encoders powered and the \
                 device connected?"
            ),
            CalibrationError::Safety { fault, tick } => {
                write!(f, "calibration stopped at tick {tick} by a safety check: {fault}")
            }
            CalibrationError::DeviceFault { status } => write!(
                f,
                "the device reports a driver, encoder or e-stop fault (status bits {status:#06x})"
            ),
            CalibrationError::NotAtRest {
                signal,
                value,
                limit,
            } => write!(
                f,
                "the {signal} is moving ({value} rad/s, at rest means below {limit} rad/s): \
                 let the link settle, with no load on it, before calibrating"
            ),
            CalibrationError::NoMotion { current } => write!(
                f,
                "motor-2 encoder did not move in either direction at {current} A: is the driver enabled?"
            ),
            CalibrationError::WrongDirection { travel } => write!(
                f,
                "motor 2 moved the rollers {} mm away from the end stop it was driven toward: \
                 the motor or its encoder is reversed (flip the sign of calibration.rad_per_count[2] \
                 or of calibration.current_scale[1])",
                libm::fabs(travel) * 1e3
            ),
            CalibrationError::TravelTooLong { travel, allowed } => write!(
                f,
                "the rollers travelled {} mm without reaching the end stop; the screw allows {} mm: \
                 is the stop missing, or calibration.rad_per_count[2] wrong?",
                travel * 1e3,
                allowed * 1e3
            ),
            CalibrationError::Timeout { seconds, phase } => {
                write!(f, "calibration did not finish within {seconds} s (while {phase})")
            }
            CalibrationError::Stopped => write!(f, "calibration stopped by request"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for CalibrationError {}

impl From<SetupError> for CalibrationError {
    fn from(e: SetupError) -> Self {
        CalibrationError::Setup(e)
    }
}

/// What to do this tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CalStep {
    /// Send these currents with this enable flag, then feed the next reading.
    Command {
        /// Current set-points, A.
        commands: Commands,
        /// Enable flag.
        enable: bool,
    },
    /// Finished: the new calibration and what was found (send zero current, disabled).
    Done(Calibration, CalibrationReport),
    /// Failed (send zero current, disabled).
    Failed(CalibrationError),
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Phase {
    Rest {
        start: u64,
    },
    /// Driving motor 2: `sign` +1 toward the stop (seek), -1 away from it (back-off).
    Drive {
        sign: f64,
        start: u64,
        /// Counts the travel is measured from (re-anchored while the rollers still coast
        /// the other way).
        anchor: i64,
        moved_at: Option<u64>,
        still_since: Option<u64>,
        away_since: Option<u64>,
    },
}

/// Ticks over which the roller speed is estimated from raw counts.
const WINDOW: usize = 8;

/// The calibration state machine (no allocation, `no_std`). See the module docs.
#[derive(Clone, Copy, Debug)]
pub struct Calibrator {
    nominal: Calibration,
    opts: HomingOptions,
    dt: f64,
    stop_position: f64,
    allowed: f64,
    /// Roller metres per motor-2 count, signed so that toward the stop is positive.
    m_per_count: f64,
    /// `stall_speed` as roller speed, m/s.
    stall: f64,
    /// Sign of the current that drives toward the stop.
    dir: f64,
    phase: Phase,
    first: Option<u64>,
    stale: u32,
    enabled_seen: bool,
    rest_max: [f64; 2],
    zero: [i64; 2],
    backed_off: bool,
    seek_start_counts: i64,
    history: [i64; WINDOW],
    seen: usize,
    done: bool,
    outcome: Option<Result<(Calibration, CalibrationReport), CalibrationError>>,
}

/// Stale readings in a row that mean the encoders or the link are dead.
const MAX_STALE: u32 = 20;

impl Calibrator {
    /// Set up for `config`, a nominal calibration (scales; its zero offsets are replaced),
    /// the options and the control period `dt` (s).
    pub fn new(
        config: &ActuatorConfig,
        nominal: &Calibration,
        opts: &HomingOptions,
        dt: f64,
    ) -> Result<Self, SetupError> {
        config.validate()?;
        nominal.validate()?;
        opts.validate()?;
        check("calibration.dt", dt, 1e-6, 1.0)?;
        let dir = match opts.toward {
            EndStop::Max => 1.0,
            EndStop::Min => -1.0,
        };
        let stop_position = match opts.toward {
            EndStop::Max => config.rollers.max,
            EndStop::Min => config.rollers.min,
        };
        Ok(Calibrator {
            nominal: *nominal,
            opts: *opts,
            dt,
            stop_position,
            allowed: config.rollers.max - config.rollers.min + 2e-3,
            m_per_count: dir * config.eta() * nominal.rad_per_count[2],
            stall: opts.stall_speed * config.eta(),
            dir,
            phase: Phase::Rest { start: 0 },
            first: None,
            stale: 0,
            enabled_seen: false,
            rest_max: [0.0; 2],
            zero: [0; 2],
            backed_off: false,
            seek_start_counts: 0,
            history: [0; WINDOW],
            seen: 0,
            done: false,
            outcome: None,
        })
    }

    fn secs(&self, ticks: u64) -> f64 {
        ticks as f64 * self.dt
    }

    fn fail(&mut self, e: CalibrationError) -> CalStep {
        self.done = true;
        CalStep::Failed(e)
    }

    fn phase_name(&self) -> &'static str {
        match self.phase {
            Phase::Rest { .. } => "checking that the link is at rest",
            Phase::Drive { sign, .. } if sign > 0.0 => "driving the rollers to the end stop",
            Phase::Drive { .. } => "backing off from the end stop",
        }
    }

    /// Roller speed toward the stop from the raw motor-2 counts, m/s (over [`WINDOW`] ticks).
    fn roller_speed(&mut self, c2: i64) -> f64 {
        let slot = self.seen % WINDOW;
        let n = self.seen.min(WINDOW);
        let oldest = if n < WINDOW {
            self.history[0]
        } else {
            self.history[slot]
        };
        self.history[slot] = c2;
        self.seen += 1;
        if n == 0 {
            return 0.0;
        }
        c2.wrapping_sub(oldest) as f64 * self.m_per_count / (n as f64 * self.dt)
    }

    fn drive(&self, sign: f64) -> CalStep {
        CalStep::Command {
            commands: Commands {
                i_m1: 0.0,
                i_m2: sign * self.dir * self.opts.current,
            },
            enable: true,
        }
    }

    fn start_drive(&mut self, sign: f64, tick: u64, c2: i64) -> CalStep {
        if sign > 0.0 {
            self.seek_start_counts = c2;
        }
        self.phase = Phase::Drive {
            sign,
            start: tick,
            anchor: c2,
            moved_at: None,
            still_since: None,
            away_since: None,
        };
        self.drive(sign)
    }

    /// Feed the reading of tick `tick`; returns what to do. After `Done` or `Failed` it
    /// keeps returning zero-current disabled commands.
    pub fn step(&mut self, tick: u64, r: &Reading) -> CalStep {
        let hold = CalStep::Command {
            commands: Commands::default(),
            enable: false,
        };
        if self.done {
            return hold;
        }
        let t0 = *self.first.get_or_insert(tick);
        if self.secs(tick - t0) > self.opts.timeout {
            let phase = self.phase_name();
            return self.fail(CalibrationError::Timeout {
                seconds: self.opts.timeout,
                phase,
            });
        }
        if !r.fresh {
            self.stale += 1;
            if self.stale >= MAX_STALE {
                return self.fail(CalibrationError::NoReadings { missed: self.stale });
            }
            return match self.phase {
                Phase::Drive { sign, .. } => self.drive(sign),
                Phase::Rest { .. } => CalStep::Command {
                    commands: Commands::default(),
                    enable: true,
                },
            };
        }
        self.stale = 0;
        let st = r.status;
        if st.contains(DeviceStatus::WATCHDOG_TRIPPED) {
            return self.fail(CalibrationError::WatchdogTripped);
        }
        let bad = DeviceStatus::DRIVER_FAULT_M1
            | DeviceStatus::DRIVER_FAULT_M2
            | DeviceStatus::ENCODER_FAULT
            | DeviceStatus::ESTOP;
        if st.0 & bad.0 != 0 {
            return self.fail(CalibrationError::DeviceFault { status: st.0 });
        }
        self.enabled_seen |= st.contains(DeviceStatus::ENABLED);
        let s = &r.sensors;
        let c2 = s.counts[2];
        let v = self.roller_speed(c2);
        match self.phase {
            Phase::Rest { start } => {
                for (i, (name, w)) in [("gear", s.w_g), ("link", s.w_l)].into_iter().enumerate() {
                    let w = libm::fabs(w);
                    self.rest_max[i] = self.rest_max[i].max(w);
                    // The first reading's speeds are 0 by construction; judge from the second.
                    if tick > start && !(w <= self.opts.rest_speed) {
                        return self.fail(CalibrationError::NotAtRest {
                            signal: name,
                            value: w,
                            limit: self.opts.rest_speed,
                        });
                    }
                }
                if self.secs(tick - start) >= self.opts.rest_time {
                    if !self.enabled_seen {
                        return self.fail(CalibrationError::NotEnabled);
                    }
                    self.zero = [s.counts[0], s.counts[1]];
                    return self.start_drive(1.0, tick, c2);
                }
                CalStep::Command {
                    commands: Commands::default(),
                    enable: true,
                }
            }
            Phase::Drive {
                sign,
                start,
                mut anchor,
                mut moved_at,
                mut still_since,
                mut away_since,
            } => {
                // Speed and travel in the commanded direction.
                let v = sign * v;
                if v < -self.stall {
                    // Still coasting the other way (after a reversal), or driven the wrong way.
                    anchor = c2;
                    let t = *away_since.get_or_insert(tick);
                    if self.secs(tick - t) >= self.opts.move_timeout {
                        let travel = sign
                            * from_counts(
                                c2.wrapping_sub(start_counts(self, sign)),
                                self.m_per_count,
                            );
                        return self.fail(CalibrationError::WrongDirection { travel });
                    }
                } else {
                    away_since = None;
                }
                let moved = sign * from_counts(c2.wrapping_sub(anchor), self.m_per_count);
                if sign > 0.0 {
                    let total =
                        from_counts(c2.wrapping_sub(self.seek_start_counts), self.m_per_count);
                    if total > self.allowed {
                        return self.fail(CalibrationError::TravelTooLong {
                            travel: total,
                            allowed: self.allowed,
                        });
                    }
                }
                if moved_at.is_none() && moved >= self.opts.min_motion {
                    moved_at = Some(tick);
                }
                match moved_at {
                    None if away_since.is_none()
                        && self.secs(tick - start) >= self.opts.move_timeout =>
                    {
                        if sign > 0.0 && !self.backed_off {
                            // Perhaps at the stop already: back off, then seek again.
                            self.backed_off = true;
                            return self.start_drive(-1.0, tick, c2);
                        }
                        return self.fail(CalibrationError::NoMotion {
                            current: self.opts.current,
                        });
                    }
                    None => {}
                    Some(_) if sign < 0.0 && moved >= self.opts.backoff => {
                        return self.start_drive(1.0, tick, c2);
                    }
                    Some(_) if sign < 0.0 => {}
                    Some(m) => {
                        let still = libm::fabs(v) < self.stall;
                        still_since = if still {
                            still_since.or(Some(tick))
                        } else {
                            None
                        };
                        if let Some(t) = still_since.filter(|_| tick > m) {
                            if self.secs(tick - t) >= self.opts.stall_time {
                                let total = from_counts(
                                    c2.wrapping_sub(self.seek_start_counts),
                                    self.m_per_count,
                                );
                                return self.finish(tick, c2, total);
                            }
                        }
                    }
                }
                self.phase = Phase::Drive {
                    sign,
                    start,
                    anchor,
                    moved_at,
                    still_since,
                    away_since,
                };
                self.drive(sign)
            }
        }
    }

    fn finish(&mut self, tick: u64, c2: i64, travel: f64) -> CalStep {
        self.done = true;
        // x_r = eta * (c2 - zero) * rad_per_count = stop_position at the stop.
        let per_count = self.dir * self.m_per_count; // eta * rad_per_count[2]
        let offset = libm::round(self.stop_position / per_count) as i64;
        let zero2 = c2.wrapping_sub(offset);
        let mut cal = self.nominal;
        cal.zero_counts = [self.zero[0], self.zero[1], zero2];
        CalStep::Done(
            cal,
            CalibrationReport {
                zero_counts: cal.zero_counts,
                stop_counts: c2,
                stop: self.opts.toward,
                stop_position: self.stop_position,
                travel,
                backed_off: self.backed_off,
                rest_speed: self.rest_max,
                ticks: tick - self.first.unwrap_or(tick) + 1,
            },
        )
    }
}

fn from_counts(counts: i64, m_per_count: f64) -> f64 {
    counts as f64 * m_per_count
}

/// Counts where the present drive started measuring (the seek's start for the seek).
fn start_counts(c: &Calibrator, sign: f64) -> i64 {
    match c.phase {
        Phase::Drive { anchor, .. } if sign < 0.0 => anchor,
        _ => c.seek_start_counts,
    }
}

impl Calibrator {
    /// What the procedure ended with: the calibration and its report, or why it failed
    /// (`None` while it runs).
    pub fn outcome(&self) -> Option<Result<(Calibration, CalibrationReport), CalibrationError>> {
        self.outcome
    }

    /// Record an end the manager saw (a safety fault, a backend error, the stop flag) if the
    /// procedure itself has not ended.
    pub fn abort(&mut self, e: CalibrationError) {
        self.done = true;
        self.outcome.get_or_insert(Err(e));
    }

    /// Ticks the procedure may take at most: its timeout at `dt`, and the tick that notices.
    pub fn max_ticks(&self) -> u64 {
        libm::ceil(self.opts.timeout / self.dt) as u64 + 2
    }
}

impl crate::control::LoopController for Calibrator {
    fn dt(&self) -> f64 {
        self.dt
    }

    fn max_ticks(&self) -> u64 {
        Calibrator::max_ticks(self)
    }

    /// Before the zeros are known the angles mean nothing: no deflection or roller limit.
    fn safety_scope(&self) -> crate::control::SafetyScope {
        crate::control::SafetyScope::UNCALIBRATED
    }

    fn update(
        &mut self,
        tick: u64,
        reading: &Reading,
        _log: &mut crate::control::ControlLog,
    ) -> crate::control::ControlStep {
        use crate::control::ControlStep;
        match self.step(tick, reading) {
            CalStep::Command { commands, enable } => ControlStep::Send { commands, enable },
            CalStep::Done(cal, rep) => {
                self.outcome = Some(Ok((cal, rep)));
                ControlStep::Done
            }
            CalStep::Failed(e) => {
                self.outcome = Some(Err(e));
                ControlStep::Failed
            }
        }
    }
}
