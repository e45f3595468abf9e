//! Contract: bit-for-bit determinism. A fixed scenario exercising every loop part (sensor
//! noise, both PIDs, a stiffness ramp, a load profile, the driver limits) is hashed over the
//! raw f64 bits of every recorded channel and compared with a committed constant. It runs
//! twice: with the small deflection model (`GOLDEN_LOOP`: guards the loop's own code) and with
//! a torque map (`GOLDEN_WITH_MAP`: also changes when the elastica or the map change).
//!
//! If a change is *meant* to alter trajectories (a model or controller change), run
//! `cargo test -p vssea-core --test golden_hash -- --nocapture`, check that the change is
//! intended, and replace `GOLDEN` with the printed hash, saying why in the commit message.
//! The hash is of x86_64 with the crate's `libm`; other targets may round differently.

use vssea_core::control::Mode;
use vssea_core::dynamics::SpringModel;
use vssea_core::map::{BuildOptions, TorqueMap};
use vssea_core::profile::Profile;
use vssea_core::sensors::SensorOptions;
use vssea_core::sim::{run, Scenario, CHANNELS};
use vssea_core::ActuatorConfig;

const GOLDEN_LOOP: u64 = 0xc6d5_cbaf_f688_f2a9;
const GOLDEN_WITH_MAP: u64 = 0x80f5_2a5d_6da5_be01;

/// FNV-1a over the little-endian bytes of each value's bit pattern.
fn fnv1a(data: &[f64]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for v in data {
        for b in v.to_bits().to_le_bytes() {
            h ^= b as u64;
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    h
}

fn scenario_hash(with_map: bool) -> (u64, usize) {
    let cfg = ActuatorConfig::paper_prototype();
    let map = with_map.then(|| {
        TorqueMap::build(
            &cfg,
            BuildOptions {
                nx: 32,
                nq: 32,
                q_max: None,
            },
        )
        .unwrap()
    });
    let mut sc = Scenario::new(&cfg, Mode::LinkPosition, 0.4);
    sc.reference = Profile::OneMinusCos {
        offset: 0.0,
        amplitude: 0.3,
        frequency: 1.0,
        start: 0.05,
        cycles: f64::INFINITY,
    };
    sc.stiffness = Profile::Ramp {
        start: 0.0,
        end: 0.4,
        from: 985.0,
        to: 400.0,
    };
    sc.load = Profile::Sine {
        offset: 1.0,
        amplitude: 2.0,
        frequency: 3.0,
        phase: 0.5,
        start: 0.1,
        cycles: f64::INFINITY,
    };
    sc.sensors = SensorOptions {
        angle_noise: 0.4,
        current_noise: 0.02,
        seed: 42,
        ..SensorOptions::default()
    };
    if !with_map {
        sc.plant.spring = SpringModel::SmallDeflection;
    }
    let rec = run(&cfg, map.as_ref(), &sc).unwrap();
    assert_eq!(rec.data.len(), CHANNELS.len() * 400);
    (fnv1a(&rec.data), rec.data.len())
}

#[test]
fn loop_bits_match_the_golden_hash() {
    let (h, n) = scenario_hash(false);
    println!("GOLDEN_LOOP over {n} values: {h:#018x}");
    assert_eq!(
        h, GOLDEN_LOOP,
        "trajectory bits changed: got {h:#018x} (see the module docs)"
    );
}

#[test]
fn bits_with_the_map_match_the_golden_hash() {
    let (h, n) = scenario_hash(true);
    println!("GOLDEN_WITH_MAP over {n} values: {h:#018x}");
    assert_eq!(
        h, GOLDEN_WITH_MAP,
        "trajectory bits changed: got {h:#018x} (see the module docs)"
    );
}

#[test]
fn same_inputs_same_bits() {
    assert_eq!(scenario_hash(true), scenario_hash(true));
    assert_eq!(scenario_hash(false), scenario_hash(false));
}
