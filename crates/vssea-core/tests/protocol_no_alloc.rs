//! Contract: encoding, decoding (valid or rejected) and calibrating allocate nothing. A
//! counting global allocator watches this thread while frames go both ways.

// A global allocator can only be written with `unsafe`; it forwards to `System`.
#![allow(unsafe_code)]

use common::watched;
use vssea_core::link::protocol::{
    decode, encode, Calibration, CommandFlags, CommandFrame, DeviceStatus, Message, Payload,
    SensorFrame, MAX_FRAME_LEN,
};
use vssea_core::ActuatorConfig;

mod common;

#[global_allocator]
static GLOBAL: common::Counting = common::Counting;

#[test]
fn frames_allocate_nothing() {
    let cal = Calibration::from_config(&ActuatorConfig::paper_prototype()).unwrap();
    let mut buf = [0u8; MAX_FRAME_LEN];
    let mut checksum = 0.0;
    let ((), allocations) = watched(|| {
        for k in 0..10_000u32 {
            let up = Message {
                seq: k,
                timestamp_us: u64::from(k) * 1000,
                payload: Payload::Sensors(SensorFrame {
                    counts: [i64::from(k) * 3, -i64::from(k), 7],
                    currents: [0.001 * k as f32, -1.0],
                    command_seq: k.wrapping_sub(1),
                    status: DeviceStatus::ENABLED,
                }),
            };
            let n = encode(&up, &mut buf).unwrap();
            if let Ok(Message {
                payload: Payload::Sensors(s),
                ..
            }) = decode(&buf[..n])
            {
                checksum += cal.angles(s.counts)[0] + cal.currents_from_wire(s.currents)[0];
            }
            // Rejections allocate nothing either: a damaged frame.
            buf[k as usize % n] ^= 0x10;
            assert!(decode(&buf[..n]).is_err());
            let down = Message {
                seq: k,
                timestamp_us: 0,
                payload: Payload::Command(CommandFrame {
                    currents: cal.currents_to_wire([0.5, -0.5]),
                    flags: CommandFlags::ENABLE,
                }),
            };
            let n = encode(&down, &mut buf).unwrap();
            assert!(decode(&buf[..n]).is_ok());
        }
    });
    assert!(checksum.is_finite());
    assert_eq!(allocations, 0, "the protocol allocated {allocations} times");
}
