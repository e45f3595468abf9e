//! Contract: the wire protocol's frames. Every message type round-trips; every rejection path
//! returns its named error; arbitrary bytes never panic the decoder and any valid message
//! survives `decode(encode(m))` unchanged.

use proptest::prelude::*;
use vssea_core::link::protocol::{
    decode, encode, CommandFlags, CommandFrame, DeviceStatus, FrameError, Message, MsgType,
    Payload, SensorFrame, CURRENT_BOUND, HEADER_LEN, MAX_FRAME_LEN, MIN_FRAME_LEN, VERSION,
};

fn sensors() -> Message {
    Message {
        seq: 0xDEAD_BEEF,
        timestamp_us: 1_234_567_890_123,
        payload: Payload::Sensors(SensorFrame {
            counts: [i64::MIN, -1, i64::MAX],
            currents: [1.5, -CURRENT_BOUND],
            command_seq: 41,
            status: DeviceStatus::ENABLED | DeviceStatus::CURRENT_CLAMPED,
        }),
    }
}

fn command() -> Message {
    Message {
        seq: 42,
        timestamp_us: 7,
        payload: Payload::Command(CommandFrame {
            currents: [-2.25, CURRENT_BOUND],
            flags: CommandFlags::ENABLE,
        }),
    }
}

fn reset() -> Message {
    Message {
        seq: u32::MAX,
        timestamp_us: u64::MAX,
        payload: Payload::ResetWatchdog,
    }
}

fn bytes(m: &Message) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME_LEN];
    let n = encode(m, &mut buf).unwrap();
    buf[..n].to_vec()
}

/// Rewrite the CRC after editing a frame, so that a later check is reached.
fn reseal(frame: &mut [u8]) {
    let n = frame.len() - 4;
    let crc = crc32fast::hash(&frame[..n]);
    frame[n..].copy_from_slice(&crc.to_le_bytes());
}

#[test]
fn every_message_type_round_trips() {
    for m in [sensors(), command(), reset()] {
        let b = bytes(&m);
        assert_eq!(b.len(), m.payload.kind().frame_len());
        assert_eq!(decode(&b), Ok(m));
    }
}

#[test]
fn the_layout_is_the_documented_one() {
    let b = bytes(&command());
    assert_eq!(&b[..2], b"VS");
    assert_eq!(b[2], VERSION);
    assert_eq!(b[3], MsgType::Command as u8);
    assert_eq!(u32::from_le_bytes(b[4..8].try_into().unwrap()), 42);
    assert_eq!(u64::from_le_bytes(b[8..16].try_into().unwrap()), 7);
    assert_eq!(u16::from_le_bytes(b[16..18].try_into().unwrap()), 10);
    assert_eq!(f32::from_le_bytes(b[18..22].try_into().unwrap()), -2.25);
    assert_eq!(
        f32::from_le_bytes(b[22..26].try_into().unwrap()),
        CURRENT_BOUND
    );
    assert_eq!(u16::from_le_bytes(b[26..28].try_into().unwrap()), 1);
    let crc = u32::from_le_bytes(b[28..32].try_into().unwrap());
    assert_eq!(crc, crc32fast::hash(&b[..28]));

    let s = bytes(&sensors());
    assert_eq!(i64::from_le_bytes(s[18..26].try_into().unwrap()), i64::MIN);
    assert_eq!(i64::from_le_bytes(s[26..34].try_into().unwrap()), -1);
    assert_eq!(i64::from_le_bytes(s[34..42].try_into().unwrap()), i64::MAX);
    assert_eq!(f32::from_le_bytes(s[42..46].try_into().unwrap()), 1.5);
    assert_eq!(u32::from_le_bytes(s[50..54].try_into().unwrap()), 41);
    assert_eq!(u16::from_le_bytes(s[54..56].try_into().unwrap()), 0b10_0001);
}

#[test]
fn encode_needs_room() {
    let mut small = [0u8; 31];
    assert_eq!(
        encode(&command(), &mut small),
        Err(FrameError::BufferTooSmall {
            len: 31,
            needed: 32
        })
    );
}

#[test]
fn encode_refuses_what_decode_would_refuse() {
    let mut buf = [0u8; MAX_FRAME_LEN];
    let mut m = command();
    m.payload = Payload::Command(CommandFrame {
        currents: [f32::NAN, 0.0],
        flags: CommandFlags::NONE,
    });
    assert!(matches!(
        encode(&m, &mut buf),
        Err(FrameError::NotFinite {
            field: "command.current_m1",
            ..
        })
    ));
    m.payload = Payload::Command(CommandFrame {
        currents: [0.0, 0.0],
        flags: CommandFlags(0x8000),
    });
    assert_eq!(
        encode(&m, &mut buf),
        Err(FrameError::ReservedBits {
            field: "command.flags",
            bits: 0x8000
        })
    );
}

#[test]
fn bad_magic() {
    let mut b = bytes(&reset());
    b[0] = b'X';
    assert_eq!(
        decode(&b),
        Err(FrameError::BadMagic {
            found: [b'X', b'S']
        })
    );
    // Even a short datagram of the wrong protocol says so.
    assert!(matches!(decode(b"GET /"), Err(FrameError::BadMagic { .. })));
}

#[test]
fn unsupported_version() {
    let mut b = bytes(&command());
    b[2] = 2;
    assert_eq!(decode(&b), Err(FrameError::UnsupportedVersion { found: 2 }));
}

#[test]
fn truncated_and_trailing() {
    let b = bytes(&sensors());
    assert_eq!(
        decode(&[]),
        Err(FrameError::Truncated {
            got: 0,
            needed: MIN_FRAME_LEN
        })
    );
    assert_eq!(
        decode(&b[..10]),
        Err(FrameError::Truncated {
            got: 10,
            needed: MIN_FRAME_LEN
        })
    );
    assert_eq!(
        decode(&b[..59]),
        Err(FrameError::Truncated {
            got: 59,
            needed: 60
        })
    );
    let mut long = b.clone();
    long.push(0);
    assert_eq!(
        decode(&long),
        Err(FrameError::TrailingBytes { got: 61, frame: 60 })
    );
}

#[test]
fn bad_crc() {
    for m in [sensors(), command(), reset()] {
        let good = bytes(&m);
        // Any single flipped bit, header, payload or CRC, is caught.
        for i in 0..good.len() {
            if i < 3 || (16..18).contains(&i) {
                continue; // magic, version, length: rejected earlier with their own errors
            }
            for bit in 0..8 {
                let mut b = good.clone();
                b[i] ^= 1 << bit;
                if i == 3 && bit == 7 {
                    // The type's top bit says a MAC follows: the frame is then too short for
                    // one, refused before its CRC is read.
                    assert!(
                        matches!(decode(&b), Err(FrameError::Truncated { got, needed }) if needed == got + 16),
                        "byte {i} bit {bit}: {:?}",
                        decode(&b)
                    );
                    continue;
                }
                assert!(
                    matches!(decode(&b), Err(FrameError::BadCrc { .. })),
                    "byte {i} bit {bit}: {:?}",
                    decode(&b)
                );
            }
        }
    }
    let mut b = bytes(&command());
    let stored = u32::from_le_bytes(b[28..32].try_into().unwrap());
    b[20] ^= 0xFF;
    let computed = crc32fast::hash(&b[..28]);
    assert_eq!(decode(&b), Err(FrameError::BadCrc { stored, computed }));
}

#[test]
fn unknown_type() {
    let mut b = bytes(&reset());
    b[3] = 9;
    reseal(&mut b);
    assert_eq!(decode(&b), Err(FrameError::UnknownType { found: 9 }));
}

#[test]
fn payload_length_mismatch() {
    // A watchdog reset announcing (and carrying) two payload bytes.
    let mut b = bytes(&reset());
    b.splice(HEADER_LEN..HEADER_LEN, [0, 0]);
    b[16..18].copy_from_slice(&2u16.to_le_bytes());
    reseal(&mut b);
    assert_eq!(
        decode(&b),
        Err(FrameError::PayloadLength {
            kind: MsgType::ResetWatchdog,
            got: 2,
            expected: 0
        })
    );
    // A command frame whose type byte says "sensors".
    let mut b = bytes(&command());
    b[3] = MsgType::Sensors as u8;
    reseal(&mut b);
    assert_eq!(
        decode(&b),
        Err(FrameError::PayloadLength {
            kind: MsgType::Sensors,
            got: 10,
            expected: 38
        })
    );
}

#[test]
fn non_finite_and_out_of_range_values() {
    let cases: [(usize, f32, &str); 5] = [
        (18, f32::NAN, "command.current_m1"),
        (22, f32::INFINITY, "command.current_m2"),
        (18, f32::NEG_INFINITY, "command.current_m1"),
        (18, 100.5, "command.current_m1"),
        (22, -1e9, "command.current_m2"),
    ];
    for (at, v, name) in cases {
        let mut b = bytes(&command());
        b[at..at + 4].copy_from_slice(&v.to_le_bytes());
        reseal(&mut b);
        match decode(&b) {
            Err(FrameError::NotFinite { field, .. }) if !v.is_finite() => assert_eq!(field, name),
            Err(FrameError::OutOfRange {
                field,
                value,
                min,
                max,
            }) if v.is_finite() => {
                assert_eq!((field, value, min, max), (name, v, -100.0, 100.0));
            }
            other => panic!("{v}: {other:?}"),
        }
    }
    let mut b = bytes(&sensors());
    b[46..50].copy_from_slice(&f32::NAN.to_le_bytes());
    reseal(&mut b);
    assert!(matches!(
        decode(&b),
        Err(FrameError::NotFinite {
            field: "sensors.current_m2",
            ..
        })
    ));
}

#[test]
fn reserved_bits() {
    let mut b = bytes(&sensors());
    b[54..56].copy_from_slice(&0x0180u16.to_le_bytes());
    reseal(&mut b);
    assert_eq!(
        decode(&b),
        Err(FrameError::ReservedBits {
            field: "sensors.status",
            bits: 0x0180
        })
    );
    let mut b = bytes(&command());
    b[26..28].copy_from_slice(&0x0003u16.to_le_bytes());
    reseal(&mut b);
    assert_eq!(
        decode(&b),
        Err(FrameError::ReservedBits {
            field: "command.flags",
            bits: 0x0002
        })
    );
}

#[test]
fn errors_read_as_sentences() {
    let cases = [
        (
            FrameError::Truncated {
                got: 10,
                needed: 22,
            },
            "truncated frame: got 10 bytes, needed 22",
        ),
        (
            FrameError::BadCrc {
                stored: 1,
                computed: 0xABCD,
            },
            "bad CRC: frame says 0x00000001, its bytes give 0x0000abcd (damaged in transit)",
        ),
        (
            FrameError::BadMagic { found: *b"GE" },
            "not a vssea frame: magic bytes 0x47 0x45, expected 0x56 0x53 (\"VS\")",
        ),
        (
            FrameError::UnsupportedVersion { found: 3 },
            "unsupported protocol version 3 (this side speaks version 1)",
        ),
        (
            FrameError::UnknownType { found: 9 },
            "unknown message type 9 for protocol version 1",
        ),
        (
            FrameError::PayloadLength {
                kind: MsgType::Command,
                got: 3,
                expected: 10,
            },
            "command payload of 3 bytes, expected 10",
        ),
        (
            FrameError::OutOfRange {
                field: "command.current_m1",
                value: 150.0,
                min: -100.0,
                max: 100.0,
            },
            "command.current_m1 = 150 is outside the allowed range [-100, 100]",
        ),
        (
            FrameError::NotFinite {
                field: "sensors.current_m1",
                value: f32::NAN,
            },
            "sensors.current_m1 = NaN is not a finite number",
        ),
        (
            FrameError::TrailingBytes { got: 61, frame: 60 },
            "datagram of 61 bytes holds a 60-byte frame and 1 trailing bytes",
        ),
        (
            FrameError::ReservedBits {
                field: "command.flags",
                bits: 2,
            },
            "command.flags has reserved bits 0x0002 set",
        ),
        (
            FrameError::BufferTooSmall { len: 4, needed: 32 },
            "output buffer holds 4 bytes, the frame needs 32",
        ),
    ];
    for (e, text) in cases {
        assert_eq!(e.to_string(), text);
    }
}

fn current() -> impl Strategy<Value = f32> {
    -CURRENT_BOUND..=CURRENT_BOUND
}

fn message() -> impl Strategy<Value = Message> {
    let sensors = (
        any::<[i64; 3]>(),
        [current(), current()],
        any::<u32>(),
        0..=DeviceStatus::ALL.0,
    )
        .prop_map(|(counts, currents, command_seq, status)| {
            Payload::Sensors(SensorFrame {
                counts,
                currents,
                command_seq,
                status: DeviceStatus(status),
            })
        });
    let command = ([current(), current()], 0..=CommandFlags::ALL.0).prop_map(|(currents, f)| {
        Payload::Command(CommandFrame {
            currents,
            flags: CommandFlags(f),
        })
    });
    let payload = prop_oneof![sensors, command, Just(Payload::ResetWatchdog)];
    (any::<u32>(), any::<u64>(), payload).prop_map(|(seq, timestamp_us, payload)| Message {
        seq,
        timestamp_us,
        payload,
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(4096))]

    /// Arbitrary bytes: no panic, and whatever decodes re-encodes to the same bytes.
    #[test]
    fn arbitrary_bytes_never_panic(b in proptest::collection::vec(any::<u8>(), 0..80)) {
        if let Ok(m) = decode(&b) {
            let mut out = [0u8; MAX_FRAME_LEN];
            let n = encode(&m, &mut out).unwrap();
            prop_assert_eq!(&out[..n], &b[..]);
        }
    }

    /// Arbitrary bytes behind a valid header prefix reach the later checks (CRC, type,
    /// payload, values) instead of stopping at the magic.
    #[test]
    fn arbitrary_frames_never_panic(
        kind in 0u8..6,
        len in 0u16..48,
        body in proptest::collection::vec(any::<u8>(), 0..60),
        seal in any::<bool>(),
    ) {
        let mut b = vec![b'V', b'S', VERSION, kind];
        b.extend_from_slice(&[0; 12]);
        b.extend_from_slice(&len.to_le_bytes());
        b.extend_from_slice(&body);
        if seal && b.len() >= MIN_FRAME_LEN {
            reseal(&mut b);
        }
        match decode(&b) {
            Ok(m) => {
                let mut out = [0u8; MAX_FRAME_LEN];
                let n = encode(&m, &mut out).unwrap();
                prop_assert_eq!(&out[..n], &b[..]);
            }
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }

    /// Any valid message survives the wire unchanged.
    #[test]
    fn valid_messages_round_trip(m in message()) {
        let mut out = [0u8; MAX_FRAME_LEN];
        let n = encode(&m, &mut out).unwrap();
        prop_assert_eq!(n, m.payload.kind().frame_len());
        prop_assert_eq!(decode(&out[..n]), Ok(m));
    }

    /// A valid frame with one random byte changed is rejected (never silently accepted as
    /// another message), unless the change left it identical.
    #[test]
    fn corrupted_frames_are_rejected(m in message(), at in 0usize..60, x in 1u8..=255) {
        let mut out = [0u8; MAX_FRAME_LEN];
        let n = encode(&m, &mut out).unwrap();
        let at = at % n;
        out[at] ^= x;
        prop_assert!(decode(&out[..n]).is_err());
    }
}
