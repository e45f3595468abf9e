//! Time profiles: references, stiffness schedules and load torques as functions of the tick.
//!
//! A [`Profile`] is plain `Copy` data (an array profile borrows its samples), evaluated at an
//! integer tick: `t = tick * dt`, never an accumulated time (so a run is the same bits at any length). Every profile
//! returns its value and its time derivative, which the PIDs use as the reference rate of
//! Eqs. 12-14 (`q_dot_ref`); steps have rate 0 (no derivative kick).

use crate::fault::{check, SetupError};
use core::f64::consts::TAU;
use libm::sincos;

/// A scalar function of time. Units are those of the quantity it drives (rad, Nm, Nm/rad, m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Profile<'a> {
    /// `value` at all times.
    Constant(f64),
    /// `before` for `t < time`, `after` from `time` on (s).
    Step {
        /// Switching time, s.
        time: f64,
        /// Value before the step.
        before: f64,
        /// Value from the step on.
        after: f64,
    },
    /// `from` until `start`, linear to `to` at `end`, then `to` (s).
    Ramp {
        /// Start of the ramp, s.
        start: f64,
        /// End of the ramp, s (> `start`).
        end: f64,
        /// Value before the ramp.
        from: f64,
        /// Value after the ramp.
        to: f64,
    },
    /// `offset` before `start`, then `offset + amplitude sin(2 pi frequency (t - start) + phase)`
    /// for `cycles` periods, then the value reached (held, rate 0).
    Sine {
        /// Mean value.
        offset: f64,
        /// Amplitude.
        amplitude: f64,
        /// Frequency, Hz.
        frequency: f64,
        /// Phase at `start`, rad.
        phase: f64,
        /// Start time, s.
        start: f64,
        /// Number of periods (`f64::INFINITY`: forever).
        cycles: f64,
    },
    /// The paper's Fig. 11 trajectory: `offset` before `start`, then
    /// `offset + amplitude (1 - cos(2 pi frequency (t - start)))` (smooth start, peak-to-peak
    /// `2 amplitude`) for `cycles` periods, then the value reached. As a roller-position
    /// reference from the soft to the stiff end it is the stiffness cycle of Fig. 13.
    OneMinusCos {
        /// Value before the start and at every full period.
        offset: f64,
        /// Amplitude `K`.
        amplitude: f64,
        /// Frequency `f`, Hz.
        frequency: f64,
        /// Start time, s (the paper's 1 s).
        start: f64,
        /// Number of periods (`f64::INFINITY`: forever).
        cycles: f64,
    },
    /// One sample per control tick (sample `k` at `t = k dt`); the last sample is held after
    /// the end; an empty slice is 0. The rate is the backward difference.
    Samples(&'a [f64]),
}

/// A profile evaluated at one tick.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Sample {
    /// Value.
    pub value: f64,
    /// Time derivative, value units per second.
    pub rate: f64,
}

/// The phase `2 pi f tau` at `tau` after the start, frozen after `cycles` periods (and
/// whether it is frozen).
#[inline]
fn phase_of(tau: f64, frequency: f64, cycles: f64) -> (f64, bool) {
    if frequency * tau >= cycles {
        (TAU * cycles, true)
    } else {
        (TAU * frequency * tau, false)
    }
}

impl Default for Profile<'_> {
    fn default() -> Self {
        Profile::Constant(0.0)
    }
}

impl<'a> Profile<'a> {
    /// The value and rate at `tick` for a control period `dt` (s).
    #[inline]
    pub fn at(&self, tick: u64, dt: f64) -> Sample {
        let t = tick as f64 * dt;
        match *self {
            Profile::Constant(v) => Sample {
                value: v,
                rate: 0.0,
            },
            Profile::Step {
                time,
                before,
                after,
            } => Sample {
                value: if t < time { before } else { after },
                rate: 0.0,
            },
            Profile::Ramp {
                start,
                end,
                from,
                to,
            } => {
                if t <= start {
                    Sample {
                        value: from,
                        rate: 0.0,
                    }
                } else if t >= end {
                    Sample {
                        value: to,
                        rate: 0.0,
                    }
                } else {
                    let slope = (to - from) / (end - start);
                    Sample {
                        value: from + slope * (t - start),
                        rate: slope,
                    }
                }
            }
            Profile::Sine {
                offset,
                amplitude,
                frequency,
                phase,
                start,
                cycles,
            } => {
                if t < start {
                    Sample {
                        value: offset,
                        rate: 0.0,
                    }
                } else {
                    let (a, hold) = phase_of(t - start, frequency, cycles);
                    // One argument reduction for both (the same bits as `sin` and `cos`).
                    let (sin_a, cos_a) = sincos(a + phase);
                    let rate = if hold {
                        0.0
                    } else {
                        amplitude * TAU * frequency * cos_a
                    };
                    Sample {
                        value: offset + amplitude * sin_a,
                        rate,
                    }
                }
            }
            Profile::OneMinusCos {
                offset,
                amplitude,
                frequency,
                start,
                cycles,
            } => {
                if t < start {
                    Sample {
                        value: offset,
                        rate: 0.0,
                    }
                } else {
                    let (a, hold) = phase_of(t - start, frequency, cycles);
                    let (sin_a, cos_a) = sincos(a);
                    let rate = if hold {
                        0.0
                    } else {
                        amplitude * TAU * frequency * sin_a
                    };
                    Sample {
                        value: offset + amplitude * (1.0 - cos_a),
                        rate,
                    }
                }
            }
            Profile::Samples(s) => {
                if s.is_empty() {
                    return Sample::default();
                }
                let k = tick.min(s.len() as u64 - 1) as usize;
                let rate = if k > 0 && (tick as usize) < s.len() {
                    (s[k] - s[k - 1]) / dt
                } else {
                    0.0
                };
                Sample { value: s[k], rate }
            }
        }
    }

    /// The value at tick 0.
    pub fn initial(&self) -> f64 {
        self.at(0, 1.0).value
    }

    /// Check that every parameter is finite (and the ramp and frequency sensible); `name`
    /// names the profile in the error (`scenario.load`).
    pub fn validate(&self, name: &'static str) -> Result<(), SetupError> {
        let big = f64::MAX;
        match *self {
            Profile::Constant(v) => {
                check(name, v, -big, big)?;
            }
            Profile::Step {
                time,
                before,
                after,
            } => {
                check(name, time, -big, big)?;
                check(name, before, -big, big)?;
                check(name, after, -big, big)?;
            }
            Profile::Ramp {
                start,
                end,
                from,
                to,
            } => {
                check(name, start, -big, big)?;
                check(name, end, start, big)?;
                if end <= start {
                    return Err(SetupError::OutOfRange {
                        name,
                        value: end,
                        min: start,
                        max: big,
                    });
                }
                check(name, from, -big, big)?;
                check(name, to, -big, big)?;
            }
            Profile::Sine {
                offset,
                amplitude,
                frequency,
                phase,
                start,
                cycles,
            } => {
                check(name, offset, -big, big)?;
                check(name, amplitude, -big, big)?;
                check(name, frequency, 0.0, 1e6)?;
                check(name, phase, -big, big)?;
                check(name, start, -big, big)?;
                cycles_ok(name, cycles)?;
            }
            Profile::OneMinusCos {
                offset,
                amplitude,
                frequency,
                start,
                cycles,
            } => {
                check(name, offset, -big, big)?;
                check(name, amplitude, -big, big)?;
                check(name, frequency, 0.0, 1e6)?;
                check(name, start, -big, big)?;
                cycles_ok(name, cycles)?;
            }
            Profile::Samples(s) => {
                for &v in s {
                    check(name, v, -big, big)?;
                }
            }
        }
        Ok(())
    }

    /// The smallest and largest value over ticks `0..ticks` (exact for the analytic kinds,
    /// a scan for samples).
    pub fn range(&self, ticks: u64, dt: f64) -> (f64, f64) {
        let last = ticks.saturating_sub(1);
        let t_end = last as f64 * dt;
        let pair = |a: f64, b: f64| (a.min(b), a.max(b));
        match *self {
            Profile::Constant(v) => (v, v),
            // Monotone in time: the extremes are at the ends of the window.
            Profile::Step { .. } | Profile::Ramp { .. } => {
                pair(self.at(0, dt).value, self.at(last, dt).value)
            }
            Profile::Sine {
                offset,
                amplitude,
                start,
                ..
            } => {
                if start > t_end {
                    (offset, offset)
                } else {
                    let a = amplitude.abs();
                    (offset - a, offset + a)
                }
            }
            Profile::OneMinusCos {
                offset,
                amplitude,
                start,
                ..
            } => {
                if start > t_end {
                    (offset, offset)
                } else {
                    pair(offset, offset + 2.0 * amplitude)
                }
            }
            Profile::Samples(s) => {
                if s.is_empty() {
                    return (0.0, 0.0);
                }
                let n = (ticks as usize).clamp(1, s.len());
                s[..n]
                    .iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
                        (lo.min(v), hi.max(v))
                    })
            }
        }
    }
}

fn cycles_ok(name: &'static str, cycles: f64) -> Result<(), SetupError> {
    if cycles >= 0.0 {
        Ok(())
    } else {
        Err(SetupError::OutOfRange {
            name,
            value: cycles,
            min: 0.0,
            max: f64::INFINITY,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn analytic_profiles_and_rates() {
        let dt = 1e-3;
        let p = Profile::OneMinusCos {
            offset: 0.0,
            amplitude: 2.0,
            frequency: 0.5,
            start: 1.0,
            cycles: f64::INFINITY,
        };
        assert_eq!(p.at(999, dt).value, 0.0);
        let s = p.at(2000, dt); // t = 2 s: half a period after the start
        assert!((s.value - 4.0).abs() < 1e-12 && s.rate.abs() < 1e-12);
        let s = p.at(1500, dt); // quarter period: value K, rate K w
        assert!((s.value - 2.0).abs() < 1e-12 && (s.rate - 2.0 * TAU * 0.5).abs() < 1e-9);
        let once = Profile::OneMinusCos {
            offset: 1.0,
            amplitude: 2.0,
            frequency: 0.5,
            start: 1.0,
            cycles: 1.0,
        };
        assert_eq!(
            once.at(3500, dt),
            Sample {
                value: 1.0,
                rate: 0.0
            }
        );
        assert!((once.at(2000, dt).value - 5.0).abs() < 1e-12);
        let r = Profile::Ramp {
            start: 1.0,
            end: 2.0,
            from: 1.0,
            to: 3.0,
        };
        assert_eq!(
            r.at(1500, dt),
            Sample {
                value: 2.0,
                rate: 2.0
            }
        );
        assert_eq!(r.at(2500, dt).value, 3.0);
        let st = Profile::Step {
            time: 2.0,
            before: 0.0,
            after: 5.0,
        };
        assert_eq!(st.at(1999, dt).value, 0.0);
        assert_eq!(st.at(2000, dt).value, 5.0);
    }

    #[test]
    fn samples_hold_the_last_value() {
        let d = [1.0, 2.0, 4.0];
        let p = Profile::Samples(&d);
        assert_eq!(
            p.at(0, 0.5),
            Sample {
                value: 1.0,
                rate: 0.0
            }
        );
        assert_eq!(
            p.at(2, 0.5),
            Sample {
                value: 4.0,
                rate: 4.0
            }
        );
        assert_eq!(
            p.at(10, 0.5),
            Sample {
                value: 4.0,
                rate: 0.0
            }
        );
        assert_eq!(Profile::Samples(&[]).at(3, 1.0), Sample::default());
        assert_eq!(p.range(2, 1.0), (1.0, 2.0));
    }

    #[test]
    fn validation_rejects_nonsense() {
        assert!(Profile::Constant(f64::NAN).validate("x").is_err());
        assert!(Profile::Ramp {
            start: 1.0,
            end: 1.0,
            from: 0.0,
            to: 1.0
        }
        .validate("x")
        .is_err());
        assert!(Profile::Sine {
            offset: 0.0,
            amplitude: 1.0,
            frequency: -1.0,
            phase: 0.0,
            start: 0.0,
            cycles: 1.0
        }
        .validate("x")
        .is_err());
        assert!(Profile::Samples(&[0.0, f64::INFINITY])
            .validate("x")
            .is_err());
    }
}
