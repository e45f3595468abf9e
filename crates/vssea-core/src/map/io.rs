//! The torque-map file format (version 1), documented in `docs/map-format.md`.
//!
//! ```text
//! offset  size  content
//! 0       8     magic b"VSSEAMAP"
//! 8       4     format version, u32 little endian (1)
//! 12      4     header length H, u32 little endian
//! 16      H     header: UTF-8 TOML (format, version, grid, channels, the full config)
//! 16+H    P     payload: f64 little endian: torque, axial_force and energy nodes
//!               (nx * nq * 4 each, index (i * nq + j) * 4 + d), then nx safe deflections
//! 16+H+P  4     CRC-32 (IEEE) of every byte before it, u32 little endian
//! ```

use crate::config::ActuatorConfig;
use crate::error::MapError;
use crate::map::{Grid, Node, TorqueMap};
use std::path::{Path, PathBuf};
use std::string::String;
use std::vec::Vec;

/// Magic bytes at the start of every map file.
pub const MAGIC: &[u8; 8] = b"VSSEAMAP";
/// The format version this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;
const CHANNELS: [&str; 3] = ["torque", "axial_force", "energy"];
/// The node layout of every channel, as the header states it (checked on reading).
const NODE_LAYOUT: &str = "[f, df/dx_r, df/dq, d2f/dx_r dq], SI units";

#[derive(serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct Header {
    format: String,
    version: u32,
    /// Node layout of every channel.
    node: String,
    channels: Vec<String>,
    grid: Grid,
    config: ActuatorConfig,
}

impl TorqueMap {
    /// The map as bytes in the documented format.
    pub fn to_bytes(&self) -> Vec<u8> {
        let header = Header {
            format: "vssea torque map".into(),
            version: FORMAT_VERSION,
            node: NODE_LAYOUT.into(),
            channels: CHANNELS.iter().map(|s| String::from(*s)).collect(),
            grid: self.grid,
            config: self.config,
        };
        let text = toml::to_string(&header).expect("header of plain values serializes");
        let n = self.grid.len();
        let mut out = Vec::with_capacity(20 + text.len() + 8 * (12 * n + self.grid.nx));
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        out.extend_from_slice(&(text.len() as u32).to_le_bytes());
        out.extend_from_slice(text.as_bytes());
        for channel in [&self.torque, &self.axial, &self.energy] {
            for node in channel.iter() {
                for v in node {
                    out.extend_from_slice(&v.to_le_bytes());
                }
            }
        }
        for v in &self.safe {
            out.extend_from_slice(&v.to_le_bytes());
        }
        let crc = crc32fast::hash(&out);
        out.extend_from_slice(&crc.to_le_bytes());
        out
    }

    /// Parse a map from bytes. With `expected`, the map must have been built from exactly that
    /// configuration (`MapError::ConfigMismatch` otherwise).
    pub fn from_bytes(bytes: &[u8], expected: Option<&ActuatorConfig>) -> Result<Self, MapError> {
        let len = bytes.len();
        if len < 16 {
            return Err(MapError::Truncated {
                at: len,
                expected: 16,
            });
        }
        if &bytes[..8] != MAGIC {
            return Err(MapError::BadMagic);
        }
        let version = u32::from_le_bytes(bytes[8..12].try_into().unwrap());
        if version != FORMAT_VERSION {
            return Err(MapError::Version {
                found: version,
                supported: FORMAT_VERSION,
            });
        }
        let h = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
        let crc_ok = || {
            len >= 4
                && crc32fast::hash(&bytes[..len - 4])
                    == u32::from_le_bytes(bytes[len - 4..].try_into().unwrap())
        };
        if len < 16 + h {
            return Err(MapError::Truncated {
                at: len,
                expected: 16 + h,
            });
        }
        let header: Header = match core::str::from_utf8(&bytes[16..16 + h])
            .ok()
            .and_then(|t| toml::from_str(t).ok())
        {
            Some(hd) => hd,
            None if !crc_ok() => return Err(checksum(bytes)),
            None => {
                return Err(MapError::Header {
                    what: "the header is not a valid TOML map header",
                })
            }
        };
        if header.format != "vssea torque map" || header.version != FORMAT_VERSION {
            return Err(MapError::Header {
                what: "format name or version in the header",
            });
        }
        if header.node != NODE_LAYOUT {
            return Err(MapError::Header {
                what: "node layout must be \"[f, df/dx_r, df/dq, d2f/dx_r dq], SI units\"",
            });
        }
        if header
            .channels
            .iter()
            .map(String::as_str)
            .ne(CHANNELS.iter().copied())
        {
            return Err(MapError::Header {
                what: "channels must be torque, axial_force, energy",
            });
        }
        let g = header.grid;
        let dims_ok = (4..=4096).contains(&g.nx) && (4..=4096).contains(&g.nq);
        let geom_ok =
            g.x_min.is_finite() && g.x_max > g.x_min && g.q_max.is_finite() && g.q_max > 0.0;
        if !(dims_ok && geom_ok) {
            return Err(MapError::Header {
                what: "grid dimensions",
            });
        }
        let n = g.len();
        let payload = 8 * (12 * n + g.nx);
        let expected_len = 16 + h + payload + 4;
        if len < expected_len {
            return Err(MapError::Truncated {
                at: len,
                expected: expected_len,
            });
        }
        if len > expected_len {
            return Err(MapError::Header {
                what: "trailing bytes after the checksum",
            });
        }
        if !crc_ok() {
            return Err(checksum(bytes));
        }
        header.config.validate().map_err(MapError::EmbeddedConfig)?;
        // A built map spans the configured roller travel exactly.
        let (x0, x1) = (header.config.rollers.min, header.config.rollers.max);
        if g.x_min != x0 || g.x_max != x1 || !(g.q_max < crate::map::Q_MAX_LIMIT) {
            return Err(MapError::Header {
                what: "the grid does not span the configuration's roller travel with q_max < 1.5",
            });
        }
        if let Some(cfg) = expected {
            if *cfg != header.config {
                return Err(MapError::ConfigMismatch);
            }
        }
        let mut at = 16 + h;
        let mut next = || {
            let v = f64::from_le_bytes(bytes[at..at + 8].try_into().unwrap());
            at += 8;
            v
        };
        let mut channel =
            || -> Vec<Node> { (0..n).map(|_| [next(), next(), next(), next()]).collect() };
        let (torque, axial, energy) = (channel(), channel(), channel());
        let safe: Vec<f64> = (0..g.nx).map(|_| next()).collect();
        let finite = |c: &[Node]| c.iter().flatten().all(|v| v.is_finite());
        if !(finite(&torque)
            && finite(&axial)
            && finite(&energy)
            && safe.iter().all(|v| v.is_finite()))
        {
            return Err(MapError::Header {
                what: "a table value is not finite",
            });
        }
        // Safe deflections are what `Vsam::safe_deflection` returns: within the hard stop.
        let safe_range = crate::error::Range::closed(0.0, header.config.vsam.deflection_limit);
        if let Some((index, &value)) = safe
            .iter()
            .enumerate()
            .find(|(_, v)| !safe_range.contains(**v))
        {
            return Err(MapError::TableValue {
                table: "safe_deflection",
                index,
                value,
                range: safe_range,
            });
        }
        Ok(TorqueMap::from_tables(
            header.config,
            g,
            torque,
            axial,
            energy,
            safe,
        ))
    }

    /// Write the map to `path` in the documented format.
    pub fn save(&self, path: &Path) -> Result<(), MapFileError> {
        std::fs::write(path, self.to_bytes()).map_err(|error| MapFileError::Io {
            path: path.to_path_buf(),
            error,
        })
    }

    /// Read a map from `path`; see [`TorqueMap::from_bytes`].
    pub fn load(path: &Path, expected: Option<&ActuatorConfig>) -> Result<Self, MapFileError> {
        let bytes = std::fs::read(path).map_err(|error| MapFileError::Io {
            path: path.to_path_buf(),
            error,
        })?;
        Self::from_bytes(&bytes, expected).map_err(|error| MapFileError::Invalid {
            path: path.to_path_buf(),
            error,
        })
    }
}

/// Reading or writing a map file failed: which file, and why.
#[derive(Debug)]
pub enum MapFileError {
    /// The file could not be read or written.
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        error: std::io::Error,
    },
    /// The file was read but is not a valid map (or not the expected one).
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        error: MapError,
    },
}

impl core::fmt::Display for MapFileError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            MapFileError::Io { path, error } => {
                write!(
                    f,
                    "cannot access torque map file {}: {error}",
                    path.display()
                )
            }
            MapFileError::Invalid { path, error } => write!(f, "{}: {error}", path.display()),
        }
    }
}

impl std::error::Error for MapFileError {}

fn checksum(bytes: &[u8]) -> MapError {
    let len = bytes.len();
    MapError::Checksum {
        stored: u32::from_le_bytes(bytes[len - 4..].try_into().unwrap()),
        computed: crc32fast::hash(&bytes[..len - 4]),
    }
}
