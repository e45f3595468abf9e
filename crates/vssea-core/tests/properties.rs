//! Property tests (proptest) of the mechanics: symmetry, monotonicity, round trips, rejection.

use proptest::prelude::*;
use std::sync::OnceLock;
use vssea_core::config::FIELDS;
use vssea_core::map::{BuildOptions, TorqueMap};
use vssea_core::mechanism::vsam::{Validity, Vsam};
use vssea_core::ActuatorConfig;

fn vsam() -> &'static Vsam {
    static V: OnceLock<Vsam> = OnceLock::new();
    V.get_or_init(|| Vsam::new(&ActuatorConfig::paper_prototype()).unwrap())
}

fn map() -> &'static TorqueMap {
    static M: OnceLock<TorqueMap> = OnceLock::new();
    M.get_or_init(|| {
        TorqueMap::build(
            &ActuatorConfig::paper_prototype(),
            BuildOptions {
                nx: 64,
                nq: 64,
                q_max: None,
            },
        )
        .unwrap()
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn torque_is_odd_and_loads_even(t in 0.0f64..1.0, q in -0.45f64..0.45) {
        let v = vsam();
        let (lo, hi) = v.roller_limits();
        let x = lo + (hi - lo) * t;
        let (a, b) = (v.ldm(x, q).unwrap(), v.ldm(x, -q).unwrap());
        prop_assert_eq!(a.torque, -b.torque);
        prop_assert_eq!(a.stiffness, b.stiffness);
        prop_assert_eq!(a.axial_force, b.axial_force);
        prop_assert_eq!(a.motor2_torque, b.motor2_torque);
        let (la, lb) = (map().lookup(x, q), map().lookup(x, -q));
        prop_assert_eq!(la.torque, -lb.torque);
        prop_assert_eq!(la.motor2_torque, lb.motor2_torque);
    }

    #[test]
    fn stiffness_decreases_with_roller_position_in_the_valid_region(t1 in 0.0f64..1.0, t2 in 0.0f64..1.0, s in 0.0f64..1.0) {
        let v = vsam();
        let (lo, hi) = v.roller_limits();
        let (x1, x2) = (lo + (hi - lo) * t1.min(t2), lo + (hi - lo) * t1.max(t2));
        let q = s * v.safe_deflection(x1).0.min(v.safe_deflection(x2).0);
        let (p1, p2) = (v.ldm(x1, q).unwrap(), v.ldm(x2, q).unwrap());
        prop_assert!(p1.validity == Validity::Valid && p2.validity == Validity::Valid);
        prop_assert!(p1.stiffness >= p2.stiffness, "{} at {x1} < {} at {x2}, q = {q}", p1.stiffness, p2.stiffness);
    }

    #[test]
    fn inverse_stiffness_round_trip(t in 0.0f64..1.0) {
        let view = map().view();
        let (soft, stiff) = vsam().stiffness_range();
        let k = soft * (stiff / soft).powf(t);
        let x = view.roller_for_stiffness(k).unwrap();
        prop_assert!((view.zero_deflection_stiffness(x) / k - 1.0).abs() < 1e-9);
    }

    #[test]
    fn config_toml_round_trip(idx in 0usize..FIELDS.len(), t in 0.0f64..1.0) {
        let f = &FIELDS[idx];
        let hi = f.max.min(f.min * 10.0 + 1.0);
        let mut v = f.min + (hi - f.min) * t;
        if f.integer { v = v.round().clamp(f.min, f.max); }
        let mut c = ActuatorConfig::paper_prototype();
        prop_assert!(c.set(f.name, v).unwrap());
        let text = c.to_toml_string();
        match c.validate() {
            Ok(()) => prop_assert_eq!(ActuatorConfig::from_toml_str(&text).unwrap(), c),
            Err(_) => prop_assert!(ActuatorConfig::from_toml_str(&text).is_err()),
        }
    }

    #[test]
    fn bad_configs_are_rejected_naming_the_field(idx in 0usize..FIELDS.len(), v in prop_oneof![
        Just(f64::NAN), Just(f64::INFINITY), Just(-1e300), -1e3f64..-1e-9, 1e14f64..1e300]) {
        let f = &FIELDS[idx];
        prop_assume!(!(v >= f.min && v <= f.max));
        let mut c = ActuatorConfig::paper_prototype();
        let err = c.set(f.name, v).unwrap_err();
        let msg = err.to_string();
        prop_assert!(msg.starts_with(f.name), "{}", msg);
        // Through TOML too: the file is parsed, then rejected by validation with the same name.
        let text = ActuatorConfig::paper_prototype().to_toml_string();
        let key = f.name.split('.').nth(1).unwrap();
        let section = f.name.split('.').next().unwrap();
        let mut out = String::new();
        let mut cur = "";
        for line in text.lines() {
            if line.starts_with('[') { cur = line.trim_matches(|c| c == '[' || c == ']'); }
            if cur == section && line.split(' ').next() == Some(key) && v.is_finite() && !f.integer {
                out.push_str(&format!("{key} = {v:e}\n"));
            } else {
                out.push_str(line);
                out.push('\n');
            }
        }
        if v.is_finite() && !f.integer {
            let msg = ActuatorConfig::from_toml_str(&out).unwrap_err().to_string();
            prop_assert!(msg.contains(f.name), "{}", msg);
        }
    }
}
