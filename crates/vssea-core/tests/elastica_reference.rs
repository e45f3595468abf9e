//! Contract: the elastica solvers agree with an independent 30-digit reference.
//!
//! The reference (`tests/reference/elastica_reference.json` at the repository root) is made by
//! `tests/reference/make_elastica_reference.py`: mpmath quadrature of Eqs. 5-7 with the endpoint
//! singularity removed by substitution, cross-checked against a Taylor-series ODE shooting
//! solver that never uses the first integral. It shares no code or formula with the Carlson
//! closed form used here.

use serde_json::Value;
use vssea_core::mechanism::elastica::{
    contact_state, load_for_deflection, roller_contact, roller_u_max, tip_load,
};

const TOL: f64 = 1e-11;

fn reference() -> Value {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/reference/elastica_reference.json"
    );
    serde_json::from_str(&std::fs::read_to_string(path).expect("reference file")).expect("json")
}

fn num(v: &Value, key: &str) -> f64 {
    // Inputs are the shortest decimal form of a double; outputs have 28 digits.
    v[key]
        .as_str()
        .unwrap_or_else(|| panic!("{key}"))
        .parse()
        .unwrap()
}

fn check(what: &str, got: f64, want: f64, worst: &mut f64) {
    let err = (got - want).abs() / want.abs().max(1.0);
    *worst = worst.max(err);
    assert!(
        err <= TOL,
        "{what}: got {got:e}, reference {want:e}, error {err:e}"
    );
}

#[test]
fn tip_load_matches_reference() {
    let r = reference();
    let pts = r["tip_load"]["points"].as_array().unwrap();
    assert!(pts.len() >= 100);
    let mut worst = 0.0f64;
    for p in pts {
        let (a, b) = (num(p, "alpha"), num(p, "beta"));
        let t = tip_load(a, b).unwrap();
        let id = format!("tip_load({a}, {b})");
        check(
            &format!("{id}.tip_angle"),
            t.tip_angle,
            num(p, "tip_angle"),
            &mut worst,
        );
        check(&format!("{id}.x"), t.x, num(p, "x"), &mut worst);
        check(&format!("{id}.y"), t.y, num(p, "y"), &mut worst);
        check(
            &format!("{id}.clamp_moment"),
            t.clamp_moment,
            num(p, "clamp_moment"),
            &mut worst,
        );
    }
    println!("tip_load: {} points, worst error {worst:e}", pts.len());
}

#[test]
fn load_for_deflection_matches_reference() {
    let r = reference();
    let pts = r["load_for_deflection"]["points"].as_array().unwrap();
    let mut worst = 0.0f64;
    for p in pts {
        let (y, b) = (num(p, "y"), num(p, "beta"));
        let a = load_for_deflection(y, b).unwrap();
        check(
            &format!("load_for_deflection({y}, {b})"),
            a,
            num(p, "alpha"),
            &mut worst,
        );
    }
    println!(
        "load_for_deflection: {} points, worst error {worst:e}",
        pts.len()
    );
}

#[test]
fn roller_contact_matches_reference() {
    let r = reference();
    let rc = &r["roller_contact"];
    let pts = rc["points"].as_array().unwrap();
    let mut worst = 0.0f64;
    for p in pts {
        let u = num(p, "u");
        let c = roller_contact(u).unwrap();
        let id = format!("roller_contact({u})");
        check(&format!("{id}.force"), c.force, num(p, "force"), &mut worst);
        check(&format!("{id}.angle"), c.angle, num(p, "angle"), &mut worst);
        check(
            &format!("{id}.arc_length"),
            c.arc_length,
            num(p, "arc_length"),
            &mut worst,
        );
        let e = contact_state(u).unwrap().energy;
        check(&format!("{id}.energy"), e, num(p, "energy"), &mut worst);
    }
    check("u_max", roller_u_max(), num(rc, "u_max"), &mut worst);
    println!(
        "roller_contact: {} points, worst error {worst:e}",
        pts.len()
    );
}

#[test]
fn out_of_range_inputs_are_errors_not_nan() {
    assert!(tip_load(-1.0, 0.0).is_err());
    assert!(tip_load(f64::NAN, 0.0).is_err());
    assert!(tip_load(1.0, 2.0).is_err());
    assert!(roller_contact(roller_u_max()).is_err());
    assert!(roller_contact(-0.1).is_err());
    assert!(load_for_deflection(1.5, 0.0).is_err());
    let msg = format!("{}", tip_load(-1.0, 0.0).unwrap_err());
    assert!(msg.contains("alpha = -1"), "{msg}");
}

#[test]
fn tiny_and_huge_inputs_converge() {
    // Found by hypothesis: u = 2e-193 used to exhaust the bracket search.
    for &u in &[1e-300, 2.2e-193, 1e-100, 1e-20, 1e-10] {
        let c = roller_contact(u).unwrap();
        assert!((c.angle / (1.5 * u) - 1.0).abs() < 1e-12, "{u}: {c:?}");
        assert!((c.force / (3.0 * u) - 1.0).abs() < 1e-12, "{u}: {c:?}");
    }
    for &a in &[1e-300, 1e-100, 1e-10, 1e3, 1e4] {
        let t = tip_load(a, 0.1).unwrap();
        assert!(t.y.is_finite() && t.tip_angle.is_finite(), "{a}: {t:?}");
    }
    let t = tip_load(1e-100, 0.0).unwrap();
    assert!((t.y / (1e-100 / 3.0) - 1.0).abs() < 1e-12, "{t:?}");
}
