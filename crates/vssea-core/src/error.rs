//! Error values of the core: small `Copy` enums, no strings, no allocation (they are returned
//! from the no_std loop parts). Every message names the field or argument, the value and the
//! allowed range (as a [`Range`], in interval notation). The bindings map each enum to one
//! Python exception class.

use core::fmt;

/// A number as messages show it: plain decimals for ordinary magnitudes, scientific notation
/// for very large or small ones (`1e300`, `5e-324`, where `{}` would print hundreds of digits).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Num(pub f64);

impl fmt::Display for Num {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let v = self.0;
        if v.is_finite() && v != 0.0 && !(1e-5..1e16).contains(&v.abs()) {
            write!(f, "{v:e}")
        } else {
            write!(f, "{v}")
        }
    }
}

/// An allowed interval of values, each end closed (the bound is allowed) or open (it is not).
/// Displayed in the usual notation: `[0, 1.5)`, `(0, inf)`, `[1e-6, 0.1]`; an infinite end is
/// always open.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Range {
    /// Lower bound.
    pub min: f64,
    /// Upper bound.
    pub max: f64,
    /// Whether `min` itself is allowed.
    pub min_closed: bool,
    /// Whether `max` itself is allowed.
    pub max_closed: bool,
}

impl Range {
    /// `[min, max]`.
    pub const fn closed(min: f64, max: f64) -> Self {
        Range {
            min,
            max,
            min_closed: true,
            max_closed: true,
        }
    }

    /// `(min, max)`.
    pub const fn open(min: f64, max: f64) -> Self {
        Range {
            min,
            max,
            min_closed: false,
            max_closed: false,
        }
    }

    /// `[min, max)`.
    pub const fn closed_open(min: f64, max: f64) -> Self {
        Range {
            min,
            max,
            min_closed: true,
            max_closed: false,
        }
    }

    /// `(min, max]`.
    pub const fn open_closed(min: f64, max: f64) -> Self {
        Range {
            min,
            max,
            min_closed: false,
            max_closed: true,
        }
    }

    /// Whether `v` is inside (false for NaN).
    #[inline]
    pub fn contains(&self, v: f64) -> bool {
        let lo = if self.min_closed {
            v >= self.min
        } else {
            v > self.min
        };
        let hi = if self.max_closed {
            v <= self.max
        } else {
            v < self.max
        };
        lo && hi
    }
}

impl fmt::Display for Range {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let open = if self.min_closed && self.min.is_finite() {
            '['
        } else {
            '('
        };
        let close = if self.max_closed && self.max.is_finite() {
            ']'
        } else {
            ')'
        };
        write!(f, "{open}{}, {}{close}", Num(self.min), Num(self.max))
    }
}

/// A bad argument to an elastica or mechanism solve, or a solve that did not converge.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ElasticaError {
    /// `name` = `value` is outside `range` (or not a number).
    OutOfRange {
        /// Argument name.
        name: &'static str,
        /// The value given.
        value: f64,
        /// The accepted values.
        range: Range,
    },
    /// No load up to `alpha_max` bends the tip as far as `y` at inclination `beta`: the largest
    /// lateral deflection on the primary branch is `y_max`.
    Unreachable {
        /// The lateral deflection asked for, `y / L`.
        y: f64,
        /// The load inclination, rad.
        beta: f64,
        /// The largest `y / L` of a load in `[0, alpha_max]` at that inclination.
        y_max: f64,
        /// The largest load accepted, `F L^2 / (E I)`.
        alpha_max: f64,
    },
    /// A solver gave up after its proven iteration bound (a bug: please report the input).
    NoConvergence {
        /// Argument name.
        name: &'static str,
        /// The value given.
        value: f64,
        /// Iterations (or function evaluations) spent.
        iterations: u32,
    },
}

impl fmt::Display for ElasticaError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            ElasticaError::OutOfRange { name, value, range } => {
                write!(
                    f,
                    "{name} = {} is outside the allowed range {range}",
                    Num(value)
                )
            }
            ElasticaError::Unreachable {
                y,
                beta,
                y_max,
                alpha_max,
            } => write!(
                f,
                "y = {} is outside the allowed range {} at beta = {}: no load alpha in \
                 [0, {}] deflects the tip further than y = {y_max}",
                Num(y),
                Range::closed(0.0, y_max),
                Num(beta),
                Num(alpha_max)
            ),
            ElasticaError::NoConvergence {
                name,
                value,
                iterations,
            } => write!(
                f,
                "elastica solve for {name} = {} did not converge in {iterations} \
                 iterations (please report this input)",
                Num(value)
            ),
        }
    }
}

/// A configuration value outside its allowed range, or two values that contradict each other.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ConfigError {
    /// `field` = `value` is outside `[min, max]` (or not finite).
    OutOfRange {
        /// Dotted field name, as in the TOML file (`leaf.thickness`).
        field: &'static str,
        /// The value given.
        value: f64,
        /// Smallest allowed value.
        min: f64,
        /// Largest allowed value.
        max: f64,
    },
    /// `field` = `value` must be `relation` `other` = `bound`.
    Inconsistent {
        /// Dotted field name.
        field: &'static str,
        /// The value given.
        value: f64,
        /// The relation that must hold, such as `"<"`.
        relation: &'static str,
        /// The other field.
        other: &'static str,
        /// The other field's value.
        bound: f64,
    },
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            ConfigError::OutOfRange {
                field,
                value,
                min,
                max,
            } => {
                write!(
                    f,
                    "{field} = {value} is outside the allowed range [{min}, {max}]"
                )
            }
            ConfigError::Inconsistent {
                field,
                value,
                relation,
                other,
                bound,
            } => {
                write!(f, "{field} = {value} must be {relation} {other} = {bound}")
            }
        }
    }
}

/// Why a torque map could not be built, read or queried.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MapError {
    /// A build or query argument outside its range.
    OutOfRange {
        /// Argument name.
        name: &'static str,
        /// The value given.
        value: f64,
        /// The accepted values.
        range: Range,
    },
    /// The configuration the map would be built from is invalid.
    Config(ConfigError),
    /// A batch's array `name` has `len` values where the first array has `expected`.
    LengthMismatch {
        /// The array whose length differs.
        name: &'static str,
        /// Its length.
        len: usize,
        /// The length of the first array.
        expected: usize,
    },
    /// The configuration stored in a map file is invalid (the file is damaged or was edited).
    EmbeddedConfig(ConfigError),
    /// A table value of a map file is outside what a built map can hold (`table[index]`).
    TableValue {
        /// The table (`"safe_deflection"`).
        table: &'static str,
        /// Index in the table.
        index: usize,
        /// The value found.
        value: f64,
        /// The values a built map holds there.
        range: Range,
    },
    /// The large deflection model failed at a grid node.
    Model(ElasticaError),
    /// The file is shorter than its header says (truncated at `at` of `expected` bytes).
    Truncated {
        /// Bytes present.
        at: usize,
        /// Bytes required.
        expected: usize,
    },
    /// The file does not start with the vssea map magic bytes.
    BadMagic,
    /// The file's format version is not one this build reads.
    Version {
        /// Version found in the file.
        found: u32,
        /// Version this build reads.
        supported: u32,
    },
    /// The stored checksum does not match the contents: the file is corrupt.
    Checksum {
        /// CRC-32 stored in the file.
        stored: u32,
        /// CRC-32 of the contents read.
        computed: u32,
    },
    /// The header is not valid (`what` names the part).
    Header {
        /// What is wrong.
        what: &'static str,
    },
    /// The map was built from another configuration than the one expected.
    ConfigMismatch,
}

impl fmt::Display for MapError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            MapError::OutOfRange { name, value, range } => {
                write!(f, "{name} = {} is outside the allowed range {range}", Num(value))
            }
            MapError::Config(e) => write!(f, "invalid configuration: {e}"),
            MapError::LengthMismatch {
                name,
                len,
                expected,
            } => write!(
                f,
                "{name} has {len} values, x_r has {expected}: the arrays must have the same length"
            ),
            MapError::EmbeddedConfig(e) => {
                write!(f, "the configuration stored in the torque map file is invalid: {e}")
            }
            MapError::TableValue {
                table,
                index,
                value,
                range,
            } => write!(
                f,
                "torque map file: {table}[{index}] = {} is outside the allowed range {range}",
                Num(value)
            ),
            MapError::Model(e) => write!(f, "large deflection model failed: {e}"),
            MapError::Truncated { at, expected } => {
                write!(f, "torque map file is truncated: {at} bytes present, {expected} expected")
            }
            MapError::BadMagic => write!(f, "not a vssea torque map file (bad magic bytes)"),
            MapError::Version { found, supported } => write!(
                f,
                "torque map format version {found} is not supported (this build reads version {supported})"
            ),
            MapError::Checksum { stored, computed } => write!(
                f,
                "torque map file is corrupt: checksum {computed:#010x} does not match the stored {stored:#010x}"
            ),
            MapError::Header { what } => write!(f, "torque map header is invalid: {what}"),
            MapError::ConfigMismatch => write!(
                f,
                "torque map was built from a different actuator configuration than the one given"
            ),
        }
    }
}

impl From<ConfigError> for MapError {
    fn from(e: ConfigError) -> Self {
        MapError::Config(e)
    }
}

impl From<ElasticaError> for MapError {
    fn from(e: ElasticaError) -> Self {
        MapError::Model(e)
    }
}

#[cfg(feature = "std")]
impl std::error::Error for ElasticaError {}
#[cfg(feature = "std")]
impl std::error::Error for ConfigError {}
#[cfg(feature = "std")]
impl std::error::Error for MapError {}
