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

use vssea_core::map::{BuildOptions, TorqueMap};
use vssea_core::plant::dynamics::SpringModel;
use vssea_core::sim::{run, CHANNELS};
use vssea_core::ActuatorConfig;

#[path = "common/busy.rs"]
mod busy;
use busy::busy_scenario;

const GOLDEN_LOOP: u64 = 0xd8c8_a6c9_82a5_a624;
const GOLDEN_WITH_MAP: u64 = 0x8744_96f4_e34b_1471;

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
    let mut sc = busy_scenario(&cfg, 0.4);
    if with_map {
        sc.plant.spring = SpringModel::Map;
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
