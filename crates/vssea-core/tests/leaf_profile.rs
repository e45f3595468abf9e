//! Contract: leaves of any profile. The configuration's `[leaf.profile]` (TOML, validation),
//! the shooting solver without allocation, and the torque map built from it against the direct
//! model. The solver's physics is checked in `mechanism/leaf.rs` (closed form on uniform
//! leaves, energy derivatives) and against an independent scipy solve in
//! `tests/test_leaf_profile.py`.

// A global allocator can only be written with `unsafe`; it forwards to `System`.
#![allow(unsafe_code)]

use common::watched;
use vssea_core::config::ActuatorConfig;
use vssea_core::map::{BuildOptions, TorqueMap};
use vssea_core::mechanism::leaf::LeafSolver;
use vssea_core::mechanism::profile::{LeafProfile, ProfileKind};
use vssea_core::mechanism::vsam::{Validity, Vsam};
use vssea_core::ConfigError;

mod common;

#[global_allocator]
static GLOBAL: common::Counting = common::Counting;

fn tapered() -> ActuatorConfig {
    let mut c = ActuatorConfig::paper_prototype();
    c.leaf.profile = LeafProfile::Tapered {
        width_tip: 0.009,
        thickness_tip: 0.001,
    };
    c.validate().unwrap();
    c
}

fn stepped() -> ActuatorConfig {
    let mut c = ActuatorConfig::paper_prototype();
    c.leaf.profile = LeafProfile::from_parts(
        ProfileKind::Stepped,
        None,
        None,
        Some(&[0.03, 0.05]),
        Some(&[0.009, 0.009]),
        Some(&[0.0018, 0.0016]),
        None,
        None,
    )
    .unwrap();
    c.validate().unwrap();
    c
}

fn table() -> ActuatorConfig {
    let mut c = ActuatorConfig::paper_prototype();
    let (e, w) = (c.leaf.youngs_modulus, c.leaf.width);
    let s = [0.0, 0.025, 0.05, 0.075, 0.1];
    let t = [0.0016, 0.00155, 0.0015, 0.0014, 0.0012];
    let ei: Vec<f64> = t.iter().map(|t| e * w * t * t * t / 12.0).collect();
    c.leaf.profile = LeafProfile::from_parts(
        ProfileKind::Table,
        None,
        None,
        None,
        None,
        Some(&t),
        Some(&s),
        Some(&ei),
    )
    .unwrap();
    c.validate().unwrap();
    c
}

#[test]
fn uniform_configs_write_no_profile_and_old_files_read_as_uniform() {
    let c = ActuatorConfig::paper_prototype();
    let text = c.to_toml_string();
    assert!(!text.contains("profile"), "{text}");
    assert_eq!(
        ActuatorConfig::from_toml_str(&text).unwrap().leaf.profile,
        LeafProfile::Uniform
    );
    // An explicit uniform section is accepted too, and the same configuration.
    let explicit = text.replacen("[vsam]", "[leaf.profile]\nkind = \"uniform\"\n\n[vsam]", 1);
    assert_eq!(ActuatorConfig::from_toml_str(&explicit).unwrap(), c);
}

#[test]
fn every_profile_kind_round_trips_through_toml() {
    for c in [tapered(), stepped(), table()] {
        let text = c.to_toml_string();
        assert!(text.contains("[leaf.profile]"), "{text}");
        assert_eq!(ActuatorConfig::from_toml_str(&text).unwrap(), c, "{text}");
    }
}

#[test]
fn bad_profiles_are_named_errors() {
    let base = ActuatorConfig::paper_prototype().to_toml_string();
    let with =
        |section: &str| base.replacen("[vsam]", &format!("[leaf.profile]\n{section}\n\n[vsam]"), 1);
    let err = |section: &str| {
        format!(
            "{}",
            ActuatorConfig::from_toml_str(&with(section)).unwrap_err()
        )
    };
    let cases = [
        ("kind = \"tapered\"\nwidth_tip = 0.009", "needs leaf.profile.thickness_tip"),
        (
            "kind = \"tapered\"\nwidth_tip = 0.009\nthickness_tip = 0.001\ns = [0.0]",
            "leaf.profile.s is not used by kind \"tapered\"",
        ),
        ("kind = \"conical\"", "conical"),
        ("kind = \"tapered\"\nwidth_tip = 0.009\nthickness_tip = 0.001\ncolour = 1", "colour"),
        (
            "kind = \"tapered\"\nwidth_tip = 0.009\nthickness_tip = 0.2",
            "leaf.profile.thickness_tip = 0.2 is outside the allowed range",
        ),
        (
            "kind = \"stepped\"\nend = [0.05, 0.03]\nwidth = [0.009, 0.009]\nthickness = [0.002, 0.002]",
            "leaf.profile.end = 0.03 must be > the previous end",
        ),
        (
            "kind = \"stepped\"\nend = [0.05]\nwidth = [0.009, 0.009]\nthickness = [0.002]",
            "leaf.profile.width = 2 must be a list as long as leaf.profile.end = 1",
        ),
        (
            "kind = \"stepped\"\nend = [0.1]\nwidth = [0.009]\nthickness = [0.002]",
            "leaf.profile.end = 0.1 must be < leaf.length = 0.1",
        ),
        (
            "kind = \"table\"\ns = [0.0, 0.1]\nrigidity = [0.5, -0.2]\nthickness = [0.0015, 0.001]",
            "leaf.profile.rigidity = -0.2 is outside the allowed range",
        ),
        (
            "kind = \"table\"\ns = [0.01, 0.1]\nrigidity = [0.5, 0.2]\nthickness = [0.0015, 0.001]",
            "leaf.profile.s (first node) = 0.01 must be = the clamp = 0",
        ),
    ];
    for (section, want) in cases {
        let e = err(section);
        assert!(e.contains(want), "{section:?}: {e}");
    }
    let many: Vec<String> = (0..40).map(|k| format!("{}", k as f64 * 0.0025)).collect();
    let e = err(&format!(
        "kind = \"table\"\ns = [{0}]\nrigidity = [{0}]\nthickness = [{0}]",
        many.join(", ")
    ));
    assert!(e.contains("more than 32 values"), "{e}");
    // Through the API: the error names the field.
    let mut c = ActuatorConfig::paper_prototype();
    c.leaf.profile = LeafProfile::Tapered {
        width_tip: f64::NAN,
        thickness_tip: 0.001,
    };
    assert!(matches!(
        c.validate(),
        Err(ConfigError::OutOfRange {
            field: "leaf.profile.width_tip",
            ..
        })
    ));
}

#[test]
fn the_shooting_solve_allocates_nothing() {
    let c = tapered();
    let solver = LeafSolver::new(&c.leaf);
    let vsam = Vsam::new(&c).unwrap();
    // The closed form's start tables (std) are built on first use, once per process.
    solver.contact(0.05, 0.01, None).unwrap();
    let (res, n) = watched(|| {
        let mut acc = 0.0;
        for k in 0..50 {
            let y = 0.0005 * k as f64;
            acc += solver.contact(0.05, y, None).unwrap().lateral;
            acc += vsam.ldm(0.06, 0.005 * k as f64).unwrap().torque;
        }
        acc
    });
    assert!(res.is_finite());
    assert_eq!(n, 0, "the shooting solve allocated {n} times");
}

/// Off-grid lookups of a map of a non-uniform leaf reproduce the direct model within the 1e-5
/// the uniform leaf's maps meet (`torque_map.rs`; 128 x 128 here to keep the debug build's run
/// short: the error falls as h^4, ~1e-8 torque and ~3e-7 axial force at 256 x 256); the map's
/// q = 0 row is the profile's small-deflection stiffness; the map file keeps the profile.
#[test]
fn maps_of_profiled_leaves_match_the_direct_model() {
    for (name, cfg) in [
        ("tapered", tapered()),
        ("stepped", stepped()),
        ("table", table()),
    ] {
        let vsam = Vsam::new(&cfg).unwrap();
        assert!(vsam.is_shooting());
        let opts = BuildOptions {
            nx: 128,
            nq: 128,
            q_max: None,
        };
        let map = TorqueMap::build(&cfg, opts).unwrap();
        let view = map.view();
        let (lo, hi) = vsam.roller_limits();
        let mut s = 0x2545_f491_4f6c_dd1d_u64;
        let mut next = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let (mut wt, mut wk, mut wa, mut n) = (0.0f64, 0.0f64, 0.0f64, 0);
        while n < 1000 {
            let x = lo + (hi - lo) * next();
            let q = (2.0 * next() - 1.0) * view.safe_deflection(x);
            let p = vsam.ldm(x, q).unwrap();
            if p.validity != Validity::Valid || q == 0.0 {
                continue;
            }
            n += 1;
            let l = view.lookup(x, q);
            wt = wt.max((l.torque / p.torque - 1.0).abs());
            wk = wk.max((l.stiffness / p.stiffness - 1.0).abs());
            wa = wa.max((l.axial_force / p.axial_force - 1.0).abs());
        }
        println!("{name}: worst relative error torque {wt:e}, stiffness {wk:e}, axial {wa:e}");
        // The axial force is the x-derivative of the map's energy (the energy-consistent
        // map), one derivative more than the torque: 1.1e-5 for the tapered leaf at this
        // 128 x 128 grid (the uniform default 256 x 256 holds 1e-5, tests/torque_map.rs).
        assert!(
            wt < 1e-5 && wk < 1e-5 && wa < 2e-5,
            "{name}: {wt:e} {wk:e} {wa:e}"
        );
        for k in 0..20 {
            let x = lo + (hi - lo) * k as f64 / 19.0;
            let k0 = vsam.zero_deflection_stiffness(x);
            let got = view.zero_deflection_stiffness(x);
            assert!((got / k0 - 1.0).abs() < 1e-6, "{name} {x}: {got} vs {k0}");
            let back = vsam.roller_for_stiffness(k0);
            assert!((back / x - 1.0).abs() < 1e-13, "{name}: {back} vs {x}");
        }
        let back = TorqueMap::from_bytes(&map.to_bytes(), Some(&cfg)).unwrap();
        assert_eq!(back.config().leaf.profile, cfg.leaf.profile);
        assert_eq!(back, map);
    }
}

/// The stiffness loop's inverse table against the exact inverse of the profile's
/// zero-deflection stiffness, and its slope against differences.
#[test]
fn the_stiffness_inverse_table_matches_the_exact_inverse() {
    for (name, cfg, tol) in [
        ("tapered", tapered(), 1e-9),
        ("stepped", stepped(), 1e-8),
        ("table", table(), 1e-8),
    ] {
        let vsam = Vsam::new(&cfg).unwrap();
        let inv = vsam.stiffness_inverse();
        let (soft, stiff) = vsam.stiffness_range();
        let mut worst = 0.0f64;
        for k in 0..=997 {
            let kk = soft * (stiff / soft).powf(k as f64 / 997.0);
            let (x, dx) = inv.roller(kk);
            let exact = vsam.roller_for_stiffness(kk);
            worst = worst.max((x / exact - 1.0).abs());
            let h = 1e-6 * kk;
            let fd =
                (vsam.roller_for_stiffness(kk + h) - vsam.roller_for_stiffness(kk - h)) / (2.0 * h);
            assert!((dx / fd - 1.0).abs() < 1e-4, "{name} {kk}: {dx} vs {fd}");
        }
        println!("{name}: worst relative error of the inverse table {worst:e}");
        assert!(worst < tol, "{name}: {worst:e}");
        // Beyond the range: the ends of the travel, no rate.
        let (lo, hi) = vsam.roller_limits();
        assert_eq!(inv.roller(stiff * 2.0), (lo, 0.0));
        assert_eq!(inv.roller(soft / 2.0).1, 0.0);
        assert!((inv.roller(soft / 2.0).0 / hi - 1.0).abs() < 1e-15);
        assert!(inv.roller(f64::NAN).0.is_nan());
    }
}

/// A closed-loop run with a tapered leaf's map: the stiffness loop sets the rollers where the
/// leaf has the commanded zero-deflection stiffness (not where a uniform leaf would).
#[test]
fn the_stiffness_loop_reaches_the_profile_stiffness() {
    use vssea_core::control::profile::Profile;
    use vssea_core::control::Mode;
    use vssea_core::plant::dynamics::SpringModel;
    use vssea_core::sim::{run, Channel};
    let cfg = tapered();
    let map = TorqueMap::build(
        &cfg,
        BuildOptions {
            nx: 32,
            nq: 16,
            q_max: None,
        },
    )
    .unwrap();
    let mut sc = vssea_core::sim::Scenario::new(&cfg, Mode::GearPosition, 1.5);
    sc.plant.spring = SpringModel::Map;
    sc.stiffness = Profile::Constant(200.0);
    let rec = run(&cfg, Some(&map), &sc).unwrap();
    let k0 = *rec.get(Channel::StiffnessZero).last().unwrap();
    let x = *rec.get(Channel::Roller).last().unwrap();
    let vsam = Vsam::new(&cfg).unwrap();
    assert!((k0 / 200.0 - 1.0).abs() < 2e-3, "{k0} at x_r = {x}");
    assert!(
        (x / vsam.roller_for_stiffness(200.0) - 1.0).abs() < 1e-3,
        "{x}"
    );
    // The uniform leaf of the same clamp section would sit elsewhere.
    let uniform = Vsam::new(&ActuatorConfig::paper_prototype()).unwrap();
    assert!((x / uniform.roller_for_stiffness(200.0) - 1.0).abs() > 0.02);
    // The small deflection spring is of uniform leaves: a named error, not a wrong answer.
    sc.plant.spring = SpringModel::SmallDeflection;
    let e = run(&cfg, None, &sc).unwrap_err();
    assert!(format!("{e}").contains("uniform leaves"), "{e}");
}

/// The loop's side of a profiled leaf: the stiffness loop's roller reference from the inverse
/// table allocates nothing, and a simulated run (controller, plant on the tapered map) neither.
#[test]
fn the_loop_with_a_profiled_leaf_allocates_nothing() {
    use vssea_core::control::profile::{Profile, Sample};
    use vssea_core::control::{ActuatorController, ControllerConfig, Mode};
    use vssea_core::plant::dynamics::SpringModel;
    use vssea_core::sim::{run_into, Scenario, CHANNELS};
    let cfg = tapered();
    let ctl = ActuatorController::new(
        &cfg,
        &ControllerConfig::paper(&cfg, Mode::GearPosition),
        1e-3,
    )
    .unwrap();
    let (sum, n) = watched(|| {
        (0..1000)
            .map(|k| {
                let x = ctl.roller_for_stiffness(Sample {
                    value: 21.0 + k as f64,
                    rate: 10.0,
                });
                x.value + x.rate
            })
            .sum::<f64>()
    });
    assert!(sum.is_finite());
    assert_eq!(n, 0, "the stiffness loop allocated {n} times");
    let map = TorqueMap::build(
        &cfg,
        BuildOptions {
            nx: 16,
            nq: 16,
            q_max: None,
        },
    )
    .unwrap();
    let mut sc = Scenario::new(&cfg, Mode::GearPosition, 0.2);
    sc.plant.spring = SpringModel::Map;
    sc.stiffness = Profile::Ramp {
        start: 0.0,
        end: 0.2,
        from: 50.0,
        to: 500.0,
    };
    let mut buf = vec![0.0; CHANNELS.len() * sc.ticks()];
    let view = map.view();
    let (res, n) = watched(|| run_into(&cfg, Some(view), &sc, &mut buf).map(|s| s.ticks));
    assert_eq!(res.unwrap(), sc.ticks());
    assert_eq!(n, 0, "the simulated loop allocated {n} times");
}
