//! The wire protocol between the host (the run manager) and the device next to the drivers (a
//! microcontroller or DAQ bridge to the two current drivers and the three encoders), and the
//! calibration that turns its raw numbers into the loop's units.
//!
//! One frame per UDP datagram. [`encode`] and [`decode`] work on caller-provided byte slices:
//! no allocation, no `std`, no panic on any input; every rejection is a [`FrameError`] value.
//!
//! # Frame format, version 1
//!
//! Integers are little-endian; floats are IEEE 754 binary32, little-endian.
//!
//! | offset   | size | field          | meaning                                                |
//! |----------|------|----------------|--------------------------------------------------------|
//! | 0        | 2    | magic          | `0x56 0x53` (ASCII `"VS"`)                             |
//! | 2        | 1    | version        | [`VERSION`] (1)                                        |
//! | 3        | 1    | type           | [`MsgType`] code (bits 0-6: 1 sensors, 2 command, 3 watchdog reset, 4 step, 5 release, 6 config); bit 7: authenticated |
//! | 4        | 4    | sequence       | u32, per sender: +1 per frame sent, wraps at 2^32      |
//! | 8        | 8    | timestamp      | u64, µs on the sender's monotonic clock                |
//! | 16       | 2    | payload length | u16, bytes; must equal the type's length below         |
//! | 18       | n    | payload        | see below                                              |
//! | 18 + n   | 16   | MAC            | only if type bit 7 is set: see *Authentication*        |
//! | 18 + n + m | 4  | CRC-32         | IEEE 802.3 (as `zlib.crc32`) of every byte before it (`m` = 16 or 0) |
//!
//! **Sensors** (type 1, device -> host, n = 38): one sample, sent every device tick.
//!
//! | offset | size | field          | meaning                                                  |
//! |--------|------|----------------|----------------------------------------------------------|
//! | 0      | 8    | counts motor 1 | i64, motor-1 shaft encoder (before the gear), after x4   |
//! | 8      | 8    | counts link    | i64, link encoder                                        |
//! | 16     | 8    | counts motor 2 | i64, motor-2 shaft encoder                               |
//! | 24     | 4    | current 1      | f32, measured motor-1 current, A                         |
//! | 28     | 4    | current 2      | f32, measured motor-2 current, A                         |
//! | 32     | 4    | command seq    | u32, sequence of the last command applied (0: none yet)  |
//! | 36     | 2    | status         | u16, [`DeviceStatus`] bits                               |
//!
//! **Command** (type 2, host -> device, n = 10): current set-points for the next tick.
//!
//! | offset | size | field      | meaning                                                      |
//! |--------|------|------------|--------------------------------------------------------------|
//! | 0      | 4    | set-point 1| f32, motor-1 current, A                                      |
//! | 4      | 4    | set-point 2| f32, motor-2 current, A                                      |
//! | 8      | 2    | flags      | u16, [`CommandFlags`] bits (bit 0: enable the drivers)       |
//!
//! **Watchdog reset** (type 3, host -> device, n = 0): clears a latched watchdog trip; the
//! device applies set-points again from the next valid command. A separate message, not a
//! command flag, so that a host repeating stale commands cannot clear the latch.
//!
//! **Step** (type 4, both directions, n = 8): u64, a period index; the clock of a *stepped*
//! link (virtual time: a period ends only when both sides have done their part, so a run
//! over sockets gives the same bits under any load). Host -> device `Step(k)`: the host is
//! done with everything before period `k` (its command answering sample `k - 1` was sent):
//! run period `k`. Device -> host `Step(k)`: period `k`'s sample phase is over (its sensor
//! frame, if the link did not lose it, was sent before). Step frames are the clock, not
//! data: fault injection never touches them, and they carry the sender's next sequence number
//! without taking it (so a device's sensor frames stay numbered one per period). A device on
//! its own (wall) clock drops them.
//!
//! **Release** (type 5, host -> device, n = 0): the host ends its session (a stepped device
//! then waits, its virtual time still, for the next host).
//!
//! **Config** (type 6, both directions, n = 4): u32, the device watchdog's timeout, µs. Host ->
//! device: asks for it (taken only while the drivers are disabled, within `[1, 10^7]`); device
//! -> host: the timeout in force after the request (the host compares). Like Step and Release a
//! session-control frame: handled on receipt, never fault-injected.
//!
//! # Authentication
//!
//! With a shared 32-byte key ([`LinkKey`]) on both ends, every frame carries a MAC: type bit 7
//! set, and 16 bytes after the payload, the first 16 bytes of HMAC-SHA256(key, bytes `0 .. 18 +
//! n`) (header, sequence and payload). A receiver with a key takes only frames whose MAC checks
//! (compared in constant time); one without a key refuses authenticated frames (the two ends
//! must agree). Replay is refused by the sequence check; a sequence more than [`SEQ_WINDOW`]
//! ahead of the last taken is refused too, so no single frame, forged or damaged, can move a
//! host's numbering out of reach.
//!
//! Checks, in order (the first failure is the error): magic, version, length (truncated or
//! trailing bytes), CRC, type, payload length, values. Values must be finite and inside
//! `[-CURRENT_BOUND, CURRENT_BOUND]` A (a sanity bound of the format, not a driver limit;
//! the host checks its own limits), and reserved bits must be zero. A frame with an unknown
//! type but a valid CRC comes from a newer peer; one with a bad CRC was damaged in transit.
//!
//! # Calibration
//!
//! [`Calibration`] maps the raw counts and currents to the loop's [`Sensors`] units:
//! `angle = (counts - zero) * rad_per_count` per encoder (`2 pi / (ppr * quadrature)` from
//! `config.encoders`), the gear angle `q_g` is the motor-1 shaft angle divided by the gear
//! ratio `N`, and currents scale by `current_scale` (physical A per wire A).
//!
//! [`SensorDecoder`] does that for every frame and adds the velocity estimates, exactly as the
//! simulated sensors do. [`Watchdog`] is the device-side deadline on commands (default
//! [`DEFAULT_WATCHDOG_US`]).
//!
//! [`Sensors`]: crate::plant::sensors::Sensors

use crate::config::ActuatorConfig;
use crate::fault::{check, SetupError};
use core::f64::consts::TAU;
use core::fmt;

/// The first two bytes of every frame, ASCII `"VS"`.
pub const MAGIC: [u8; 2] = *b"VS";
/// The protocol version this module speaks.
pub const VERSION: u8 = 1;
/// Bytes before the payload: magic, version, type, sequence, timestamp, payload length.
pub const HEADER_LEN: usize = 18;
/// Bytes of the trailing CRC-32.
pub const CRC_LEN: usize = 4;
/// The shortest valid frame (an empty payload).
pub const MIN_FRAME_LEN: usize = HEADER_LEN + CRC_LEN;
/// The longest frame of this version (a sensor frame); a buffer this long fits any message.
pub const MAX_FRAME_LEN: usize = HEADER_LEN + SENSORS_LEN + MAC_LEN + CRC_LEN;
/// Bytes of a frame's MAC (authenticated frames only).
pub const MAC_LEN: usize = 16;
/// Type-byte bit that marks an authenticated frame.
pub const AUTH_FLAG: u8 = 0x80;
/// Largest forward jump of a sender's sequence number a receiver takes (1024 frames: a second
/// at 1 kHz). A frame further ahead is refused and counted: it cannot move the receiver's
/// numbering beyond the sender's real next frames.
pub const SEQ_WINDOW: u32 = 1024;
/// Largest magnitude of a current on the wire, A (measured or set-point).
pub const CURRENT_BOUND: f32 = 100.0;

const SENSORS_LEN: usize = 38;
const COMMAND_LEN: usize = 10;

/// The message types of version 1.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum MsgType {
    /// Device -> host: one sensor sample ([`SensorFrame`]).
    Sensors = 1,
    /// Host -> device: current set-points and enable ([`CommandFrame`]).
    Command = 2,
    /// Host -> device: clear a latched watchdog trip.
    ResetWatchdog = 3,
    /// Both directions: the period clock of a stepped link (a u64 period index).
    Step = 4,
    /// Host -> device: the host ends its session.
    Release = 5,
    /// Both directions: the device watchdog's timeout (asked for / in force), µs.
    Config = 6,
}

impl MsgType {
    /// The type with wire code `code`, if any.
    pub const fn from_code(code: u8) -> Option<MsgType> {
        match code {
            1 => Some(MsgType::Sensors),
            2 => Some(MsgType::Command),
            3 => Some(MsgType::ResetWatchdog),
            4 => Some(MsgType::Step),
            5 => Some(MsgType::Release),
            6 => Some(MsgType::Config),
            _ => None,
        }
    }

    /// Payload bytes of this type.
    pub const fn payload_len(self) -> usize {
        match self {
            MsgType::Sensors => SENSORS_LEN,
            MsgType::Command => COMMAND_LEN,
            MsgType::ResetWatchdog | MsgType::Release => 0,
            MsgType::Step => 8,
            MsgType::Config => 4,
        }
    }

    /// Whole frame bytes of this type, unauthenticated (add [`MAC_LEN`] for an authenticated one).
    pub const fn frame_len(self) -> usize {
        HEADER_LEN + self.payload_len() + CRC_LEN
    }

    /// Lower-case name, as in error messages.
    pub const fn name(self) -> &'static str {
        match self {
            MsgType::Sensors => "sensors",
            MsgType::Command => "command",
            MsgType::ResetWatchdog => "watchdog reset",
            MsgType::Step => "step",
            MsgType::Release => "release",
            MsgType::Config => "config",
        }
    }
}

macro_rules! bits {
    ($(#[$m:meta])* $name:ident { $( $(#[$d:meta])* $flag:ident = $bit:expr; )* }) => {
        $(#[$m])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Hash)]
        pub struct $name(pub u16);

        impl $name {
            /// No bit set.
            pub const NONE: $name = $name(0);
            $( $(#[$d])* pub const $flag: $name = $name(1 << $bit); )*
            /// Every bit this version defines; the others are reserved and must be zero.
            pub const ALL: $name = $name(0 $( | (1 << $bit) )*);

            /// Whether every bit of `other` is set in `self`.
            #[inline]
            pub const fn contains(self, other: $name) -> bool {
                self.0 & other.0 == other.0
            }

            /// `self` with the bits of `other` set (`on`) or cleared.
            #[inline]
            pub const fn with(self, other: $name, on: bool) -> $name {
                if on { $name(self.0 | other.0) } else { $name(self.0 & !other.0) }
            }

            /// The set reserved bits (zero in a valid frame).
            #[inline]
            pub const fn reserved(self) -> u16 {
                self.0 & !Self::ALL.0
            }
        }

        impl core::ops::BitOr for $name {
            type Output = $name;
            #[inline]
            fn bitor(self, rhs: $name) -> $name {
                $name(self.0 | rhs.0)
            }
        }
    };
}

bits! {
    /// Device status bits of a [`SensorFrame`].
    DeviceStatus {
        /// The drivers are enabled and the set-points are being applied.
        ENABLED = 0;
        /// The device watchdog tripped (no valid command within its timeout): both currents
        /// are zero until a [`Payload::ResetWatchdog`]. Latched.
        WATCHDOG_TRIPPED = 1;
        /// Driver 1 reports a fault or is not ready.
        DRIVER_FAULT_M1 = 2;
        /// Driver 2 reports a fault or is not ready.
        DRIVER_FAULT_M2 = 3;
        /// An encoder reports an error (signal loss, illegal quadrature transition).
        ENCODER_FAULT = 4;
        /// The device clamped a set-point to its own current limit.
        CURRENT_CLAMPED = 5;
        /// The hardware emergency stop is engaged.
        ESTOP = 6;
    }
}

bits! {
    /// Flags of a [`CommandFrame`].
    CommandFlags {
        /// Enable the drivers and apply the set-points; clear: zero current, drivers disabled.
        ENABLE = 0;
    }
}

/// One sensor sample from the device (device -> host).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct SensorFrame {
    /// Raw encoder counts `[motor 1 shaft, link, motor 2 shaft]` after quadrature decoding (the
    /// order of [`Sensors::counts`](crate::plant::sensors::Sensors::counts)).
    pub counts: [i64; 3],
    /// Measured currents `[motor 1, motor 2]`, wire A (see [`Calibration::current_scale`]).
    pub currents: [f32; 2],
    /// Sequence number of the last command the device applied (0 before the first).
    pub command_seq: u32,
    /// Device status.
    pub status: DeviceStatus,
}

/// Current set-points for the device (host -> device).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct CommandFrame {
    /// Set-points `[motor 1, motor 2]`, wire A.
    pub currents: [f32; 2],
    /// Flags (enable).
    pub flags: CommandFlags,
}

/// The payload of a frame, by type.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Payload {
    /// A sensor sample (type 1).
    Sensors(SensorFrame),
    /// A command (type 2).
    Command(CommandFrame),
    /// Clear the latched watchdog trip (type 3).
    ResetWatchdog,
    /// The stepped link's clock: a period index (type 4).
    Step(u64),
    /// The host ends its session (type 5).
    Release,
    /// The device watchdog's timeout, µs (type 6).
    Config {
        /// Watchdog timeout, µs.
        watchdog_timeout_us: u32,
    },
}

impl Payload {
    /// The message type of this payload.
    pub const fn kind(&self) -> MsgType {
        match self {
            Payload::Sensors(_) => MsgType::Sensors,
            Payload::Command(_) => MsgType::Command,
            Payload::ResetWatchdog => MsgType::ResetWatchdog,
            Payload::Step(_) => MsgType::Step,
            Payload::Release => MsgType::Release,
            Payload::Config { .. } => MsgType::Config,
        }
    }

    /// Check the values as [`decode`] does: finite currents within [`CURRENT_BOUND`], no
    /// reserved bit.
    pub fn validate(&self) -> Result<(), FrameError> {
        match self {
            Payload::Sensors(s) => {
                check_current("sensors.current_m1", s.currents[0])?;
                check_current("sensors.current_m2", s.currents[1])?;
                check_bits("sensors.status", s.status.reserved())
            }
            Payload::Command(c) => {
                check_current("command.current_m1", c.currents[0])?;
                check_current("command.current_m2", c.currents[1])?;
                check_bits("command.flags", c.flags.reserved())
            }
            Payload::ResetWatchdog | Payload::Step(_) | Payload::Release => Ok(()),
            Payload::Config {
                watchdog_timeout_us,
            } => {
                if (1..=10_000_000).contains(watchdog_timeout_us) {
                    Ok(())
                } else {
                    Err(FrameError::OutOfRange {
                        field: "config.watchdog_timeout_us",
                        value: *watchdog_timeout_us as f32,
                        min: 1.0,
                        max: 1e7,
                    })
                }
            }
        }
    }
}

/// One frame: header fields and payload.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Message {
    /// Sender's sequence number.
    pub seq: u32,
    /// Sender's monotonic clock, µs.
    pub timestamp_us: u64,
    /// The payload.
    pub payload: Payload,
}

/// Why a frame could not be encoded or decoded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FrameError {
    /// [`encode`]: the output buffer holds `len` bytes, the frame needs `needed`.
    BufferTooSmall {
        /// Bytes available.
        len: usize,
        /// Bytes needed.
        needed: usize,
    },
    /// The first two bytes are not [`MAGIC`].
    BadMagic {
        /// The bytes found.
        found: [u8; 2],
    },
    /// The version byte is not [`VERSION`].
    UnsupportedVersion {
        /// The version found.
        found: u8,
    },
    /// The datagram ends early: `got` bytes, the frame needs `needed`.
    Truncated {
        /// Bytes received.
        got: usize,
        /// Bytes the frame needs (its header's payload length, or the minimum).
        needed: usize,
    },
    /// The datagram is longer than the frame its header describes.
    TrailingBytes {
        /// Bytes received.
        got: usize,
        /// Bytes of the frame.
        frame: usize,
    },
    /// The CRC-32 stored in the frame is not the one of its bytes.
    BadCrc {
        /// CRC in the frame.
        stored: u32,
        /// CRC computed from the bytes.
        computed: u32,
    },
    /// The type byte names no message of this version.
    UnknownType {
        /// The type code found.
        found: u8,
    },
    /// The payload length does not match the message type.
    PayloadLength {
        /// The message type.
        kind: MsgType,
        /// Payload bytes in the frame.
        got: usize,
        /// Payload bytes of that type.
        expected: usize,
    },
    /// A float field is NaN or infinite.
    NotFinite {
        /// Field name (`command.current_m1`, ...).
        field: &'static str,
        /// The value.
        value: f32,
    },
    /// A value is outside its range.
    OutOfRange {
        /// Field name.
        field: &'static str,
        /// The value.
        value: f32,
        /// Smallest accepted value.
        min: f32,
        /// Largest accepted value.
        max: f32,
    },
    /// Reserved bits of a bit field are set.
    ReservedBits {
        /// Field name.
        field: &'static str,
        /// The reserved bits that are set.
        bits: u16,
    },
    /// This receiver has a key: the frame carries no MAC.
    Unauthenticated,
    /// The frame's MAC is not the key's (forged, or another key).
    BadMac,
    /// The frame carries a MAC, this receiver has no key.
    UnexpectedMac,
}

impl fmt::Display for FrameError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            FrameError::BufferTooSmall { len, needed } => {
                write!(f, "output buffer holds {len} bytes, the frame needs {needed}")
            }
            FrameError::BadMagic { found } => write!(
                f,
                "not a vssea frame: magic bytes {:#04x} {:#04x}, expected {:#04x} {:#04x} (\"VS\")",
                found[0], found[1], MAGIC[0], MAGIC[1]
            ),
            FrameError::UnsupportedVersion { found } => write!(
                f,
                "unsupported protocol version {found} (this side speaks version {VERSION})"
            ),
            FrameError::Truncated { got, needed } => {
                write!(f, "truncated frame: got {got} bytes, needed {needed}")
            }
            FrameError::TrailingBytes { got, frame } => write!(
                f,
                "datagram of {got} bytes holds a {frame}-byte frame and {} trailing bytes",
                got - frame.min(got)
            ),
            FrameError::BadCrc { stored, computed } => write!(
                f,
                "bad CRC: frame says {stored:#010x}, its bytes give {computed:#010x} (damaged in transit)"
            ),
            FrameError::UnknownType { found } => {
                write!(f, "unknown message type {found} for protocol version {VERSION}")
            }
            FrameError::PayloadLength {
                kind,
                got,
                expected,
            } => write!(
                f,
                "{} payload of {got} bytes, expected {expected}",
                kind.name()
            ),
            FrameError::NotFinite { field, value } => {
                write!(f, "{field} = {value} is not a finite number")
            }
            FrameError::OutOfRange {
                field,
                value,
                min,
                max,
            } => write!(
                f,
                "{field} = {value} is outside the allowed range [{min}, {max}]"
            ),
            FrameError::ReservedBits { field, bits } => {
                write!(f, "{field} has reserved bits {bits:#06x} set")
            }
            FrameError::Unauthenticated => write!(
                f,
                "unauthenticated frame: this end has a link key, the frame carries no MAC"
            ),
            FrameError::BadMac => write!(
                f,
                "bad MAC: the frame was not made with this end's link key (forged, or another key)"
            ),
            FrameError::UnexpectedMac => write!(
                f,
                "authenticated frame, but this end has no link key (configure the same key on both ends)"
            ),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for FrameError {}

fn check_current(field: &'static str, value: f32) -> Result<(), FrameError> {
    if !value.is_finite() {
        Err(FrameError::NotFinite { field, value })
    } else if !(-CURRENT_BOUND..=CURRENT_BOUND).contains(&value) {
        Err(FrameError::OutOfRange {
            field,
            value,
            min: -CURRENT_BOUND,
            max: CURRENT_BOUND,
        })
    } else {
        Ok(())
    }
}

fn check_bits(field: &'static str, bits: u16) -> Result<(), FrameError> {
    if bits == 0 {
        Ok(())
    } else {
        Err(FrameError::ReservedBits { field, bits })
    }
}

/// Little-endian cursors over a slice whose length the caller has checked.
struct Writer<'a> {
    buf: &'a mut [u8],
    pos: usize,
}

impl Writer<'_> {
    fn put(&mut self, bytes: &[u8]) {
        self.buf[self.pos..self.pos + bytes.len()].copy_from_slice(bytes);
        self.pos += bytes.len();
    }
}

struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0u8; N];
        out.copy_from_slice(&self.buf[self.pos..self.pos + N]);
        self.pos += N;
        out
    }
    fn i64(&mut self) -> i64 {
        i64::from_le_bytes(self.take())
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    fn u16(&mut self) -> u16 {
        u16::from_le_bytes(self.take())
    }
    fn f32(&mut self) -> f32 {
        f32::from_le_bytes(self.take())
    }
}

/// A shared link key: 32 bytes (see the module docs, *Authentication*).
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct LinkKey(pub [u8; 32]);

impl core::fmt::Debug for LinkKey {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        // Never print a secret.
        write!(f, "LinkKey(..)")
    }
}

impl LinkKey {
    /// A key from 64 hexadecimal digits.
    pub fn from_hex(text: &str) -> Result<LinkKey, SetupError> {
        let t = text.trim().as_bytes();
        if t.len() != 64 {
            return Err(SetupError::OutOfRange {
                name: "link.key (hex digits)",
                value: t.len() as f64,
                min: 64.0,
                max: 64.0,
            });
        }
        let digit = |c: u8| -> Option<u8> {
            match c {
                b'0'..=b'9' => Some(c - b'0'),
                b'a'..=b'f' => Some(c - b'a' + 10),
                b'A'..=b'F' => Some(c - b'A' + 10),
                _ => None,
            }
        };
        let mut k = [0u8; 32];
        for (i, b) in k.iter_mut().enumerate() {
            match (digit(t[2 * i]), digit(t[2 * i + 1])) {
                (Some(h), Some(l)) => *b = h << 4 | l,
                _ => {
                    return Err(SetupError::OutOfRange {
                        name: "link.key (a hexadecimal digit at this index)",
                        value: (2 * i) as f64,
                        min: 0.0,
                        max: 63.0,
                    })
                }
            }
        }
        Ok(LinkKey(k))
    }

    fn mac(&self, bytes: &[u8]) -> hmac::Hmac<sha2::Sha256> {
        use hmac::Mac;
        let mut m = <hmac::Hmac<sha2::Sha256> as Mac>::new_from_slice(&self.0)
            .expect("HMAC takes a key of any length");
        m.update(bytes);
        m
    }
}

/// Write `msg` as one frame at the start of `out`; returns the frame's length in bytes
/// ([`MsgType::frame_len`]). The payload is checked first ([`Payload::validate`]), so whatever
/// encodes also decodes, to an equal message.
pub fn encode(msg: &Message, out: &mut [u8]) -> Result<usize, FrameError> {
    encode_with(msg, None, out)
}

/// [`encode`], authenticated with `key` when one is given (see the module docs).
pub fn encode_with(
    msg: &Message,
    key: Option<&LinkKey>,
    out: &mut [u8],
) -> Result<usize, FrameError> {
    msg.payload.validate()?;
    let kind = msg.payload.kind();
    let n = kind.payload_len();
    let mac_len = if key.is_some() { MAC_LEN } else { 0 };
    let total = kind.frame_len() + mac_len;
    if out.len() < total {
        return Err(FrameError::BufferTooSmall {
            len: out.len(),
            needed: total,
        });
    }
    let mut w = Writer {
        buf: &mut out[..total],
        pos: 0,
    };
    w.put(&MAGIC);
    let code = kind as u8 | if key.is_some() { AUTH_FLAG } else { 0 };
    w.put(&[VERSION, code]);
    w.put(&msg.seq.to_le_bytes());
    w.put(&msg.timestamp_us.to_le_bytes());
    w.put(&(n as u16).to_le_bytes());
    match msg.payload {
        Payload::Sensors(s) => {
            for c in s.counts {
                w.put(&c.to_le_bytes());
            }
            for i in s.currents {
                w.put(&i.to_le_bytes());
            }
            w.put(&s.command_seq.to_le_bytes());
            w.put(&s.status.0.to_le_bytes());
        }
        Payload::Command(c) => {
            for i in c.currents {
                w.put(&i.to_le_bytes());
            }
            w.put(&c.flags.0.to_le_bytes());
        }
        Payload::Step(k) => w.put(&k.to_le_bytes()),
        Payload::Config {
            watchdog_timeout_us,
        } => w.put(&watchdog_timeout_us.to_le_bytes()),
        Payload::ResetWatchdog | Payload::Release => {}
    }
    if let Some(k) = key {
        use hmac::Mac;
        let tag = k.mac(&w.buf[..HEADER_LEN + n]).finalize().into_bytes();
        w.put(&tag[..MAC_LEN]);
    }
    let crc = crc32fast::hash(&w.buf[..HEADER_LEN + n + mac_len]);
    w.put(&crc.to_le_bytes());
    debug_assert_eq!(w.pos, total);
    Ok(total)
}

/// Read one frame: `buf` must be exactly one frame (one UDP datagram). Checks in the order
/// of the module documentation and returns the first failure. Refuses authenticated frames
/// (this end has no key); see [`decode_with`].
pub fn decode(buf: &[u8]) -> Result<Message, FrameError> {
    decode_with(buf, None)
}

/// [`decode`] with this end's link key: with a key, only frames whose MAC checks are taken;
/// without one, authenticated frames are refused.
pub fn decode_with(buf: &[u8], key: Option<&LinkKey>) -> Result<Message, FrameError> {
    let got = buf.len();
    if got >= 2 && buf[..2] != MAGIC {
        return Err(FrameError::BadMagic {
            found: [buf[0], buf[1]],
        });
    }
    if got >= 3 && buf[2] != VERSION {
        return Err(FrameError::UnsupportedVersion { found: buf[2] });
    }
    if got < MIN_FRAME_LEN {
        return Err(FrameError::Truncated {
            got,
            needed: MIN_FRAME_LEN,
        });
    }
    let authenticated = buf[3] & AUTH_FLAG != 0;
    let mac_len = if authenticated { MAC_LEN } else { 0 };
    let mut r = Reader { buf, pos: 4 };
    let seq = r.u32();
    let timestamp_us = u64::from_le_bytes(r.take());
    let n = usize::from(r.u16());
    let frame = HEADER_LEN + n + mac_len + CRC_LEN;
    if got < frame {
        return Err(FrameError::Truncated { got, needed: frame });
    }
    if got > frame {
        return Err(FrameError::TrailingBytes { got, frame });
    }
    let stored = u32::from_le_bytes([
        buf[frame - 4],
        buf[frame - 3],
        buf[frame - 2],
        buf[frame - 1],
    ]);
    let computed = crc32fast::hash(&buf[..HEADER_LEN + n + mac_len]);
    if stored != computed {
        return Err(FrameError::BadCrc { stored, computed });
    }
    let code = buf[3] & !AUTH_FLAG;
    let kind = MsgType::from_code(code).ok_or(FrameError::UnknownType { found: code })?;
    match (key, authenticated) {
        (Some(_), false) => return Err(FrameError::Unauthenticated),
        (None, true) => return Err(FrameError::UnexpectedMac),
        (Some(k), true) => {
            use hmac::Mac;
            k.mac(&buf[..HEADER_LEN + n])
                .verify_truncated_left(&buf[HEADER_LEN + n..HEADER_LEN + n + MAC_LEN])
                .map_err(|_| FrameError::BadMac)?;
        }
        (None, false) => {}
    }
    if n != kind.payload_len() {
        return Err(FrameError::PayloadLength {
            kind,
            got: n,
            expected: kind.payload_len(),
        });
    }
    let payload = match kind {
        MsgType::Sensors => Payload::Sensors(SensorFrame {
            counts: [r.i64(), r.i64(), r.i64()],
            currents: [r.f32(), r.f32()],
            command_seq: r.u32(),
            status: DeviceStatus(r.u16()),
        }),
        MsgType::Command => Payload::Command(CommandFrame {
            currents: [r.f32(), r.f32()],
            flags: CommandFlags(r.u16()),
        }),
        MsgType::ResetWatchdog => Payload::ResetWatchdog,
        MsgType::Step => Payload::Step(u64::from_le_bytes(r.take())),
        MsgType::Release => Payload::Release,
        MsgType::Config => Payload::Config {
            watchdog_timeout_us: r.u32(),
        },
    };
    payload.validate()?;
    Ok(Message {
        seq,
        timestamp_us,
        payload,
    })
}

/// Raw device numbers -> loop units: encoder scales, zero offsets, current scale.
///
/// `q_g = (counts[0] - zero_counts[0]) * rad_per_count[0] / gear_ratio`,
/// `q_l = (counts[1] - zero_counts[1]) * rad_per_count[1]`,
/// `q_m2 = (counts[2] - zero_counts[2]) * rad_per_count[2]`; with zero offsets this is
/// bit-for-bit the arithmetic of [`SensorModel`](crate::plant::sensors::SensorModel), so a device
/// that counts like the simulation reads like it. Differences of counts wrap (an `i64`
/// overflow is a broken reading, caught by the host's plausibility checks, not a panic).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct Calibration {
    /// Shaft angle per count `[motor 1 shaft, link, motor 2 shaft]`, rad; negative reverses
    /// an encoder's direction. From the config: `2 pi / (ppr * quadrature)`.
    pub rad_per_count: [f64; 3],
    /// Motor-1 gear ratio `N` (`q_g = q_m1 / N`), from `config.gear.ratio`.
    pub gear_ratio: f64,
    /// Counts read at zero angle `[motor 1, link, motor 2]` (set by homing).
    pub zero_counts: [i64; 3],
    /// Physical A per wire A `[motor 1, motor 2]` (1 when the device reports true amperes).
    pub current_scale: [f64; 2],
}

impl Calibration {
    /// Nominal calibration of `config`: encoder scales from `config.encoders`, gear ratio, no
    /// zero offsets, unit current scale.
    pub fn from_config(config: &ActuatorConfig) -> Result<Self, SetupError> {
        config.validate()?;
        let e = &config.encoders;
        let rpc = |ppr: u32| 1.0 / ((ppr as f64 * e.quadrature as f64) / TAU);
        let cal = Calibration {
            rad_per_count: [rpc(e.motor1_ppr), rpc(e.link_ppr), rpc(e.motor2_ppr)],
            gear_ratio: config.gear.ratio,
            zero_counts: [0; 3],
            current_scale: [1.0; 2],
        };
        cal.validate()?;
        Ok(cal)
    }

    /// Check every field: finite non-zero scales with magnitudes in `[1e-12, 1]` rad per
    /// count and `[1e-3, 1e3]` for the current scales, gear ratio in `[1, 1e5]`.
    pub fn validate(&self) -> Result<(), SetupError> {
        const RPC: [&str; 3] = [
            "calibration.rad_per_count[0]",
            "calibration.rad_per_count[1]",
            "calibration.rad_per_count[2]",
        ];
        const CUR: [&str; 2] = [
            "calibration.current_scale[0]",
            "calibration.current_scale[1]",
        ];
        for (name, v) in RPC.iter().zip(self.rad_per_count) {
            check(name, v.abs(), 1e-12, 1.0).map_err(|_| SetupError::OutOfRange {
                name,
                value: v,
                min: 1e-12,
                max: 1.0,
            })?;
        }
        for (name, v) in CUR.iter().zip(self.current_scale) {
            check(name, v.abs(), 1e-3, 1e3).map_err(|_| SetupError::OutOfRange {
                name,
                value: v,
                min: 1e-3,
                max: 1e3,
            })?;
        }
        check("calibration.gear_ratio", self.gear_ratio, 1.0, 1e5)?;
        Ok(())
    }

    /// Angles `[q_g, q_l, q_m2]`, rad, of raw counts `[motor 1, link, motor 2]`.
    #[inline]
    pub fn angles(&self, counts: [i64; 3]) -> [f64; 3] {
        let shaft =
            |c: usize| counts[c].wrapping_sub(self.zero_counts[c]) as f64 * self.rad_per_count[c];
        [shaft(0) * (1.0 / self.gear_ratio), shaft(1), shaft(2)]
    }

    /// Take the present counts as the zero of every encoder.
    pub fn set_zero(&mut self, counts: [i64; 3]) {
        self.zero_counts = counts;
    }

    /// Measured wire currents -> A.
    #[inline]
    pub fn currents_from_wire(&self, wire: [f32; 2]) -> [f64; 2] {
        [
            f64::from(wire[0]) * self.current_scale[0],
            f64::from(wire[1]) * self.current_scale[1],
        ]
    }

    /// Current set-points in A -> wire A (rounded to f32; the caller bounds them first).
    #[inline]
    pub fn currents_to_wire(&self, amps: [f64; 2]) -> [f32; 2] {
        [
            (amps[0] / self.current_scale[0]) as f32,
            (amps[1] / self.current_scale[1]) as f32,
        ]
    }
}

/// The device-side watchdog: while the drivers are enabled, a valid command must arrive
/// within `timeout_us`, or both currents go to zero and stay there, latched, until a
/// [`Payload::ResetWatchdog`]. A command that disables the drivers disarms it (zero current
/// needs no supervision). Times are the device clock, µs. No allocation, no `std`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Watchdog {
    timeout_us: u64,
    /// Time of the last valid enabling command, while armed.
    armed_at: Option<u64>,
    tripped: bool,
    /// `(last enabling command, detection)` of the latched trip, µs.
    trip: Option<(u64, u64)>,
}

/// The default device watchdog timeout, µs (5 ms: five control periods).
pub const DEFAULT_WATCHDOG_US: u64 = 5_000;

impl Watchdog {
    /// A disarmed, untripped watchdog; `timeout_us` in `[1, 10^7]` µs.
    pub fn new(timeout_us: u64) -> Result<Self, SetupError> {
        check("watchdog.timeout_us", timeout_us as f64, 1.0, 1e7)?;
        Ok(Watchdog {
            timeout_us,
            armed_at: None,
            tripped: false,
            trip: None,
        })
    }

    /// The timeout, µs.
    pub fn timeout_us(&self) -> u64 {
        self.timeout_us
    }

    /// Change the timeout (`[1, 10^7]` µs) while disarmed; a latched trip stays latched.
    /// `false` (nothing changed) while armed (the drivers are enabled) or out of range.
    pub fn set_timeout_us(&mut self, timeout_us: u64) -> bool {
        if self.armed_at.is_some() || !(1..=10_000_000).contains(&timeout_us) {
            return false;
        }
        self.timeout_us = timeout_us;
        true
    }

    /// A valid command arrived at `now_us`; `enable` is its enable flag. Returns whether its
    /// set-points may be applied (false while tripped).
    pub fn command(&mut self, now_us: u64, enable: bool) -> bool {
        self.poll(now_us);
        if self.tripped {
            return false;
        }
        self.armed_at = if enable { Some(now_us) } else { None };
        true
    }

    /// A watchdog reset arrived: clear the latch and disarm (the next enabling command arms).
    pub fn reset(&mut self) {
        self.tripped = false;
        self.armed_at = None;
        self.trip = None;
    }

    /// Check the deadline at `now_us`; returns whether the watchdog is tripped.
    pub fn poll(&mut self, now_us: u64) -> bool {
        if let Some(t) = self.armed_at {
            if now_us.saturating_sub(t) > self.timeout_us {
                self.tripped = true;
                self.armed_at = None;
                self.trip = Some((t, now_us));
            }
        }
        self.tripped
    }

    /// Whether the watchdog is tripped (latched).
    pub fn tripped(&self) -> bool {
        self.tripped
    }

    /// While tripped: `(time of the last valid enabling command, time the trip was
    /// detected)`, µs. The detection comes at the first `poll` after the deadline.
    pub fn trip(&self) -> Option<(u64, u64)> {
        self.trip
    }
}

/// Host side: raw sensor frames -> the loop's [`Sensors`](crate::plant::sensors::Sensors), with the
/// velocity estimator of [`SensorModel`](crate::plant::sensors::SensorModel) (backward difference
/// over the nominal period `dt`, first-order low-pass at `velocity_cutoff` Hz; the first
/// sample reads speed 0). Fed the counts the simulation's sensors produce, it returns their
/// `Sensors` bit for bit, except the currents, which crossed the wire as f32.
///
/// A gap of `n > 1` ticks between two samples (skipped deadlines, stale or superseded
/// readings) is `n` periods of motion: the estimator is fed the `n` per-period steps of a
/// constant speed over the gap (a gap longer than [`MAX_GAP_STEPS`] restarts the estimator
/// and feeds that many; the last step ends exactly at the new angle), so the speed reads the counts' change over `n dt`, not over one `dt`, and the
/// low-pass advances `n` periods. One tick apart, the bits are the same as without gaps.
#[derive(Clone, Copy, Debug)]
pub struct SensorDecoder {
    cal: Calibration,
    eta: f64,
    velocity: crate::plant::sensors::VelocityEstimator,
    /// Tick and shaft angles of the last sample.
    last: Option<(u64, [f64; 3])>,
}

/// The most per-period steps [`SensorDecoder::sample`] feeds its estimator over a gap; after a
/// longer gap the estimator restarts and gets this many steps of the gap's mean speed (its
/// low-pass, gain 0.27 per step at 50 Hz and 1 kHz, settles to 1e-8 in them).
pub const MAX_GAP_STEPS: u64 = 64;

impl SensorDecoder {
    /// Set up for `config` (roller lead `eta`), a checked calibration, the velocity low-pass
    /// cut-off (Hz, `> 0`, infinite for the raw difference) and the control period `dt` (s).
    pub fn new(
        config: &ActuatorConfig,
        cal: &Calibration,
        velocity_cutoff: f64,
        dt: f64,
    ) -> Result<Self, SetupError> {
        config.validate()?;
        cal.validate()?;
        Ok(SensorDecoder {
            cal: *cal,
            eta: config.eta(),
            velocity: crate::plant::sensors::VelocityEstimator::new(velocity_cutoff, dt)?,
            last: None,
        })
    }

    /// The calibration in use.
    pub fn calibration(&self) -> &Calibration {
        &self.cal
    }

    /// Forget the velocity history (the next sample reads speed 0).
    pub fn reset(&mut self) {
        self.velocity.reset();
        self.last = None;
    }

    /// Decode one frame as the sample of control tick `tick`.
    #[inline]
    pub fn sample(&mut self, tick: u64, frame: &SensorFrame) -> crate::plant::sensors::Sensors {
        let shaft = [
            frame.counts[0].wrapping_sub(self.cal.zero_counts[0]) as f64
                * self.cal.rad_per_count[0],
            frame.counts[1].wrapping_sub(self.cal.zero_counts[1]) as f64
                * self.cal.rad_per_count[1],
            frame.counts[2].wrapping_sub(self.cal.zero_counts[2]) as f64
                * self.cal.rad_per_count[2],
        ];
        let gap = self.last.map_or(1, |(t, _)| tick.saturating_sub(t).max(1));
        let vel = match self.last {
            Some((_, prev)) if gap > 1 => {
                // `gap` periods at the constant speed that covers the change: the estimator
                // sees the per-period steps (a longer gap: restarted, then MAX_GAP_STEPS of
                // them), the last one ending exactly at the new angle.
                let d = [shaft[0] - prev[0], shaft[1] - prev[1], shaft[2] - prev[2]];
                let at = |back: u64| {
                    let f = back as f64 / gap as f64;
                    [
                        shaft[0] - d[0] * f,
                        shaft[1] - d[1] * f,
                        shaft[2] - d[2] * f,
                    ]
                };
                let steps = if gap > MAX_GAP_STEPS {
                    self.velocity.reset();
                    self.velocity.update(at(MAX_GAP_STEPS));
                    MAX_GAP_STEPS
                } else {
                    gap
                };
                for back in (1..steps).rev() {
                    self.velocity.update(at(back));
                }
                self.velocity.update(shaft)
            }
            _ => self.velocity.update(shaft),
        };
        self.last = Some((tick, shaft));
        let i = self.cal.currents_from_wire(frame.currents);
        crate::plant::sensors::Sensors::from_shafts(
            tick,
            frame.counts,
            shaft,
            vel,
            1.0 / self.cal.gear_ratio,
            self.eta,
            i,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_is_zlib_crc32() {
        // The check value of CRC-32/ISO-HDLC, what Python's zlib.crc32(b"123456789") gives.
        assert_eq!(crc32fast::hash(b"123456789"), 0xCBF4_3926);
    }

    #[test]
    fn authenticated_frames_check_their_mac_and_the_key_must_agree() {
        let k = LinkKey::from_hex(&"0f".repeat(32)).unwrap();
        let msg = Message {
            seq: 9,
            timestamp_us: 77,
            payload: Payload::Command(CommandFrame {
                currents: [0.5, -0.25],
                flags: CommandFlags::ENABLE,
            }),
        };
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = encode_with(&msg, Some(&k), &mut buf).unwrap();
        assert_eq!(n, MsgType::Command.frame_len() + MAC_LEN);
        assert_eq!(decode_with(&buf[..n], Some(&k)), Ok(msg));
        assert_eq!(decode(&buf[..n]), Err(FrameError::UnexpectedMac));
        let other = LinkKey([1; 32]);
        assert_eq!(
            decode_with(&buf[..n], Some(&other)),
            Err(FrameError::BadMac)
        );
        // A changed payload byte with a recomputed CRC: the MAC still catches it.
        let mut forged = buf;
        forged[HEADER_LEN] ^= 1;
        let crc = crc32fast::hash(&forged[..n - CRC_LEN]);
        forged[n - CRC_LEN..n].copy_from_slice(&crc.to_le_bytes());
        assert_eq!(decode_with(&forged[..n], Some(&k)), Err(FrameError::BadMac));
        // An unauthenticated frame to a keyed end.
        let m = encode(&msg, &mut buf).unwrap();
        assert_eq!(
            decode_with(&buf[..m], Some(&k)),
            Err(FrameError::Unauthenticated)
        );
        assert!(LinkKey::from_hex("zz").is_err() && LinkKey::from_hex(&"g".repeat(64)).is_err());
        assert_eq!(
            std::format!("{k:?}"),
            "LinkKey(..)",
            "a key is never printed"
        );
    }

    #[test]
    fn frame_lengths_match_the_table() {
        assert_eq!(MsgType::Sensors.frame_len(), 60);
        assert_eq!(MsgType::Command.frame_len(), 32);
        assert_eq!(MsgType::ResetWatchdog.frame_len(), MIN_FRAME_LEN);
        assert_eq!(MAX_FRAME_LEN, 60 + MAC_LEN);
        assert_eq!(MsgType::Step.frame_len(), 30);
        assert_eq!(MsgType::Config.frame_len(), 26);
    }

    #[test]
    fn calibration_reads_like_the_sensor_model() {
        use crate::plant::dynamics::State;
        use crate::plant::sensors::{SensorModel, SensorOptions};
        let cfg = ActuatorConfig::paper_prototype();
        let cal = Calibration::from_config(&cfg).unwrap();
        let mut model = SensorModel::new(&cfg, &SensorOptions::default(), 1e-3).unwrap();
        let st = State {
            q_m1: 12.345,
            q_l: -0.4321,
            q_m2: 77.7,
            ..State::default()
        };
        let s = model.sample(0, &st, [0.0; 2]);
        assert_eq!(cal.angles(s.counts), [s.q_g, s.q_l, s.q_m2]);
    }

    #[test]
    fn decoder_reads_like_the_sensor_model() {
        use crate::plant::dynamics::State;
        use crate::plant::sensors::{SensorModel, SensorOptions};
        let cfg = ActuatorConfig::paper_prototype();
        let dt = 1e-3;
        let cal = Calibration::from_config(&cfg).unwrap();
        let mut model = SensorModel::new(&cfg, &SensorOptions::default(), dt).unwrap();
        let mut dec = SensorDecoder::new(&cfg, &cal, 50.0, dt).unwrap();
        for k in 0..300u64 {
            let t = k as f64 * dt;
            let st = State {
                q_m1: 100.0 * libm::sin(3.0 * t),
                q_l: 0.9 * libm::sin(3.0 * t + 0.1),
                q_m2: 40.0 * t,
                ..State::default()
            };
            let want = model.sample(k, &st, [0.25, -1.0]);
            let frame = SensorFrame {
                counts: want.counts,
                currents: [0.25, -1.0],
                ..SensorFrame::default()
            };
            assert_eq!(dec.sample(k, &frame), want, "tick {k}");
        }
    }

    #[test]
    fn watchdog_trips_latches_and_resets() {
        let mut w = Watchdog::new(DEFAULT_WATCHDOG_US).unwrap();
        assert!(!w.poll(1_000_000), "disarmed until an enabling command");
        assert!(w.command(0, true));
        assert!(!w.poll(5_000), "exactly the timeout is still in time");
        assert!(w.poll(5_001));
        assert!(
            !w.command(5_002, true),
            "latched: set-points are not applied"
        );
        assert!(w.poll(1_000_000));
        w.reset();
        assert!(!w.tripped());
        assert!(w.command(2_000_000, false));
        assert!(!w.poll(9_000_000), "a disabling command disarms");
        assert!(Watchdog::new(0).is_err());
    }

    #[test]
    fn calibration_checks_its_fields() {
        let cfg = ActuatorConfig::paper_prototype();
        let mut cal = Calibration::from_config(&cfg).unwrap();
        cal.zero_counts = [10, -20, 30];
        let a = cal.angles([10, -20, 30]);
        assert_eq!(a, [0.0; 3]);
        cal.rad_per_count[1] = -cal.rad_per_count[1];
        assert!(
            cal.validate().is_ok(),
            "a negative scale reverses the encoder"
        );
        assert!(cal.angles([10, -19, 30])[1] < 0.0);
        cal.current_scale[1] = f64::NAN;
        assert!(matches!(
            cal.validate(),
            Err(SetupError::OutOfRange {
                name: "calibration.current_scale[1]",
                ..
            })
        ));
        cal.current_scale[1] = 2.0;
        assert_eq!(cal.currents_to_wire([1.0, 1.0]), [1.0, 0.5]);
        assert_eq!(cal.currents_from_wire([1.0, 0.5]), [1.0, 1.0]);
        cal.rad_per_count[0] = 0.0;
        assert!(cal.validate().is_err());
    }
}
