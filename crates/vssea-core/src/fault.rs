//! Errors and faults of the control loop: small `Copy` values, no strings, no allocation
//! (what a loop on any target can return and test without allocating).
//!
//! - [`SetupError`]: a constructor (plant, sensors, controller, scenario) refused its
//!   arguments. Returned once, before the loop runs.
//! - [`Faults`]: conditions the loop met during one tick (a current limit, a hard stop, a
//!   spring point outside the map). The loop never panics and never stops on a fault; it
//!   reports the set so that a supervisor (or a test) can act on it.

use crate::error::ConfigError;
use core::fmt;

/// A loop part could not be set up from the arguments given.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SetupError {
    /// The actuator configuration is invalid.
    Config(ConfigError),
    /// `name` = `value` is outside `[min, max]` (or not finite).
    OutOfRange {
        /// Argument name (dotted, as in the scenario: `plant.substeps`).
        name: &'static str,
        /// The value given.
        value: f64,
        /// Smallest accepted value.
        min: f64,
        /// Largest accepted value.
        max: f64,
    },
    /// The spring model is [`SpringModel::Map`](crate::plant::dynamics::SpringModel::Map) but no
    /// torque map was given.
    MissingMap,
    /// The torque map was built from another configuration than the plant's.
    MapConfigMismatch,
    /// The spring model `spring` (the small deflection model, Eqs. 8, 9) holds for uniform
    /// leaves only, and the configuration's leaf has another profile (use the torque map).
    UniformLeafOnly {
        /// The spring model asked for.
        spring: &'static str,
    },
    /// An output buffer is too short: `len` values given, `needed` required.
    BufferTooShort {
        /// Values given.
        len: usize,
        /// Values required.
        needed: usize,
    },
    /// The backend runs only on the `needs` clock (`wall` or `stepped`), the run was given
    /// the other.
    ClockMismatch {
        /// The clock the backend needs.
        needs: &'static str,
        /// The clock given.
        given: &'static str,
    },
}

impl fmt::Display for SetupError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            SetupError::Config(e) => write!(f, "invalid configuration: {e}"),
            SetupError::OutOfRange {
                name,
                value,
                min,
                max,
            } => {
                write!(
                    f,
                    "{name} = {value} is outside the allowed range [{min}, {max}]"
                )
            }
            SetupError::MissingMap => write!(
                f,
                "the spring model is the torque map, but no map was given"
            ),
            SetupError::MapConfigMismatch => {
                write!(
                    f,
                    "the torque map was built from a different actuator configuration: its spring \
                     differs (leaves, lever radius, deflection limit, roller travel or screw lead)"
                )
            }
            SetupError::UniformLeafOnly { spring } => write!(
                f,
                "the {spring} spring holds for uniform leaves, and leaf.profile is not uniform: use the torque map"
            ),
            SetupError::BufferTooShort { len, needed } => {
                write!(f, "output buffer holds {len} values, {needed} are needed")
            }
            SetupError::ClockMismatch { needs, given } => write!(
                f,
                "the backend runs on the {needs} clock, the run was given the {given} clock \
                 (a device on its own clock needs the wall clock; a stepped link, the stepped clock)"
            ),
        }
    }
}

impl From<ConfigError> for SetupError {
    fn from(e: ConfigError) -> Self {
        SetupError::Config(e)
    }
}

#[cfg(feature = "std")]
impl std::error::Error for SetupError {}

/// Check that `value` is finite and inside `[min, max]`.
pub(crate) fn check(name: &'static str, value: f64, min: f64, max: f64) -> Result<f64, SetupError> {
    if value.is_finite() && value >= min && value <= max {
        Ok(value)
    } else {
        Err(SetupError::OutOfRange {
            name,
            value,
            min,
            max,
        })
    }
}

/// The set of faults met during one tick (a bit set; [`Faults::NONE`] when all is well).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Hash)]
pub struct Faults(pub u16);

impl Faults {
    /// No fault.
    pub const NONE: Faults = Faults(0);
    /// Motor 1's commanded current exceeded the driver limit and was clamped.
    pub const CURRENT_LIMIT_M1: Faults = Faults(1 << 0);
    /// Motor 2's commanded current exceeded the driver limit and was clamped.
    pub const CURRENT_LIMIT_M2: Faults = Faults(1 << 1);
    /// A driver is limiting to its continuous current (the I^2t estimate is above it).
    pub const THERMAL_LIMIT: Faults = Faults(1 << 2);
    /// The deflection reached the hard stop (`|q_l - q_g|` > `vsam.deflection_limit`).
    pub const DEFLECTION_STOP: Faults = Faults(1 << 3);
    /// The rollers reached an end of their travel.
    pub const ROLLER_STOP: Faults = Faults(1 << 4);
    /// A spring evaluation fell outside the torque map (clamped or extended linearly).
    pub const MAP_OUT_OF_RANGE: Faults = Faults(1 << 5);
    /// The deflection exceeded the safe deflection of the current roller position.
    pub const UNSAFE_DEFLECTION: Faults = Faults(1 << 6);
    /// A controller output saturated at its limit.
    pub const CONTROL_SATURATED: Faults = Faults(1 << 7);
    /// The link touches the wall of the environment (information, not an error).
    pub const WALL_CONTACT: Faults = Faults(1 << 8);
    /// Motor 1's driver could not push its current set-point: the back-EMF and the winding's
    /// resistance used its whole output voltage.
    pub const VOLTAGE_LIMIT_M1: Faults = Faults(1 << 9);
    /// Motor 2's driver reached its output voltage.
    pub const VOLTAGE_LIMIT_M2: Faults = Faults(1 << 10);

    /// Whether every fault of `other` is in `self`.
    #[inline]
    pub const fn contains(self, other: Faults) -> bool {
        self.0 & other.0 == other.0
    }

    /// Whether no fault is set.
    #[inline]
    pub const fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// Add the faults of `other`.
    #[inline]
    pub fn insert(&mut self, other: Faults) {
        self.0 |= other.0;
    }

    /// Add `other` if `cond` holds.
    #[inline]
    pub fn set_if(&mut self, other: Faults, cond: bool) {
        self.0 |= other.0 * u16::from(cond);
    }
}

impl core::ops::BitOr for Faults {
    type Output = Faults;
    #[inline]
    fn bitor(self, rhs: Faults) -> Faults {
        Faults(self.0 | rhs.0)
    }
}

impl core::ops::BitOrAssign for Faults {
    #[inline]
    fn bitor_assign(&mut self, rhs: Faults) {
        self.0 |= rhs.0;
    }
}

/// Every fault bit with its `snake_case` name, in bit order (the `faults` channel and
/// [`Summary::faults`](crate::sim::Summary::faults) are sets of these).
pub const FAULT_NAMES: &[(&str, Faults)] = &[
    ("current_limit_m1", Faults::CURRENT_LIMIT_M1),
    ("current_limit_m2", Faults::CURRENT_LIMIT_M2),
    ("thermal_limit", Faults::THERMAL_LIMIT),
    ("deflection_stop", Faults::DEFLECTION_STOP),
    ("roller_stop", Faults::ROLLER_STOP),
    ("map_out_of_range", Faults::MAP_OUT_OF_RANGE),
    ("unsafe_deflection", Faults::UNSAFE_DEFLECTION),
    ("control_saturated", Faults::CONTROL_SATURATED),
    ("wall_contact", Faults::WALL_CONTACT),
    ("voltage_limit_m1", Faults::VOLTAGE_LIMIT_M1),
    ("voltage_limit_m2", Faults::VOLTAGE_LIMIT_M2),
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fault_set_operations() {
        let mut f = Faults::NONE;
        assert!(f.is_empty());
        f.insert(Faults::ROLLER_STOP);
        f.set_if(Faults::WALL_CONTACT, false);
        f.set_if(Faults::CURRENT_LIMIT_M1, true);
        assert!(f.contains(Faults::ROLLER_STOP | Faults::CURRENT_LIMIT_M1));
        assert!(!f.contains(Faults::WALL_CONTACT));
    }

    #[test]
    fn check_names_the_argument() {
        assert_eq!(check("a", 1.0, 0.0, 2.0), Ok(1.0));
        let e = check("plant.substeps", f64::NAN, 1.0, 1000.0).unwrap_err();
        assert!(matches!(
            e,
            SetupError::OutOfRange {
                name: "plant.substeps",
                ..
            }
        ));
    }
}
