//! Contract: torque-map lookups reproduce the large deflection model; the file format is safe.

use vssea_core::map::{BuildOptions, TorqueMap};
use vssea_core::mechanism::vsam::{Validity, Vsam};
use vssea_core::{ActuatorConfig, MapError};

/// SplitMix64: a seeded, dependency-free source of test points.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn prototype_map() -> (ActuatorConfig, TorqueMap) {
    let cfg = ActuatorConfig::paper_prototype();
    let map = TorqueMap::build(&cfg, BuildOptions::default()).unwrap();
    (cfg, map)
}

#[test]
fn lookups_match_direct_ldm_off_grid() {
    let (cfg, map) = prototype_map();
    let vsam = Vsam::new(&cfg).unwrap();
    let view = map.view();
    let (lo, hi) = vsam.roller_limits();
    let mut rng = Rng(20261212);
    let (mut worst_t, mut worst_k, mut worst_a) = (0.0f64, 0.0f64, 0.0f64);
    let mut n = 0;
    while n < 10_000 {
        let x = lo + (hi - lo) * rng.next();
        let q = (2.0 * rng.next() - 1.0) * view.safe_deflection(x);
        let p = vsam.ldm(x, q).unwrap();
        if p.validity != Validity::Valid || q == 0.0 {
            continue;
        }
        n += 1;
        let l = view.lookup(x, q);
        assert!(l.in_range);
        worst_t = worst_t.max((l.torque - p.torque).abs() / p.torque.abs());
        worst_k = worst_k.max((l.stiffness - p.stiffness).abs() / p.stiffness.abs());
        worst_a = worst_a.max((l.axial_force - p.axial_force).abs() / p.axial_force.abs());
    }
    println!("10000 points: worst relative error torque {worst_t:e}, stiffness {worst_k:e}, axial {worst_a:e}");
    assert!(
        worst_t < 1e-5 && worst_k < 1e-5 && worst_a < 1e-5,
        "{worst_t:e} {worst_k:e} {worst_a:e}"
    );
}

#[test]
fn stiffness_is_the_derivative_of_the_torque_interpolant_and_torque_is_odd() {
    let (_, map) = prototype_map();
    let v = map.view();
    let mut rng = Rng(7);
    for _ in 0..2000 {
        let x = v.grid.x_min + (v.grid.x_max - v.grid.x_min) * rng.next();
        let q = (2.0 * rng.next() - 1.0) * 0.4;
        let h = 1e-6;
        let fd = (v.lookup(x, q + h).torque - v.lookup(x, q - h).torque) / (2.0 * h);
        let k = v.lookup(x, q).stiffness;
        assert!(
            (fd - k).abs() <= 1e-6 * k.abs().max(1.0),
            "{x} {q}: {fd} vs {k}"
        );
        assert_eq!(v.lookup(x, -q).torque, -v.lookup(x, q).torque);
        assert_eq!(v.lookup(x, -q).motor2_torque, v.lookup(x, q).motor2_torque);
        // dU/dq of the energy interpolant equals the torque to interpolation accuracy.
        let de = (v.energy(x, q + h) - v.energy(x, q - h)) / (2.0 * h);
        assert!((de - v.lookup(x, q).torque).abs() <= 1e-5 * v.lookup(x, q).torque.abs().max(1e-3));
    }
}

#[test]
fn inverse_stiffness_round_trip_and_range() {
    let (cfg, map) = prototype_map();
    let v = map.view();
    let vsam = Vsam::new(&cfg).unwrap();
    let (soft, stiff) = vsam.stiffness_range();
    for i in 0..=100 {
        let k = soft * (stiff / soft).powf(i as f64 / 100.0);
        let x = v.roller_for_stiffness(k).unwrap();
        let back = v.zero_deflection_stiffness(x);
        assert!((back / k - 1.0).abs() < 1e-9, "{k}: {back}");
        assert!((x / vsam.roller_for_stiffness(k) - 1.0).abs() < 1e-6);
    }
    assert_eq!(v.roller_for_stiffness(1e9), Some(v.grid.x_min));
    assert_eq!(v.roller_for_stiffness(1e-3), Some(v.grid.x_max));
    assert_eq!(v.roller_for_stiffness(f64::NAN), None);
}

#[test]
fn softest_setting_reaches_the_deflection_limit_safely() {
    let (cfg, map) = prototype_map();
    let vsam = Vsam::new(&cfg).unwrap();
    let lim = cfg.vsam.deflection_limit;
    let (_, x_soft) = vsam.roller_limits();
    assert_eq!(vsam.safe_deflection(x_soft), (lim, Validity::Valid));
    let p = vsam.ldm(x_soft, lim).unwrap();
    assert!(
        p.arc_length < cfg.leaf.length && p.stress < cfg.leaf.yield_strength,
        "{p:?}"
    );
    // The stiffest setting is stress limited well before the hard stop.
    let (x_stiff, _) = vsam.roller_limits();
    let (q, why) = vsam.safe_deflection(x_stiff);
    assert!(q < lim && why == Validity::Overstress, "{q} {why:?}");
    assert!((map.view().safe_deflection(x_stiff) - q).abs() < 1e-12);
}

#[test]
fn file_round_trip_is_bit_identical_and_damage_is_detected() {
    let cfg = ActuatorConfig::paper_prototype();
    let map = TorqueMap::build(
        &cfg,
        BuildOptions {
            nx: 16,
            nq: 12,
            q_max: None,
        },
    )
    .unwrap();
    let bytes = map.to_bytes();
    let back = TorqueMap::from_bytes(&bytes, Some(&cfg)).unwrap();
    assert_eq!(back.to_bytes(), bytes);
    assert_eq!(back, map);
    for cut in [0, 10, 100, bytes.len() / 2, bytes.len() - 1] {
        let e = TorqueMap::from_bytes(&bytes[..cut], None).unwrap_err();
        assert!(matches!(e, MapError::Truncated { .. }), "cut {cut}: {e:?}");
    }
    for at in [20, 200, bytes.len() / 2, bytes.len() - 2] {
        let mut bad = bytes.clone();
        bad[at] ^= 0x40;
        let e = TorqueMap::from_bytes(&bad, None).unwrap_err();
        assert!(
            matches!(e, MapError::Checksum { .. } | MapError::Header { .. }),
            "byte {at}: {e:?}"
        );
    }
    let mut other = cfg;
    other.leaf.thickness *= 1.01;
    assert_eq!(
        TorqueMap::from_bytes(&bytes, Some(&other)).unwrap_err(),
        MapError::ConfigMismatch
    );
    let mut bad = bytes.clone();
    bad[0] = b'X';
    assert_eq!(
        TorqueMap::from_bytes(&bad, None).unwrap_err(),
        MapError::BadMagic
    );
    let msg = format!(
        "{}",
        TorqueMap::from_bytes(&bytes[..100], None).unwrap_err()
    );
    assert!(msg.contains("truncated"), "{msg}");
}

#[test]
fn coefficient_and_node_paths_agree() {
    let (_, map) = prototype_map();
    let (fast, nodes) = (map.view(), map.node_view());
    let mut rng = Rng(99);
    for _ in 0..20000 {
        let x = fast.grid.x_min - 0.001 + (fast.grid.x_max - fast.grid.x_min + 0.002) * rng.next();
        let q = (2.0 * rng.next() - 1.0) * 0.55;
        let (a, b) = (fast.lookup(x, q), nodes.lookup(x, q));
        // Relative 1e-10 plus an absolute floor of 1e-11 of the map scale (k0 ~ 1e3 Nm/rad, tau ~ 1e2 Nm).
        let close = |u: f64, v: f64| (u - v).abs() <= 1e-10 * (u.abs() + v.abs()) + 1e-8;
        assert!(
            close(a.torque, b.torque) && close(a.stiffness, b.stiffness),
            "{x} {q}: {a:?} {b:?}"
        );
        assert!(
            close(a.axial_force, b.axial_force) && a.in_range == b.in_range,
            "{x} {q}: {a:?} {b:?}"
        );
    }
}

#[test]
fn non_finite_inputs_propagate_and_are_out_of_range() {
    let (_, map) = prototype_map();
    for (x, q) in [(f64::NAN, 0.1), (0.05, f64::NAN), (0.05, f64::INFINITY)] {
        let l = map.lookup(x, q);
        assert!(!l.in_range && !l.torque.is_finite(), "{x} {q}: {l:?}");
    }
}
