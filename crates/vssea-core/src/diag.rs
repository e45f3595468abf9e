//! Where a configuration file is wrong (feature `std`): the one error style of the TOML
//! loaders ([`ActuatorConfig`](crate::ActuatorConfig), the bench's
//! [`DeviceConfig`](crate::link::device::DeviceConfig)). A [`TomlIssue`] names the dotted key
//! (`leaf.thickness`), the 1-based line and column, and what is wrong (the value and the
//! allowed range, the type expected, the parser's reason); a file's issues are reported
//! together.

use core::fmt;
use std::string::String;

/// One problem of a TOML document.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TomlIssue {
    /// The dotted key (`motor1.inertia`), if the problem has one.
    pub key: Option<String>,
    /// Line, 1-based (0 if unknown).
    pub line: usize,
    /// Column, 1-based, in characters (0 if unknown).
    pub column: usize,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for TomlIssue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "line {}, column {}", self.line, self.column)?;
        if let Some(k) = &self.key {
            write!(f, " ({k})")?;
        }
        write!(f, ": {}", self.message)
    }
}

impl TomlIssue {
    /// An issue at byte `offset` of `text`.
    pub fn at(text: &str, offset: usize, key: Option<String>, message: String) -> Self {
        let (line, column) = line_col(text, offset);
        TomlIssue {
            key,
            line,
            column,
            message,
        }
    }

    /// The issue of a `toml` parse or deserialization error: its span's line and column, the
    /// key defined on that line, the parser's message (first line: the rest repeats the source).
    pub fn from_toml(text: &str, e: &toml::de::Error) -> Self {
        let message = e.message().lines().next().unwrap_or("").trim().into();
        match e.span() {
            Some(s) => Self::at(text, s.start, key_at(text, s.start), message),
            None => TomlIssue {
                key: None,
                line: 0,
                column: 0,
                message,
            },
        }
    }
}

/// 1-based line and column (in characters) of byte `offset` in `text`.
pub fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let mut offset = offset.min(text.len());
    while !text.is_char_boundary(offset) {
        offset -= 1;
    }
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let column = before.chars().rev().take_while(|&c| c != '\n').count() + 1;
    (line, column)
}

/// The dotted key defined on the line of byte `offset`: the last `[table]` header above it
/// and the key before the line's `=`.
pub fn key_at(text: &str, offset: usize) -> Option<String> {
    let mut offset = offset.min(text.len());
    while !text.is_char_boundary(offset) {
        offset -= 1;
    }
    let start = text.get(..offset)?.rfind('\n').map_or(0, |i| i + 1);
    let line = text.get(start..)?.lines().next()?;
    let key = line.split_once('=')?.0.trim();
    if key.is_empty() || key.starts_with('[') {
        return None;
    }
    let table = text
        .get(..start)?
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| l.starts_with('[') && l.ends_with(']'))
        .map(|l| l.trim_matches(|c| c == '[' || c == ']').trim());
    Some(match table {
        Some(t) => std::format!("{t}.{key}"),
        None => key.into(),
    })
}

/// The text of a file as UTF-8, or the line and column of its first invalid byte.
pub fn utf8(bytes: &[u8]) -> Result<&str, (usize, usize)> {
    core::str::from_utf8(bytes).map_err(|e| {
        let good = &bytes[..e.valid_up_to()];
        // The valid prefix is UTF-8 by construction.
        let text = core::str::from_utf8(good).unwrap_or("");
        line_col(text, text.len())
    })
}
