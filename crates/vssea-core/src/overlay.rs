//! Partial overrides over defaults (feature `std`): one way for every settings section (the
//! safety limits, the calibration, the homing options, a device file's partial `[limits]`) to
//! take "the defaults, with these fields changed", with errors that name `section.key`.
//!
//! The defaults are serialized to a TOML table, the changes replace the fields they name, and
//! the result is deserialized back: an unknown field, a wrong type or a missing value is an
//! [`OverlayError`]; the caller then checks the ranges (`validate`).

use serde::de::DeserializeOwned;
use serde::Serialize;
use std::format;
use std::string::{String, ToString};
use std::vec::Vec;

/// A change that cannot apply: `key` (`limits.max_deflection`) and why.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct OverlayError {
    /// The dotted field (`section.key`), or the section when the whole is wrong.
    pub key: String,
    /// What is wrong, with the allowed fields or the expected type.
    pub message: String,
}

impl core::fmt::Display for OverlayError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{}: {}", self.key, self.message)
    }
}

impl std::error::Error for OverlayError {}

/// `base` with the fields `changes` names replaced (see the module docs). `section` prefixes
/// the field names in errors.
pub fn overlay<T: Serialize + DeserializeOwned>(
    base: &T,
    changes: &toml::Table,
    section: &str,
) -> Result<T, OverlayError> {
    let whole = |message: String| OverlayError {
        key: section.to_string(),
        message,
    };
    let mut table = match toml::Value::try_from(base).map_err(|e| whole(e.to_string()))? {
        toml::Value::Table(t) => t,
        _ => return Err(whole("the defaults are not a table".into())),
    };
    for (key, value) in changes {
        if !table.contains_key(key) {
            let allowed: Vec<&str> = table.keys().map(String::as_str).collect();
            return Err(OverlayError {
                key: format!("{section}.{key}"),
                message: format!("unknown field; allowed: {}", allowed.join(", ")),
            });
        }
        // Each field alone first, so a wrong type names its field.
        let mut probe = table.clone();
        probe.insert(key.clone(), value.clone());
        if let Err(e) = T::deserialize(toml::Value::Table(probe)) {
            return Err(OverlayError {
                key: format!("{section}.{key}"),
                message: format!("{value} is not accepted: {}", e.message()),
            });
        }
        table.insert(key.clone(), value.clone());
    }
    T::deserialize(toml::Value::Table(table)).map_err(|e| whole(e.message().to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::realtime::safety::SafetyLimits;
    use crate::ActuatorConfig;

    fn table(text: &str) -> toml::Table {
        text.parse().unwrap()
    }

    #[test]
    fn changes_replace_only_the_fields_they_name() {
        let base = SafetyLimits::from_config(&ActuatorConfig::paper_prototype(), 1e-3).unwrap();
        let got = overlay(
            &base,
            &table("max_missed_reads = 50\nmax_deflection = 0.2"),
            "limits",
        )
        .unwrap();
        assert_eq!(got.max_missed_reads, 50);
        assert_eq!(got.max_deflection, 0.2);
        assert_eq!(
            SafetyLimits {
                max_missed_reads: base.max_missed_reads,
                max_deflection: base.max_deflection,
                ..got
            },
            base
        );
        assert_eq!(overlay(&base, &toml::Table::new(), "limits").unwrap(), base);
    }

    #[test]
    fn errors_name_the_field() {
        let base = SafetyLimits::from_config(&ActuatorConfig::paper_prototype(), 1e-3).unwrap();
        let e = overlay(&base, &table("max_speed = 1.0"), "limits").unwrap_err();
        assert_eq!(e.key, "limits.max_speed");
        assert!(
            e.message.contains("allowed: ") && e.message.contains("max_link_speed"),
            "{e}"
        );
        let e = overlay(&base, &table("max_deflection = \"big\""), "limits").unwrap_err();
        assert_eq!(e.key, "limits.max_deflection");
        assert!(
            e.to_string()
                .starts_with("limits.max_deflection: \"big\" is not accepted"),
            "{e}"
        );
    }
}
