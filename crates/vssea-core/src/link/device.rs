//! A bench's device configuration (feature `std`): which actuator, how its encoders and
//! currents are calibrated, the host's safety limits, the homing settings and the link, as
//! one TOML file.
//!
//! ```toml
//! actuator_file = "actuator.toml"     # or an inline [actuator] table (exactly one of the two)
//!
//! [link]
//! address = "127.0.0.1:5005"          # the device, IP:port
//! period_us = 1000                    # control period, µs (default 1000)
//! read_timeout_us = 800               # wall clock: how long a read waits for the sensor frame, µs (default 800)
//! watchdog_timeout_us = 50000         # optional: the device watchdog's timeout the host asks for, µs
//! key_file = "link.key"               # optional: the shared key of authenticated frames (or key = "64 hex digits")
//!
//! [calibration]                       # optional: absent = nominal (from the actuator, no offsets)
//! rad_per_count = [0.0015707963267948967, 0.00015707963267948965, 0.0015707963267948967]
//! gear_ratio = 100.0
//! zero_counts = [0, 0, 0]
//! current_scale = [1.0, 1.0]
//!
//! [limits]                            # optional: changes to safety::SafetyLimits::from_config
//! max_missed_reads = 50               #   e.g. a PC busy with other work
//! max_consecutive_overruns = 0
//!
//! [homing]                            # optional: changes to calibrate::HomingOptions::default()
//! ```
//!
//! `[limits]` and `[homing]` hold only the fields they change: the core overlays them on the
//! defaults (`crate::overlay`). `[calibration]` is complete (the calibration writes it).
//! Unknown fields are rejected, and errors name the field (`link.read_timeout_us`,
//! `limits.max_deflection`, `calibration.rad_per_count[1]`) with the value and the allowed
//! range, or the line and column of a TOML syntax error.
//!
//! Calibration lives here, not in [`ActuatorConfig`]: torque maps embed the actuator
//! configuration they were built from and refuse any other, so recalibrating a bench (new
//! zero offsets after every power-up) must not touch it (see [`crate::control::calibrate`]).

use crate::config::{ActuatorConfig, ConfigFileError};
use crate::control::calibrate::HomingOptions;
use crate::diag::{key_at, line_col};
use crate::fault::{check, SetupError};
use crate::link::protocol::{Calibration, LinkKey};
use crate::overlay::{overlay, OverlayError};
use crate::realtime::safety::SafetyLimits;
use core::fmt;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::string::String;

/// The link to the device.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkConfig {
    /// The device's UDP address, `IP:port`.
    pub address: String,
    /// Control period, µs, in `[10, 10^6]`. Default 1000.
    #[serde(default = "default_period_us")]
    pub period_us: u64,
    /// Wall clock: how long a read waits for the device's sensor frame, µs, in `[1,
    /// period_us]`. Default 800 (below the 1 ms period, so a lost frame costs one stale tick,
    /// not an overrun).
    #[serde(default = "default_read_timeout_us")]
    pub read_timeout_us: u64,
    /// The device watchdog's timeout the host asks for at the start of each session (a Config
    /// frame), µs, in `[1, 10^7]`; absent: the device keeps its own.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub watchdog_timeout_us: Option<u64>,
    /// The shared key of authenticated frames, 64 hexadecimal digits (or `key_file`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub key: Option<String>,
    /// A file holding the key (64 hexadecimal digits), relative to this file's directory.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub key_file: Option<String>,
}

fn default_period_us() -> u64 {
    1000
}

fn default_read_timeout_us() -> u64 {
    800
}

impl LinkConfig {
    /// Check every field.
    pub fn validate(&self) -> Result<(), DeviceConfigError> {
        if self.address.parse::<std::net::SocketAddr>().is_err() {
            return Err(DeviceConfigError::Address {
                value: self.address.clone(),
            });
        }
        check("link.period_us", self.period_us as f64, 10.0, 1e6)?;
        check(
            "link.read_timeout_us",
            self.read_timeout_us as f64,
            1.0,
            self.period_us as f64,
        )?;
        if let Some(w) = self.watchdog_timeout_us {
            check("link.watchdog_timeout_us", w as f64, 1.0, 1e7)?;
        }
        match (&self.key, &self.key_file) {
            (Some(_), Some(_)) => return Err(DeviceConfigError::KeySource),
            (Some(k), None) => {
                LinkKey::from_hex(k)?;
            }
            _ => {}
        }
        Ok(())
    }

    /// The link key: `key`, or the contents of `key_file` under `base`.
    pub fn link_key(&self, base: &Path) -> Result<Option<LinkKey>, DeviceConfigError> {
        match (&self.key, &self.key_file) {
            (Some(k), _) => Ok(Some(LinkKey::from_hex(k)?)),
            (None, Some(f)) => {
                let path = base.join(f);
                let text = std::fs::read_to_string(&path)
                    .map_err(|error| DeviceConfigError::Io { path, error })?;
                Ok(Some(LinkKey::from_hex(&text)?))
            }
            (None, None) => Ok(None),
        }
    }

    /// The control period, s.
    pub fn dt(&self) -> f64 {
        self.period_us as f64 * 1e-6
    }
}

/// The device configuration file, as written. [`DeviceConfig::resolve`] gives the
/// [`Device`] with every default filled in.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeviceConfig {
    /// Path of the actuator's TOML file, relative to this file's directory.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub actuator_file: Option<String>,
    /// The link.
    pub link: LinkConfig,
    /// The actuator, inline.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub actuator: Option<ActuatorConfig>,
    /// Encoder scales, zero offsets and current scales; `None`: nominal, uncalibrated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration: Option<Calibration>,
    /// Changes to the host-side safety limits ([`SafetyLimits::from_config`]); `None`: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub limits: Option<toml::Table>,
    /// Changes to the homing settings ([`HomingOptions::default`]); `None`: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub homing: Option<toml::Table>,
}

/// A device configuration with every default resolved and checked.
#[derive(Clone, Debug, PartialEq)]
pub struct Device {
    /// The actuator.
    pub actuator: ActuatorConfig,
    /// The calibration (nominal if the file has none).
    pub calibration: Calibration,
    /// Whether the file had a `[calibration]`.
    pub calibrated: bool,
    /// Safety limits.
    pub limits: SafetyLimits,
    /// Homing settings.
    pub homing: HomingOptions,
    /// The link.
    pub link: LinkConfig,
    /// The link key (`link.key` or `link.key_file`), if any.
    pub key: Option<LinkKey>,
}

/// Why a device configuration was rejected.
#[derive(Debug)]
pub enum DeviceConfigError {
    /// A file could not be read or written.
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        error: std::io::Error,
    },
    /// The TOML is malformed, or has an unknown, missing or mistyped field.
    Parse {
        /// The dotted key on that line (`calibration.zero_counts`), if there is one.
        key: Option<String>,
        /// Line of the problem (1-based; 0 if unknown).
        line: usize,
        /// Column (1-based; 0 if unknown).
        column: usize,
        /// The parser's message (it names the field).
        message: String,
    },
    /// A value is out of range (the error names the field).
    Invalid(SetupError),
    /// The actuator (inline `[actuator]` or `actuator_file`) is invalid.
    Actuator(ConfigFileError),
    /// Neither or both of `actuator_file` and `[actuator]` were given.
    ActuatorSource {
        /// Whether both were given (else neither).
        both: bool,
    },
    /// `link.address` is not an `IP:port` address.
    Address {
        /// The value given.
        value: String,
    },
    /// Both `link.key` and `link.key_file` were given.
    KeySource,
    /// A change in `[limits]` or `[homing]` does not apply (it names the field).
    Change(OverlayError),
}

impl From<OverlayError> for DeviceConfigError {
    fn from(e: OverlayError) -> Self {
        DeviceConfigError::Change(e)
    }
}

impl fmt::Display for DeviceConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DeviceConfigError::Io { path, error } => {
                write!(f, "cannot access {}: {error}", path.display())
            }
            DeviceConfigError::Parse {
                key,
                line,
                column,
                message,
            } => {
                write!(
                    f,
                    "invalid device configuration TOML at line {line}, column {column}"
                )?;
                if let Some(k) = key {
                    write!(f, " ({k})")?;
                }
                write!(f, ": {message}")
            }
            DeviceConfigError::Invalid(e) => write!(f, "invalid device configuration: {e}"),
            DeviceConfigError::Actuator(e) => write!(f, "invalid actuator configuration: {e}"),
            DeviceConfigError::ActuatorSource { both } => write!(
                f,
                "give exactly one of actuator_file and an [actuator] table ({})",
                if *both {
                    "both were given"
                } else {
                    "neither was given"
                }
            ),
            DeviceConfigError::Address { value } => write!(
                f,
                "link.address = {value:?} is not an IP:port address (such as \"127.0.0.1:5005\")"
            ),
            DeviceConfigError::KeySource => {
                write!(f, "give at most one of link.key and link.key_file")
            }
            DeviceConfigError::Change(e) => write!(f, "invalid device configuration: {e}"),
        }
    }
}

impl std::error::Error for DeviceConfigError {}

impl From<SetupError> for DeviceConfigError {
    fn from(e: SetupError) -> Self {
        DeviceConfigError::Invalid(e)
    }
}

impl DeviceConfig {
    /// Parse and check a TOML document (everything but the contents of `actuator_file`,
    /// which [`resolve`](Self::resolve) reads).
    pub fn from_toml_str(text: &str) -> Result<Self, DeviceConfigError> {
        let cfg: DeviceConfig = toml::from_str(text).map_err(|e| {
            let (line, column) = e.span().map_or((0, 0), |s| line_col(text, s.start));
            DeviceConfigError::Parse {
                key: e.span().and_then(|s| key_at(text, s.start)),
                line,
                column,
                message: e.message().into(),
            }
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Check the structure and every value present.
    pub fn validate(&self) -> Result<(), DeviceConfigError> {
        match (&self.actuator_file, &self.actuator) {
            (Some(_), Some(_)) => return Err(DeviceConfigError::ActuatorSource { both: true }),
            (None, None) => return Err(DeviceConfigError::ActuatorSource { both: false }),
            _ => {}
        }
        if let Some(a) = &self.actuator {
            a.validate()
                .map_err(|e| DeviceConfigError::Actuator(ConfigFileError::Invalid(e)))?;
        }
        self.link.validate()?;
        if let Some(c) = &self.calibration {
            c.validate()?;
        }
        // The changes name known fields of the right types, in range over the defaults of the
        // inline actuator (of the paper's prototype while an `actuator_file` is unread;
        // `resolve` checks them again over the file's actuator).
        if let Some(l) = &self.limits {
            let a = self
                .actuator
                .unwrap_or_else(ActuatorConfig::paper_prototype);
            let base = SafetyLimits::from_config(&a, self.link.dt())?;
            overlay(&base, l, "limits")?.validate()?;
        }
        if let Some(h) = &self.homing {
            overlay(&HomingOptions::default(), h, "homing")?.validate()?;
        }
        Ok(())
    }

    /// The document as TOML (round-trips exactly through [`from_toml_str`](Self::from_toml_str)).
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("a device config of plain values always serializes")
    }

    /// Fill in the defaults: read `actuator_file` relative to `base` (the file's directory),
    /// nominal calibration, limits from the actuator at `link.period_us`, default homing.
    pub fn resolve(&self, base: &Path) -> Result<Device, DeviceConfigError> {
        self.validate()?;
        let actuator = match (&self.actuator, &self.actuator_file) {
            (Some(a), _) => *a,
            (None, Some(file)) => {
                let path = base.join(file);
                let text = std::fs::read_to_string(&path)
                    .map_err(|error| DeviceConfigError::Io { path, error })?;
                ActuatorConfig::from_toml_str(&text).map_err(DeviceConfigError::Actuator)?
            }
            (None, None) => return Err(DeviceConfigError::ActuatorSource { both: false }),
        };
        let calibration = match self.calibration {
            Some(c) => c,
            None => Calibration::from_config(&actuator)?,
        };
        let defaults = SafetyLimits::from_config(&actuator, self.link.dt())?;
        let limits = match &self.limits {
            Some(l) => overlay(&defaults, l, "limits")?,
            None => defaults,
        };
        limits.validate()?;
        let homing = match &self.homing {
            Some(h) => overlay(&HomingOptions::default(), h, "homing")?,
            None => HomingOptions::default(),
        };
        homing.validate()?;
        Ok(Device {
            actuator,
            calibration,
            calibrated: self.calibration.is_some(),
            limits,
            homing,
            link: self.link.clone(),
            key: self.link.link_key(base)?,
        })
    }

    /// Read, check and resolve a device configuration file.
    pub fn load(path: &Path) -> Result<Device, DeviceConfigError> {
        let text = std::fs::read_to_string(path).map_err(|error| DeviceConfigError::Io {
            path: path.to_path_buf(),
            error,
        })?;
        let cfg = DeviceConfig::from_toml_str(&text)?;
        cfg.resolve(path.parent().unwrap_or(Path::new(".")))
    }

    /// Write the document to `path`.
    pub fn save(&self, path: &Path) -> Result<(), DeviceConfigError> {
        std::fs::write(path, self.to_toml_string()).map_err(|error| DeviceConfigError::Io {
            path: path.to_path_buf(),
            error,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::format;

    fn sample() -> DeviceConfig {
        let a = ActuatorConfig::paper_prototype();
        let mut cal = Calibration::from_config(&a).unwrap();
        cal.zero_counts = [12, -34, 5_678_901];
        DeviceConfig {
            actuator_file: None,
            link: LinkConfig {
                address: "127.0.0.1:5005".into(),
                period_us: 1000,
                read_timeout_us: 500,
                watchdog_timeout_us: Some(5000),
                key: None,
                key_file: None,
            },
            actuator: Some(a),
            calibration: Some(cal),
            limits: Some(toml::toml! { max_missed_reads = 5 max_deflection = 0.3 }),
            homing: Some(toml::toml! { current = 0.5 }),
        }
    }

    #[test]
    fn toml_round_trip_is_exact() {
        let c = sample();
        let text = c.to_toml_string();
        assert_eq!(DeviceConfig::from_toml_str(&text).unwrap(), c);
        let minimal = DeviceConfig {
            actuator_file: Some("actuator.toml".into()),
            actuator: None,
            calibration: None,
            limits: None,
            homing: None,
            ..c
        };
        let text = minimal.to_toml_string();
        assert_eq!(DeviceConfig::from_toml_str(&text).unwrap(), minimal);
    }

    #[test]
    fn errors_name_the_field() {
        let text = sample().to_toml_string();
        let cases = [
            (
                "read_timeout_us = 500",
                "read_timeout_us = 5000",
                "link.read_timeout_us = 5000",
            ),
            (
                "max_missed_reads = 5",
                "max_missed_reads = 0",
                "limits.max_missed_reads = 0",
            ),
            ("current = 0.5", "current = 5.0", "homing.current = 5"),
            (
                "address = \"127.0.0.1:5005\"",
                "address = \"nowhere\"",
                "link.address = \"nowhere\"",
            ),
            (
                "gear_ratio = 100.0",
                "gear_ratio = 0.0",
                "calibration.gear_ratio = 0",
            ),
            (
                "thickness = 0.0015",
                "thickness = -1.0",
                "leaf.thickness = -1",
            ),
            ("period_us = 1000", "perod_us = 1000", "perod_us"),
            (
                "zero_counts = [12, -34, 5678901]",
                "zero_counts = [12, -34]",
                "zero_counts",
            ),
        ];
        for (from, to, want) in cases {
            assert!(text.contains(from), "{from} not in\n{text}");
            let e = DeviceConfig::from_toml_str(&text.replacen(from, to, 1)).unwrap_err();
            let msg = format!("{e}");
            assert!(msg.contains(want), "{to}: {msg}");
        }
        let e = DeviceConfig::from_toml_str(&text.replacen("[link]", "[link\n", 1)).unwrap_err();
        assert!(
            matches!(
                e,
                DeviceConfigError::Parse {
                    line: 1,
                    column: 6,
                    ..
                }
            ),
            "{e}"
        );
        let both = format!("actuator_file = \"a.toml\"\n{text}");
        let e = DeviceConfig::from_toml_str(&both).unwrap_err();
        assert!(format!("{e}").contains("both were given"), "{e}");
    }

    #[test]
    fn resolve_reads_the_actuator_file_and_fills_defaults() {
        let dir = std::env::temp_dir().join(format!("vssea-device-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let a = ActuatorConfig::paper_prototype();
        a.to_toml_file(&dir.join("actuator.toml")).unwrap();
        let c = DeviceConfig {
            actuator_file: Some("actuator.toml".into()),
            actuator: None,
            calibration: None,
            limits: None,
            homing: None,
            ..sample()
        };
        c.save(&dir.join("device.toml")).unwrap();
        let d = DeviceConfig::load(&dir.join("device.toml")).unwrap();
        assert_eq!(d.actuator, a);
        assert!(!d.calibrated);
        assert_eq!(d.calibration, Calibration::from_config(&a).unwrap());
        assert_eq!(d.limits, SafetyLimits::from_config(&a, 1e-3).unwrap());
        // A partial [limits] overlays the defaults; max_consecutive_overruns is one of them.
        let partial = DeviceConfig::from_toml_str(&format!(
            "{}\n[limits]\nmax_missed_reads = 50\nmax_consecutive_overruns = 0\n",
            c.to_toml_string()
        ))
        .unwrap();
        let d = partial.resolve(&dir).unwrap();
        let want = SafetyLimits {
            max_missed_reads: 50,
            max_consecutive_overruns: 0,
            ..SafetyLimits::from_config(&a, 1e-3).unwrap()
        };
        assert_eq!(d.limits, want);
        let e = DeviceConfig::from_toml_str(&format!(
            "{}\n[limits]\nmax_speed = 1.0\n",
            c.to_toml_string()
        ))
        .unwrap_err();
        assert!(
            format!("{e}").contains("limits.max_speed: unknown field"),
            "{e}"
        );
        let missing = DeviceConfig {
            actuator_file: Some("nope.toml".into()),
            ..c
        };
        let e = missing.resolve(&dir).unwrap_err();
        assert!(format!("{e}").contains("nope.toml"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
