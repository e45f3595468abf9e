//! Host-side safety: limits on what the loop reads and commands, checked every tick, and the
//! named faults that lead to a safe stop (zero current, drivers disabled, latched until an
//! explicit reset). `no_std`, no allocation: the same monitor runs on a host or in firmware.
//!
//! [`SafetyMonitor::check_reading`] rejects, in this order: too many consecutive stale
//! readings (link loss; a stale reading is checked for nothing else), a device status that
//! reports a trip or a fault (watchdog, driver, encoder, e-stop), a device that stopped being
//! enabled while the host enables it, a NaN or infinite value, an encoder jump no motor could
//! make in the time since the last fresh reading, and a deflection, link speed, measured
//! current or roller position outside its limit (deflection and roller position only when
//! the controller's [`SafetyScope`] has positions: a calibration runs before they mean
//! anything). [`SafetyMonitor::check_command`] rejects a non-finite or over-limit current
//! set-point. The first fault is latched: every later check returns it until
//! [`SafetyMonitor::reset`].
//!
//! The limits ([`SafetyLimits`]) default from the actuator configuration
//! ([`SafetyLimits::from_config`]); each field says where its default comes from.

use crate::config::ActuatorConfig;
use crate::control::{Commands, SafetyScope};
use crate::fault::{check, SetupError};
use crate::link::protocol::DeviceStatus;
use crate::plant::hardware::Reading;
use core::f64::consts::TAU;
use core::fmt;

/// Host-side limits of the loop. Build with [`SafetyLimits::from_config`], adjust, then
/// [`validate`](SafetyLimits::validate) (the monitor does).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct SafetyLimits {
    /// Largest measured `|q_l - q_g|`, rad. Default `config.vsam.deflection_limit`, the
    /// hard stop (±25°, paper Table I): beyond it the link is pressing the stop.
    pub max_deflection: f64,
    /// Largest estimated `|w_l|`, rad/s. Default [`SPEED_MARGIN`] (16) times motor 1's
    /// nominal output speed (`config.max_output_speed()`, 1.72 rad/s for the EC 90 flat at
    /// 1640 rpm through 1:100), 27.5 rad/s: the plant model has no voltage limit
    /// (`PlantOptions::speed_limit` is off), and in the paper's experiments the simulated link
    /// reaches 17.97 rad/s (fig11_soft_fast; 11.1 in fig10_soft, 10.4 in fig9_soft), so the
    /// default must not stop the paper's own experiments. On a bench whose task is slower, set
    /// it to what the task allows: it is the runaway check.
    pub max_link_speed: f64,
    /// Largest `|current|` per motor `[motor 1, motor 2]`, A, commanded or measured (a value
    /// more than 1 ppm above it trips, so a set-point saturated at the limit and rounded to
    /// f32 passes). Default the drivers' peak limits `config.motorX.current_peak`: 6.6 A set
    /// in motor 1's ESCON (the harmonic drive's torque), 15 A for motor 2 (ESCON 50/5 peak).
    pub max_current: [f64; 2],
    /// How far a *measured* current may exceed `max_current`, as a fraction of it. Default
    /// 0.1: the measurement's noise and the driver's regulation overshoot (the drivers clamp
    /// their own output, so a reading well above the limit is a driver out of control or a
    /// broken current sensor).
    pub measured_current_tolerance: f64,
    /// Smallest measured roller position `x_r`, m. Default `config.rollers.min` less 0.5 mm
    /// (an eighth of a turn of the 4 mm lead screw: the stop's compliance and the homing
    /// tolerance).
    pub roller_min: f64,
    /// Largest measured roller position `x_r`, m. Default `config.rollers.max` plus 0.5 mm.
    pub roller_max: f64,
    /// Largest change of the raw counts between two fresh readings one tick apart
    /// `[motor 1 shaft, link, motor 2 shaft]`, counts per tick (scaled by the ticks between
    /// the readings). Default: [`SPEED_MARGIN`] (16) times the nominal speed over one period,
    /// rounded up (`config.motorX.max_speed` for the motors, `max_link_speed`'s nominal output
    /// speed for the link), at `ppr * quadrature` counts per turn: [1750, 175, 3712] at 1 ms
    /// for the paper prototype.
    ///
    /// Why 16: no bound from the configuration covers every motion the plant model can
    /// produce, because the model has no supply-voltage limit (`PlantOptions::speed_limit` is
    /// off: the driver holds its current at any speed; in torque mode with no load the link
    /// accelerates without bound). The default instead covers the paper's 16 experiments in
    /// the model with margin: their peak speeds are motor 1 1776 rad/s = 10.3x its nominal
    /// 171.7 rad/s (fig11_soft_fast; 1084 rad/s = 6.3x in fig10_soft), the link 17.97 rad/s
    /// = 10.5x the nominal output speed, motor 2 321 rad/s = 0.88x its nominal 364 rad/s
    /// (fig13_fast); `tests/test_device.py` runs them all on the run manager's simulated
    /// backend with the defaults. A lost or
    /// corrupted encoder signal (a counter reset, a wrong offset, a dropped bit) jumps by
    /// thousands to millions of counts and is still caught.
    pub max_encoder_jump: [i64; 3],
    /// Consecutive stale readings (no new sample) before the link counts as lost. Default 5:
    /// the device watchdog's 5 ms ([`DEFAULT_WATCHDOG_US`](crate::link::protocol::DEFAULT_WATCHDOG_US))
    /// at 1 kHz.
    pub max_missed_reads: u32,
    /// Consecutive ticks that overran or missed their deadline before the loop counts as
    /// unable to keep its period ([`SafetyFault::Overruns`]); 0: never (a PC busy with other
    /// work, a bench where the device's watchdog is the guard). Default 10 (10 ms at 1 kHz,
    /// twice the device watchdog's default timeout). Only the wall clock has late ticks.
    #[cfg_attr(feature = "serde", serde(default = "default_max_overruns"))]
    pub max_consecutive_overruns: u32,
}

#[cfg(feature = "serde")]
fn default_max_overruns() -> u32 {
    DEFAULT_MAX_CONSECUTIVE_OVERRUNS
}

/// Default [`SafetyLimits::max_consecutive_overruns`].
pub const DEFAULT_MAX_CONSECUTIVE_OVERRUNS: u32 = 10;

/// The factor over the nominal speeds in the default speed and encoder-jump limits (see
/// [`SafetyLimits::max_encoder_jump`] for why 16: the paper's experiments reach 10.5x in the
/// plant model, which has no voltage limit).
pub const SPEED_MARGIN: f64 = 16.0;

impl SafetyLimits {
    /// The defaults documented on each field, for `config` at the control period `dt` (s).
    pub fn from_config(config: &ActuatorConfig, dt: f64) -> Result<Self, SetupError> {
        config.validate()?;
        check("limits.dt", dt, 1e-6, 1.0)?;
        let e = &config.encoders;
        let per_tick = |speed: f64, ppr: u32| -> i64 {
            let counts = SPEED_MARGIN * speed * dt * (ppr as f64 * e.quadrature as f64) / TAU;
            libm::ceil(counts) as i64
        };
        let max_link_speed = SPEED_MARGIN * config.max_output_speed();
        let margin = 5e-4;
        let limits = SafetyLimits {
            max_deflection: config.vsam.deflection_limit,
            max_link_speed,
            max_current: [config.motor1.current_peak, config.motor2.current_peak],
            measured_current_tolerance: 0.1,
            roller_min: config.rollers.min - margin,
            roller_max: config.rollers.max + margin,
            max_encoder_jump: [
                per_tick(config.motor1.max_speed, e.motor1_ppr).max(2),
                per_tick(config.max_output_speed(), e.link_ppr).max(2),
                per_tick(config.motor2.max_speed, e.motor2_ppr).max(2),
            ],
            max_missed_reads: 5,
            max_consecutive_overruns: DEFAULT_MAX_CONSECUTIVE_OVERRUNS,
        };
        limits.validate()?;
        Ok(limits)
    }

    /// Check every field: positive finite limits, `roller_min < roller_max`, jumps in
    /// `[1, 10^12]` counts, `max_missed_reads` in `[1, 10^6]`. Errors name the field
    /// (`limits.max_deflection`), the value and the range.
    pub fn validate(&self) -> Result<(), SetupError> {
        check("limits.max_deflection", self.max_deflection, 1e-6, 10.0)?;
        check("limits.max_link_speed", self.max_link_speed, 1e-6, 1e6)?;
        check("limits.max_current[0]", self.max_current[0], 1e-6, 1e4)?;
        check("limits.max_current[1]", self.max_current[1], 1e-6, 1e4)?;
        check(
            "limits.measured_current_tolerance",
            self.measured_current_tolerance,
            0.0,
            10.0,
        )?;
        check("limits.roller_min", self.roller_min, -10.0, 10.0)?;
        check("limits.roller_max", self.roller_max, self.roller_min, 10.0)?;
        if self.roller_max == self.roller_min {
            return Err(SetupError::OutOfRange {
                name: "limits.roller_max",
                value: self.roller_max,
                min: self.roller_min,
                max: 10.0,
            });
        }
        const JUMP: [&str; 3] = [
            "limits.max_encoder_jump[0]",
            "limits.max_encoder_jump[1]",
            "limits.max_encoder_jump[2]",
        ];
        for (name, j) in JUMP.iter().zip(self.max_encoder_jump) {
            check(name, j as f64, 1.0, 1e12)?;
        }
        check(
            "limits.max_missed_reads",
            f64::from(self.max_missed_reads),
            1.0,
            1e6,
        )?;
        check(
            "limits.max_consecutive_overruns",
            f64::from(self.max_consecutive_overruns),
            0.0,
            1e6,
        )?;
        Ok(())
    }
}

/// A named safety fault: what was wrong, with the value and the limit. `Copy`, no strings
/// built; [`name`](SafetyFault::name) is a stable `snake_case` name, [`code`](SafetyFault::code)
/// the number logged in the run manager's `safety_fault` channel, and `Display` the reason in
/// plain words.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SafetyFault {
    /// A reading or command is NaN or infinite.
    NotFinite {
        /// The signal (`"meas_q_l"`, `"i_m1_cmd"`, ...).
        signal: &'static str,
        /// The value.
        value: f64,
    },
    /// `|deflection|` above its limit, rad.
    Deflection {
        /// Measured deflection, rad.
        value: f64,
        /// The limit, rad.
        limit: f64,
    },
    /// `|link speed|` above its limit, rad/s.
    LinkSpeed {
        /// Estimated link speed, rad/s.
        value: f64,
        /// The limit, rad/s.
        limit: f64,
    },
    /// A current set-point above its limit, A.
    CommandCurrent {
        /// Motor 1 or 2.
        motor: u8,
        /// The set-point, A.
        value: f64,
        /// The limit, A.
        limit: f64,
    },
    /// A measured current above its limit, A.
    MeasuredCurrent {
        /// Motor 1 or 2.
        motor: u8,
        /// The measured current, A.
        value: f64,
        /// The limit, A.
        limit: f64,
    },
    /// The measured roller position is outside the travel window, m.
    RollerTravel {
        /// Measured `x_r`, m.
        value: f64,
        /// Window start, m.
        min: f64,
        /// Window end, m.
        max: f64,
    },
    /// An encoder moved more between two readings than any motion could.
    EncoderJump {
        /// `"motor1"`, `"link"` or `"motor2"`.
        encoder: &'static str,
        /// The change, counts.
        counts: i64,
        /// The largest plausible change over that time, counts.
        limit: i64,
    },
    /// The device reports its watchdog tripped (it zeroed the currents).
    WatchdogTripped,
    /// The device is not enabled although the host enables it.
    DeviceDisabled,
    /// The device reports a driver fault, an encoder fault or the emergency stop.
    DeviceFault {
        /// The device status bits.
        status: u16,
    },
    /// No fresh reading for `missed` consecutive ticks.
    LinkLost {
        /// Consecutive stale readings.
        missed: u32,
    },
    /// The loop overran or missed `consecutive` deadlines in a row.
    Overruns {
        /// Consecutive late or missed ticks.
        consecutive: u32,
        /// The limit.
        limit: u32,
    },
}

/// Every fault kind: `(code, name, description)`, in code order; codes start at 1 (0 in the
/// log means no fault).
pub const FAULTS: &[(u16, &str, &str)] = &[
    (1, "not_finite", "a reading or command is NaN or infinite"),
    (
        2,
        "deflection_limit",
        "|deflection| above limits.max_deflection",
    ),
    (
        3,
        "link_speed_limit",
        "|link speed| above limits.max_link_speed",
    ),
    (
        4,
        "command_current_limit",
        "a current set-point above limits.max_current",
    ),
    (
        5,
        "measured_current_limit",
        "a measured current above limits.max_current (1 + limits.measured_current_tolerance)",
    ),
    (
        6,
        "roller_travel",
        "roller position outside [limits.roller_min, limits.roller_max]",
    ),
    (
        7,
        "encoder_jump",
        "an encoder moved more than limits.max_encoder_jump per tick",
    ),
    (8, "watchdog_tripped", "the device watchdog tripped"),
    (
        9,
        "device_disabled",
        "the device is not enabled although the host enables it",
    ),
    (
        10,
        "device_fault",
        "the device reports a driver or encoder fault or the e-stop",
    ),
    (
        11,
        "link_lost",
        "limits.max_missed_reads consecutive stale readings",
    ),
    (
        12,
        "overruns",
        "too many consecutive overrun or missed ticks",
    ),
];

impl SafetyFault {
    /// The log code (index into [`FAULTS`] + 1).
    pub const fn code(&self) -> u16 {
        match self {
            SafetyFault::NotFinite { .. } => 1,
            SafetyFault::Deflection { .. } => 2,
            SafetyFault::LinkSpeed { .. } => 3,
            SafetyFault::CommandCurrent { .. } => 4,
            SafetyFault::MeasuredCurrent { .. } => 5,
            SafetyFault::RollerTravel { .. } => 6,
            SafetyFault::EncoderJump { .. } => 7,
            SafetyFault::WatchdogTripped => 8,
            SafetyFault::DeviceDisabled => 9,
            SafetyFault::DeviceFault { .. } => 10,
            SafetyFault::LinkLost { .. } => 11,
            SafetyFault::Overruns { .. } => 12,
        }
    }

    /// Stable `snake_case` name (as in [`FAULTS`]).
    pub const fn name(&self) -> &'static str {
        FAULTS[self.code() as usize - 1].1
    }

    /// The name of log code `code`, if any.
    pub fn name_of(code: u16) -> Option<&'static str> {
        FAULTS.iter().find(|f| f.0 == code).map(|f| f.1)
    }
}

impl fmt::Display for SafetyFault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            SafetyFault::NotFinite { signal, value } => {
                write!(f, "{signal} is {value}: not a finite number")
            }
            SafetyFault::Deflection { value, limit } => write!(
                f,
                "deflection {value} rad exceeds the limit of ±{limit} rad (limits.max_deflection)"
            ),
            SafetyFault::LinkSpeed { value, limit } => write!(
                f,
                "link speed {value} rad/s exceeds the limit of ±{limit} rad/s (limits.max_link_speed)"
            ),
            SafetyFault::CommandCurrent {
                motor,
                value,
                limit,
            } => write!(
                f,
                "motor-{motor} current set-point {value} A exceeds the limit of ±{limit} A (limits.max_current)"
            ),
            SafetyFault::MeasuredCurrent {
                motor,
                value,
                limit,
            } => write!(
                f,
                "measured motor-{motor} current {value} A exceeds ±{limit} A (limits.max_current with limits.measured_current_tolerance)"
            ),
            SafetyFault::RollerTravel { value, min, max } => write!(
                f,
                "roller position {value} m is outside the travel [{min}, {max}] m: end stop broken or calibration wrong"
            ),
            SafetyFault::EncoderJump {
                encoder,
                counts,
                limit,
            } => write!(
                f,
                "{encoder} encoder jumped {counts} counts, more than the {limit} counts any motion could make: \
                 encoder signal lost or corrupted"
            ),
            SafetyFault::WatchdogTripped => write!(
                f,
                "the device watchdog tripped (no valid command within its timeout): currents are zero until a watchdog reset"
            ),
            SafetyFault::DeviceDisabled => write!(
                f,
                "the device is not enabled although the host enables it (driver disabled or device restarted)"
            ),
            SafetyFault::DeviceFault { status } => {
                write!(f, "the device reports")?;
                let s = DeviceStatus(status);
                let mut sep = " ";
                for (bit, what) in [
                    (DeviceStatus::DRIVER_FAULT_M1, "a motor-1 driver fault"),
                    (DeviceStatus::DRIVER_FAULT_M2, "a motor-2 driver fault"),
                    (DeviceStatus::ENCODER_FAULT, "an encoder fault"),
                    (DeviceStatus::ESTOP, "the emergency stop engaged"),
                ] {
                    if s.contains(bit) {
                        write!(f, "{sep}{what}")?;
                        sep = ", ";
                    }
                }
                write!(f, " (status bits {status:#06x})")
            }
            SafetyFault::LinkLost { missed } => write!(
                f,
                "no fresh reading from the device for {missed} consecutive ticks (limits.max_missed_reads): link lost"
            ),
            SafetyFault::Overruns { consecutive, limit } => write!(
                f,
                "{consecutive} consecutive ticks overran or missed their deadline (limit {limit}): the loop cannot keep its period"
            ),
        }
    }
}

/// Checks every reading and command against [`SafetyLimits`]; the first fault is latched.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SafetyMonitor {
    limits: SafetyLimits,
    last: Option<(u64, u64, [i64; 3])>,
    stale: u32,
    expect_enabled: bool,
    confirmed: bool,
    unconfirmed: u32,
    latched: Option<SafetyFault>,
    scope: SafetyScope,
}

/// A value more than this fraction above a current limit trips (f32 rounding passes).
const CURRENT_SLACK: f64 = 1e-6;

impl SafetyMonitor {
    /// A monitor with checked `limits`, no history, not expecting the device enabled.
    pub fn new(limits: &SafetyLimits) -> Result<Self, SetupError> {
        limits.validate()?;
        Ok(SafetyMonitor {
            limits: *limits,
            last: None,
            stale: 0,
            expect_enabled: false,
            confirmed: false,
            unconfirmed: 0,
            latched: None,
            scope: SafetyScope::ALL,
        })
    }

    /// Which checks apply (default all; a calibration checks no calibrated position).
    pub fn set_scope(&mut self, scope: SafetyScope) {
        self.scope = scope;
    }

    /// The limits in use.
    pub fn limits(&self) -> &SafetyLimits {
        &self.limits
    }

    /// The host now enables the drivers (`true`) or not. While enabled, the device must
    /// report [`DeviceStatus::ENABLED`] within `max_missed_reads` fresh readings and keep
    /// reporting it, or the monitor raises [`SafetyFault::DeviceDisabled`].
    pub fn expect_enabled(&mut self, on: bool) {
        if on != self.expect_enabled {
            self.confirmed = false;
            self.unconfirmed = 0;
        }
        self.expect_enabled = on;
    }

    /// The latched fault, if any.
    pub fn fault(&self) -> Option<SafetyFault> {
        self.latched
    }

    /// Clear the latch and forget the history (the next reading starts afresh).
    pub fn reset(&mut self) {
        let (limits, scope) = (self.limits, self.scope);
        *self = SafetyMonitor {
            limits,
            last: None,
            stale: 0,
            expect_enabled: false,
            confirmed: false,
            unconfirmed: 0,
            latched: None,
            scope,
        };
    }

    fn latch(&mut self, f: SafetyFault) -> Result<(), SafetyFault> {
        self.latched = Some(f);
        Err(f)
    }

    /// Check the reading of control tick `tick` (ticks increase; gaps are skipped ticks). An
    /// encoder jump is judged against the periods since the last fresh reading: the larger of
    /// the control ticks and the sample ticks (`sensors.tick`) between them.
    pub fn check_reading(&mut self, tick: u64, r: &Reading) -> Result<(), SafetyFault> {
        if let Some(f) = self.latched {
            return Err(f);
        }
        match self.inspect(tick, r) {
            Ok(()) => Ok(()),
            Err(f) => self.latch(f),
        }
    }

    fn inspect(&mut self, tick: u64, r: &Reading) -> Result<(), SafetyFault> {
        let lim = &self.limits;
        if !r.fresh {
            self.stale += 1;
            if self.stale >= lim.max_missed_reads {
                return Err(SafetyFault::LinkLost { missed: self.stale });
            }
            // A repeated sample says nothing new; the device state is checked when one arrives.
            return Ok(());
        }
        self.stale = 0;
        let st = r.status;
        if st.contains(DeviceStatus::WATCHDOG_TRIPPED) {
            return Err(SafetyFault::WatchdogTripped);
        }
        let bad = DeviceStatus::DRIVER_FAULT_M1
            | DeviceStatus::DRIVER_FAULT_M2
            | DeviceStatus::ENCODER_FAULT
            | DeviceStatus::ESTOP;
        if st.0 & bad.0 != 0 {
            return Err(SafetyFault::DeviceFault { status: st.0 });
        }
        if self.expect_enabled {
            if st.contains(DeviceStatus::ENABLED) {
                self.confirmed = true;
            } else if self.confirmed {
                return Err(SafetyFault::DeviceDisabled);
            } else {
                self.unconfirmed += 1;
                if self.unconfirmed > lim.max_missed_reads {
                    return Err(SafetyFault::DeviceDisabled);
                }
            }
        }
        let s = &r.sensors;
        for (signal, value) in [
            ("meas_q_g", s.q_g),
            ("meas_q_l", s.q_l),
            ("meas_q_m2", s.q_m2),
            ("meas_x_r", s.x_r),
            ("meas_deflection", s.deflection),
            ("est_w_g", s.w_g),
            ("est_w_l", s.w_l),
            ("est_w_m2", s.w_m2),
            ("est_deflection_rate", s.deflection_rate),
            ("meas_i_m1", s.i_m1),
            ("meas_i_m2", s.i_m2),
        ] {
            if !value.is_finite() {
                return Err(SafetyFault::NotFinite { signal, value });
            }
        }
        if let Some((t0, s0, c0)) = self.last {
            // Periods between the readings: the larger of the control ticks and the samples'
            // own ticks (a device may have advanced more than the host's ticks show).
            let ticks = tick
                .saturating_sub(t0)
                .max(s.tick.saturating_sub(s0))
                .max(1) as i64;
            for (i, encoder) in ["motor1", "link", "motor2"].into_iter().enumerate() {
                let counts = s.counts[i].wrapping_sub(c0[i]);
                let limit = lim.max_encoder_jump[i].saturating_mul(ticks);
                if counts.unsigned_abs() > limit.unsigned_abs() {
                    return Err(SafetyFault::EncoderJump {
                        encoder,
                        counts,
                        limit,
                    });
                }
            }
        }
        self.last = Some((tick, s.tick, s.counts));
        if self.scope.positions && !(s.deflection.abs() <= lim.max_deflection) {
            return Err(SafetyFault::Deflection {
                value: s.deflection,
                limit: lim.max_deflection,
            });
        }
        if !(s.w_l.abs() <= lim.max_link_speed) {
            return Err(SafetyFault::LinkSpeed {
                value: s.w_l,
                limit: lim.max_link_speed,
            });
        }
        for (m, value) in [(1u8, s.i_m1), (2u8, s.i_m2)] {
            let limit =
                lim.max_current[usize::from(m - 1)] * (1.0 + lim.measured_current_tolerance);
            if !(value.abs() <= limit) {
                return Err(SafetyFault::MeasuredCurrent {
                    motor: m,
                    value,
                    limit,
                });
            }
        }
        if self.scope.positions && !(s.x_r >= lim.roller_min && s.x_r <= lim.roller_max) {
            return Err(SafetyFault::RollerTravel {
                value: s.x_r,
                min: lim.roller_min,
                max: lim.roller_max,
            });
        }
        Ok(())
    }

    /// Check the current set-points about to be sent.
    pub fn check_command(&mut self, c: &Commands) -> Result<(), SafetyFault> {
        if let Some(f) = self.latched {
            return Err(f);
        }
        for (m, signal, value) in [(1u8, "i_m1_cmd", c.i_m1), (2u8, "i_m2_cmd", c.i_m2)] {
            if !value.is_finite() {
                return self.latch(SafetyFault::NotFinite { signal, value });
            }
            let limit = self.limits.max_current[usize::from(m - 1)];
            if !(value.abs() <= limit * (1.0 + CURRENT_SLACK)) {
                return self.latch(SafetyFault::CommandCurrent {
                    motor: m,
                    value,
                    limit,
                });
            }
        }
        Ok(())
    }

    /// Latch a fault found outside the monitor (the run manager's overrun count). A fault already
    /// latched stays.
    pub fn raise(&mut self, f: SafetyFault) -> SafetyFault {
        *self.latched.get_or_insert(f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::sensors::Sensors;

    fn cfg() -> ActuatorConfig {
        ActuatorConfig::paper_prototype()
    }

    fn ok_reading(tick: u64) -> Reading {
        let c = cfg();
        Reading {
            sensors: Sensors {
                tick,
                x_r: 0.5 * (c.rollers.min + c.rollers.max),
                ..Sensors::default()
            },
            status: DeviceStatus::ENABLED,
            fresh: true,
        }
    }

    #[test]
    fn defaults_come_from_the_config() {
        let c = cfg();
        let l = SafetyLimits::from_config(&c, 1e-3).unwrap();
        assert_eq!(l.max_deflection, c.vsam.deflection_limit);
        assert_eq!(l.max_current, [6.6, 15.0]);
        assert!((l.max_link_speed - 16.0 * c.motor1.max_speed / 100.0).abs() < 1e-12);
        // Motor 1 at 1640 rpm: 171.7 rad/s * 1 ms * 4000 / 2 pi = 109.3 counts per tick, x16.
        assert_eq!(l.max_encoder_jump, [1750, 175, 3712]);
        assert!(l.roller_min < c.rollers.min && l.roller_max > c.rollers.max);
    }

    #[test]
    fn validation_names_the_field() {
        let mut l = SafetyLimits::from_config(&cfg(), 1e-3).unwrap();
        l.max_current[1] = f64::NAN;
        let e = l.validate().unwrap_err();
        assert!(matches!(
            e,
            SetupError::OutOfRange {
                name: "limits.max_current[1]",
                ..
            }
        ));
        let mut l = SafetyLimits::from_config(&cfg(), 1e-3).unwrap();
        l.roller_max = l.roller_min - 1e-3;
        assert!(matches!(
            l.validate(),
            Err(SetupError::OutOfRange {
                name: "limits.roller_max",
                ..
            })
        ));
    }

    #[test]
    fn each_check_names_its_fault_and_latches() {
        let l = SafetyLimits::from_config(&cfg(), 1e-3).unwrap();
        type Spoil = fn(&mut Reading);
        let cases: [(&str, Spoil); 8] = [
            ("not_finite", |r| r.sensors.w_l = f64::NAN),
            ("deflection_limit", |r| r.sensors.deflection = 0.5),
            ("link_speed_limit", |r| r.sensors.w_l = -100.0),
            ("measured_current_limit", |r| r.sensors.i_m2 = 16.6),
            ("roller_travel", |r| r.sensors.x_r = 0.2),
            ("encoder_jump", |r| r.sensors.counts[1] = 100_000),
            ("watchdog_tripped", |r| {
                r.status = DeviceStatus::WATCHDOG_TRIPPED
            }),
            ("device_fault", |r| {
                r.status = DeviceStatus::ENABLED | DeviceStatus::ESTOP
            }),
        ];
        for (name, spoil) in cases {
            let mut m = SafetyMonitor::new(&l).unwrap();
            m.check_reading(0, &ok_reading(0)).unwrap();
            let mut r = ok_reading(1);
            spoil(&mut r);
            let f = m.check_reading(1, &r).unwrap_err();
            assert_eq!(f.name(), name, "{f}");
            assert_eq!(SafetyFault::name_of(f.code()), Some(name));
            // Latched: a good reading and a good command still report it.
            let again = m.check_reading(2, &ok_reading(2)).unwrap_err();
            assert_eq!(again.code(), f.code());
            assert_eq!(
                m.check_command(&Commands::default()).unwrap_err().code(),
                f.code()
            );
            assert_eq!(m.fault().map(|f| f.code()), Some(f.code()));
            m.reset();
            assert_eq!(m.check_reading(3, &ok_reading(3)), Ok(()));
        }
    }

    #[test]
    fn jumps_scale_with_the_ticks_between_readings() {
        let l = SafetyLimits::from_config(&cfg(), 1e-3).unwrap();
        let mut m = SafetyMonitor::new(&l).unwrap();
        m.check_reading(0, &ok_reading(0)).unwrap();
        let mut r = ok_reading(3);
        r.sensors.counts[0] = 3 * l.max_encoder_jump[0];
        assert_eq!(
            m.check_reading(3, &r),
            Ok(()),
            "three ticks allow three jumps"
        );
        let mut r = ok_reading(4);
        r.sensors.counts[0] = 4 * l.max_encoder_jump[0] + 1;
        let f = m.check_reading(4, &r).unwrap_err();
        assert!(matches!(
            f,
            SafetyFault::EncoderJump {
                encoder: "motor1",
                ..
            }
        ));
    }

    #[test]
    fn link_loss_and_disabled_device() {
        let l = SafetyLimits::from_config(&cfg(), 1e-3).unwrap();
        let mut m = SafetyMonitor::new(&l).unwrap();
        let stale = Reading {
            fresh: false,
            ..ok_reading(0)
        };
        for k in 0..l.max_missed_reads - 1 {
            m.check_reading(u64::from(k), &stale).unwrap();
        }
        let f = m.check_reading(9, &stale).unwrap_err();
        assert_eq!(f, SafetyFault::LinkLost { missed: 5 });
        assert!(std::format!("{f}").contains("5 consecutive"));

        let mut m = SafetyMonitor::new(&l).unwrap();
        m.expect_enabled(true);
        let off = Reading {
            status: DeviceStatus::NONE,
            ..ok_reading(0)
        };
        m.check_reading(0, &off).unwrap();
        m.check_reading(1, &ok_reading(1)).unwrap();
        assert_eq!(m.check_reading(2, &off), Err(SafetyFault::DeviceDisabled));
        let mut m = SafetyMonitor::new(&l).unwrap();
        m.expect_enabled(true);
        let r: std::vec::Vec<_> = (0..10).map(|k| m.check_reading(k, &off)).collect();
        assert!(
            r.contains(&Err(SafetyFault::DeviceDisabled)),
            "never enabled"
        );
    }

    #[test]
    fn commands_over_the_limit_or_nan() {
        let l = SafetyLimits::from_config(&cfg(), 1e-3).unwrap();
        let mut m = SafetyMonitor::new(&l).unwrap();
        let at_limit = Commands {
            i_m1: 6.6 * (1.0 + 1e-12),
            i_m2: -15.0,
        };
        assert_eq!(m.check_command(&at_limit), Ok(()));
        let f = m
            .check_command(&Commands {
                i_m1: 7.0,
                i_m2: 0.0,
            })
            .unwrap_err();
        assert_eq!(f.name(), "command_current_limit");
        let msg = std::format!("{f}");
        assert!(msg.contains("7 A") && msg.contains("6.6 A"), "{msg}");
        let mut m = SafetyMonitor::new(&l).unwrap();
        let f = m
            .check_command(&Commands {
                i_m1: 0.0,
                i_m2: f64::INFINITY,
            })
            .unwrap_err();
        assert_eq!(
            f,
            SafetyFault::NotFinite {
                signal: "i_m2_cmd",
                value: f64::INFINITY
            }
        );
    }

    #[test]
    fn fault_table_is_in_code_order() {
        for (i, f) in FAULTS.iter().enumerate() {
            assert_eq!(f.0 as usize, i + 1);
        }
    }
}
