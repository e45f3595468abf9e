//! Contract: the frame decoder and the configuration loaders never panic, and every rejection
//! is an error whose message is non-empty and says what is wrong (proptest).
//!
//! - `protocol::decode` on valid frames with several mutations (byte changes, insertions,
//!   deletions, truncation), both as damaged in transit and re-sealed with a valid CRC so the
//!   value checks are reached: every rejection names its cause (a field for value errors).
//!   (`tests/protocol.rs` covers arbitrary bytes and single corruptions.)
//! - `ActuatorConfig::from_toml_str` and `device::DeviceConfig::from_toml_str` on arbitrary
//!   strings and on mutated valid documents (a value replaced, a line dropped or doubled, a key
//!   misspelt, garbage inserted): an out-of-range value names its field, a parse error has a
//!   message (the device loader also the line, column and key).
//!
//! - `TorqueMap::from_bytes` on a valid map file with mutations, damaged and re-sealed with a
//!   valid CRC (so that the header, grid, configuration and table checks are reached): a
//!   named `MapError`, or a map that is valid (every value finite, safe deflections within the
//!   hard stop) and reads back equal after writing.
//!
//! Every case count is fixed: bounded in time in the default tests (about 10 s in a debug build).

use proptest::prelude::*;
use vssea_core::config::ConfigFileError;
use vssea_core::link::device::{DeviceConfig, DeviceConfigError, LinkConfig};
use vssea_core::link::protocol::{
    decode, encode, CommandFlags, CommandFrame, DeviceStatus, FrameError, Message, Payload,
    SensorFrame, HEADER_LEN, MAX_FRAME_LEN,
};
use vssea_core::ActuatorConfig;

fn frames() -> Vec<Vec<u8>> {
    let msgs = [
        Payload::Sensors(SensorFrame {
            counts: [123, -4567, 89_000],
            currents: [1.5, -0.25],
            command_seq: 77,
            status: DeviceStatus::ENABLED,
        }),
        Payload::Command(CommandFrame {
            currents: [2.0, -3.0],
            flags: CommandFlags::ENABLE,
        }),
        Payload::ResetWatchdog,
    ];
    msgs.iter()
        .map(|&payload| {
            let mut buf = [0u8; MAX_FRAME_LEN];
            let m = Message {
                seq: 9,
                timestamp_us: 1_000_000,
                payload,
            };
            let n = encode(&m, &mut buf).unwrap();
            buf[..n].to_vec()
        })
        .collect()
}

#[derive(Clone, Debug)]
enum Edit {
    Set(usize, u8),
    Insert(usize, u8),
    Delete(usize),
    Truncate(usize),
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        4 => (0usize..64, any::<u8>()).prop_map(|(i, b)| Edit::Set(i, b)),
        1 => (0usize..64, any::<u8>()).prop_map(|(i, b)| Edit::Insert(i, b)),
        1 => (0usize..64).prop_map(Edit::Delete),
        1 => (0usize..64).prop_map(Edit::Truncate),
    ]
}

fn apply(frame: &mut Vec<u8>, e: &Edit) {
    let n = frame.len();
    match *e {
        Edit::Set(i, b) if n > 0 => frame[i % n] = b,
        Edit::Insert(i, b) => frame.insert(i % (n + 1), b),
        Edit::Delete(i) if n > 0 => {
            frame.remove(i % n);
        }
        Edit::Truncate(i) => frame.truncate(i % (n + 1)),
        _ => {}
    }
}

/// Recompute the CRC of a frame whose header is intact enough to say where it is.
fn reseal(frame: &mut [u8]) {
    if frame.len() >= HEADER_LEN + 4 {
        let end = frame.len() - 4;
        let crc = crc32fast::hash(&frame[..end]);
        frame[end..].copy_from_slice(&crc.to_le_bytes());
    }
}

fn check_rejection(e: &FrameError) {
    let msg = e.to_string();
    assert!(msg.len() > 10, "{e:?}: {msg:?}");
    match e {
        FrameError::NotFinite { field, .. }
        | FrameError::OutOfRange { field, .. }
        | FrameError::ReservedBits { field, .. } => {
            assert!(msg.contains(field), "{msg}");
        }
        _ => {}
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(10000))]

    #[test]
    fn mutated_frames_never_panic(which in 0usize..3, edits in proptest::collection::vec(edit(), 1..6), sealed in any::<bool>()) {
        let mut f = frames()[which].clone();
        let original = f.clone();
        for e in &edits {
            apply(&mut f, e);
        }
        if sealed {
            reseal(&mut f);
        }
        match decode(&f) {
            Ok(m) => {
                // Accepted: it must be a valid message that encodes back to these bytes.
                let mut buf = [0u8; MAX_FRAME_LEN];
                let n = encode(&m, &mut buf).unwrap();
                prop_assert_eq!(&buf[..n], &f[..]);
                if !sealed {
                    // Damage in transit is caught unless the edits undid themselves.
                    prop_assert_eq!(&f, &original);
                }
            }
            Err(e) => check_rejection(&e),
        }
    }
}

fn actuator_toml() -> String {
    ActuatorConfig::paper_prototype().to_toml_string()
}

fn device_toml() -> String {
    let a = ActuatorConfig::paper_prototype();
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
        calibration: Some(vssea_core::link::protocol::Calibration::from_config(&a).unwrap()),
        // Every field of the limits and the homing, as changes (so the fuzzer mutates them).
        limits: Some(
            toml::Value::try_from(
                vssea_core::realtime::safety::SafetyLimits::from_config(&a, 1e-3).unwrap(),
            )
            .unwrap()
            .as_table()
            .unwrap()
            .clone(),
        ),
        homing: Some(
            toml::Value::try_from(vssea_core::control::calibrate::HomingOptions::default())
                .unwrap()
                .as_table()
                .unwrap()
                .clone(),
        ),
    }
    .to_toml_string()
}

#[derive(Clone, Debug)]
enum TomlEdit {
    /// Replace the value of line `i` by `v`.
    Value(usize, String),
    DropLine(usize),
    DoubleLine(usize),
    /// Misspell the key of line `i`.
    Key(usize),
    Insert(usize, String),
}

fn value() -> impl Strategy<Value = String> {
    prop_oneof![
        any::<f64>().prop_map(|v| format!("{v:?}")),
        any::<i64>().prop_map(|v| v.to_string()),
        Just("nan".to_string()),
        Just("-inf".to_string()),
        Just("\"text\"".to_string()),
        Just("[1, 2]".to_string()),
        Just("{}".to_string()),
        Just("".to_string()),
        "[ -~]{0,12}",
    ]
}

fn toml_edit() -> impl Strategy<Value = TomlEdit> {
    prop_oneof![
        4 => (0usize..200, value()).prop_map(|(i, v)| TomlEdit::Value(i, v)),
        1 => (0usize..200).prop_map(TomlEdit::DropLine),
        1 => (0usize..200).prop_map(TomlEdit::DoubleLine),
        1 => (0usize..200).prop_map(TomlEdit::Key),
        1 => (0usize..200, "[ -~\n]{0,20}").prop_map(|(i, v)| TomlEdit::Insert(i, v)),
    ]
}

fn mutate(text: &str, edits: &[TomlEdit]) -> String {
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    for e in edits {
        let n = lines.len().max(1);
        match e {
            TomlEdit::Value(i, v) => {
                let l = &mut lines[i % n];
                if let Some((k, _)) = l.split_once('=') {
                    *l = format!("{k}= {v}");
                }
            }
            TomlEdit::DropLine(i) => {
                lines.remove(i % n);
            }
            TomlEdit::DoubleLine(i) => {
                let l = lines[i % n].clone();
                lines.insert(i % n, l);
            }
            TomlEdit::Key(i) => {
                let l = &mut lines[i % n];
                if let Some((k, v)) = l.split_once('=') {
                    *l = format!("{}x ={v}", k.trim_end());
                }
            }
            TomlEdit::Insert(i, v) => lines.insert(i % n, v.clone()),
        }
        if lines.is_empty() {
            lines.push(String::new());
        }
    }
    lines.join("\n")
}

fn check_actuator(text: &str) {
    match ActuatorConfig::from_toml_str(text) {
        Ok(c) => c.validate().unwrap(),
        Err(e) => {
            let msg = e.to_string();
            assert!(msg.len() > 20, "{msg:?}");
            match e {
                ConfigFileError::Invalid(vssea_core::ConfigError::OutOfRange { field, .. })
                | ConfigFileError::Invalid(vssea_core::ConfigError::Inconsistent {
                    field, ..
                }) => assert!(msg.contains(field), "{msg}"),
                ConfigFileError::Toml { issues, .. } => {
                    assert!(!issues.is_empty());
                    for i in &issues {
                        assert!(
                            !i.message.is_empty() && i.line >= 1 && i.column >= 1,
                            "{msg}"
                        );
                        assert!(
                            msg.contains(&format!("line {}, column {}", i.line, i.column)),
                            "{msg}"
                        );
                    }
                }
                ConfigFileError::NotUtf8 { .. } | ConfigFileError::Io { .. } => {
                    panic!("no I/O here")
                }
            }
        }
    }
}

fn check_device(text: &str) {
    match DeviceConfig::from_toml_str(text) {
        Ok(c) => c.validate().unwrap(),
        Err(e) => {
            let msg = e.to_string();
            assert!(msg.len() > 20, "{msg:?}");
            match &e {
                DeviceConfigError::Invalid(vssea_core::fault::SetupError::OutOfRange {
                    name,
                    ..
                }) => assert!(msg.contains(name), "{msg}"),
                DeviceConfigError::Parse { message, .. } => {
                    assert!(!message.is_empty() && msg.contains("line"), "{msg}")
                }
                DeviceConfigError::Address { .. } => assert!(msg.contains("link.address")),
                _ => {}
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2500))]

    #[test]
    fn actuator_loader_on_arbitrary_text(s in "[ -~\n\t]{0,200}") {
        check_actuator(&s);
    }

    #[test]
    fn actuator_loader_on_mutated_documents(edits in proptest::collection::vec(toml_edit(), 1..4)) {
        check_actuator(&mutate(&actuator_toml(), &edits));
    }

    #[test]
    fn device_loader_on_arbitrary_text(s in "[ -~\n\t]{0,200}") {
        check_device(&s);
    }

    #[test]
    fn device_loader_on_mutated_documents(edits in proptest::collection::vec(toml_edit(), 1..4)) {
        check_device(&mutate(&device_toml(), &edits));
    }
}

fn map_bytes() -> &'static [u8] {
    static BYTES: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
    BYTES.get_or_init(|| {
        let opts = vssea_core::map::BuildOptions {
            nx: 4,
            nq: 4,
            q_max: None,
        };
        vssea_core::map::TorqueMap::build(&ActuatorConfig::paper_prototype(), opts)
            .unwrap()
            .to_bytes()
    })
}

/// Re-seal a map file: the CRC of everything before the last four bytes.
fn reseal_map(b: &mut [u8]) {
    if b.len() >= 20 {
        let end = b.len() - 4;
        let crc = crc32fast::hash(&b[..end]);
        b[end..].copy_from_slice(&crc.to_le_bytes());
    }
}

#[derive(Clone, Debug)]
enum MapEdit {
    /// Change byte `i` (of the whole file) to `b`.
    Byte(usize, u8),
    /// Replace the f64 at payload slot `i` by `v`.
    Value(usize, f64),
    /// Replace a header substring: the first occurrence of `from` by `to`.
    Header(&'static str, String),
    Truncate(usize),
}

fn map_edit() -> impl Strategy<Value = MapEdit> {
    let header_keys = prop_oneof![
        Just("thickness = "),
        Just("nx = "),
        Just("x_min = "),
        Just("q_max = "),
        Just("version = "),
        Just("count = "),
        Just("deflection_limit = "),
    ];
    prop_oneof![
        3 => (0usize..20000, any::<u8>()).prop_map(|(i, b)| MapEdit::Byte(i, b)),
        3 => (0usize..250, prop_oneof![any::<f64>(), Just(-0.1), Just(f64::NAN), Just(1e300)])
            .prop_map(|(i, v)| MapEdit::Value(i, v)),
        2 => (header_keys, value()).prop_map(|(k, v)| MapEdit::Header(k, v)),
        1 => (0usize..20000).prop_map(MapEdit::Truncate),
    ]
}

fn apply_map(b: &mut Vec<u8>, e: &MapEdit) {
    let n = b.len();
    let h = u32::from_le_bytes(b[12..16].try_into().unwrap()) as usize;
    if 16 + h + 4 > n && matches!(e, MapEdit::Value(..) | MapEdit::Header(..)) {
        return; // an earlier edit broke the header length: only byte edits make sense now
    }
    match e {
        MapEdit::Byte(i, v) => b[i % n] = *v,
        MapEdit::Value(i, v) => {
            let slots = (n.saturating_sub(20 + h)) / 8;
            if slots > 0 {
                let at = 16 + h + 8 * (i % slots);
                b[at..at + 8].copy_from_slice(&v.to_le_bytes());
            }
        }
        MapEdit::Header(key, v) => {
            let text = String::from_utf8_lossy(&b[16..16 + h]).into_owned();
            if let Some(k) = text.find(key) {
                let start = k + key.len();
                let end = start + text[start..].find('\n').unwrap_or(0);
                let new = format!("{}{}{}", &text[..start], v, &text[end..]);
                let mut out = b[..12].to_vec();
                out.extend_from_slice(&(new.len() as u32).to_le_bytes());
                out.extend_from_slice(new.as_bytes());
                out.extend_from_slice(&b[16 + h..]);
                *b = out;
            }
        }
        MapEdit::Truncate(i) => b.truncate(i % (n + 1)),
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1500))]

    #[test]
    fn mutated_map_files_never_panic(edits in proptest::collection::vec(map_edit(), 1..4), sealed in any::<bool>()) {
        use vssea_core::map::TorqueMap;
        let original = map_bytes();
        let mut b = original.to_vec();
        for e in &edits {
            if b.len() < 16 {
                break;
            }
            apply_map(&mut b, e);
        }
        if sealed {
            reseal_map(&mut b);
        }
        match TorqueMap::from_bytes(&b, None) {
            Ok(m) => {
                // Accepted: valid by every check, and the same bytes back.
                m.config().validate().unwrap();
                let lim = m.config().vsam.deflection_limit;
                let v = m.view();
                for i in 0..m.grid().nx {
                    let s = v.safe_deflection(m.grid().x(i));
                    prop_assert!((0.0..=lim).contains(&s), "{s}");
                }
                // The same map back (the header's number formatting may differ from the edit's).
                let again = TorqueMap::from_bytes(&m.to_bytes(), None).unwrap();
                prop_assert!(again == m);
            }
            Err(e) => {
                let msg = e.to_string();
                prop_assert!(msg.len() > 15, "{msg}");
            }
        }
    }
}

/// A map file with a valid checksum around an invalid configuration is a `MapError` naming the
/// stored configuration, and a re-sealed negative safe deflection is refused (not loaded).
#[test]
fn resealed_damage_inside_a_valid_crc_is_refused() {
    use vssea_core::map::TorqueMap;
    use vssea_core::MapError;
    let mut b = map_bytes().to_vec();
    apply_map(&mut b, &MapEdit::Header("thickness = ", "-1.0".into()));
    reseal_map(&mut b);
    let e = TorqueMap::from_bytes(&b, None).unwrap_err();
    assert!(matches!(e, MapError::EmbeddedConfig(_)), "{e:?}");
    assert!(
        e.to_string()
            .contains("stored in the torque map file is invalid: leaf.thickness = -1"),
        "{e}"
    );
    // The last nx values of the payload are the safe deflections.
    let mut b = map_bytes().to_vec();
    let at = b.len() - 4 - 8;
    b[at..at + 8].copy_from_slice(&(-0.1f64).to_le_bytes());
    reseal_map(&mut b);
    let e = TorqueMap::from_bytes(&b, None).unwrap_err();
    assert!(
        matches!(
            e,
            MapError::TableValue {
                table: "safe_deflection",
                index: 3,
                ..
            }
        ),
        "{e:?}"
    );
    assert!(
        e.to_string()
            .contains("safe_deflection[3] = -0.1 is outside the allowed range [0, 0.436"),
        "{e}"
    );
}

#[test]
fn unmutated_documents_load() {
    ActuatorConfig::from_toml_str(&actuator_toml()).unwrap();
    DeviceConfig::from_toml_str(&device_toml()).unwrap();
}
