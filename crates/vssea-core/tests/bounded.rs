//! Contract: bad input never hangs and never confuses. Every public mechanics and elastica
//! entry point, driven over the whole f64 range (subnormals, +-0, 1e-300, 1e300, NaN, inf),
//! returns a result or a named error, and spends at most its documented number of Carlson
//! duplication steps (counted by the `*_steps` variants: a deterministic proof of the bound,
//! not a wall-clock timeout). The inputs that used to hang or mislead are kept as regressions.

use proptest::prelude::*;
use vssea_core::error::ElasticaError;
use vssea_core::mechanism::carlson;
use vssea_core::mechanism::elastica::{
    contact_state_steps, load_for_deflection, load_for_deflection_steps, roller_contact_steps,
    roller_u_max, tip_load, tip_load_steps, ALPHA_MAX, CONTACT_MAX_STEPS,
    LOAD_FOR_DEFLECTION_MAX_STEPS, TIP_LOAD_MAX_STEPS,
};
use vssea_core::mechanism::vsam::{Vsam, SAFE_DEFLECTION_MAX_STEPS};
use vssea_core::ActuatorConfig;

/// Floats from every part of the range, weighted toward the edges.
fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        3 => any::<f64>(),
        1 => Just(0.0),
        1 => Just(-0.0),
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(f64::MIN_POSITIVE),
        1 => Just(f64::from_bits(1)),
        1 => (1u64..(1 << 52)).prop_map(f64::from_bits),
        1 => Just(1e-300),
        1 => Just(1e300),
        1 => Just(f64::MAX),
        2 => (-330.0f64..310.0).prop_map(|e| 10f64.powf(e)),
        2 => -1.6f64..1.6,
        2 => 0.0f64..1.2,
    ]
}

fn named(e: &ElasticaError) {
    let msg = e.to_string();
    assert!(msg.len() > 20, "{msg}");
    if let ElasticaError::NoConvergence { .. } = e {
        panic!("a solver gave up: {msg}");
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(3000))]

    #[test]
    fn tip_load_is_bounded_everywhere(alpha in any_f64(), beta in any_f64()) {
        let mut steps = 0;
        match tip_load_steps(alpha, beta, &mut steps) {
            Ok(t) => {
                prop_assert!(t.tip_angle.is_finite() && t.x.is_finite() && t.y.is_finite());
                prop_assert!(t.clamp_moment.is_finite() && t.y >= 0.0 && t.x <= 1.0 + 4.0 * f64::EPSILON);
            }
            Err(e) => named(&e),
        }
        prop_assert!(steps <= TIP_LOAD_MAX_STEPS, "{steps}");
    }

    #[test]
    fn load_for_deflection_is_bounded_everywhere(y in any_f64(), beta in any_f64()) {
        let mut steps = 0;
        match load_for_deflection_steps(y, beta, &mut steps) {
            Ok(a) => {
                prop_assert!((0.0..=ALPHA_MAX).contains(&a), "{a}");
                if a >= 1e-6 {
                    let back = tip_load(a, beta).unwrap().y;
                    prop_assert!((back - y).abs() <= 1e-12 * y.max(1e-3), "{y} {beta}: {back}");
                }
            }
            Err(e) => named(&e),
        }
        prop_assert!(steps <= LOAD_FOR_DEFLECTION_MAX_STEPS, "{steps}");
    }

    #[test]
    fn contact_is_bounded_everywhere(u in any_f64()) {
        let (mut s1, mut s2) = (0, 0);
        match (roller_contact_steps(u, &mut s1), contact_state_steps(u, &mut s2)) {
            (Ok(c), Ok(s)) => {
                prop_assert!(c.force.is_finite() && c.angle.is_finite() && c.arc_length >= 1.0 - 4.0 * f64::EPSILON);
                prop_assert!(s.lateral.is_finite() && s.energy.is_finite());
                prop_assert!((c.angle - s.contact.angle).abs() <= 1e-12 * c.angle.max(1e-300));
            }
            (Err(a), Err(b)) => {
                named(&a);
                prop_assert_eq!(a.to_string(), b.to_string());
            }
            other => prop_assert!(false, "{u}: {other:?}"),
        }
        prop_assert!(s1 <= CONTACT_MAX_STEPS && s2 <= CONTACT_MAX_STEPS, "{s1} {s2}");
    }

    #[test]
    fn ldm_and_safe_deflection_are_bounded_everywhere(x in any_f64(), q in any_f64()) {
        let v = Vsam::new(&ActuatorConfig::paper_prototype()).unwrap();
        let mut steps = 0;
        match v.ldm_steps(x, q, &mut steps) {
            Ok(p) => prop_assert!(p.torque.is_finite() && p.stiffness.is_finite() && p.energy.is_finite()),
            Err(e) => named(&e),
        }
        prop_assert!(steps <= CONTACT_MAX_STEPS, "{steps}");
        let mut steps = 0;
        let (qs, _) = v.safe_deflection_steps(x, &mut steps);
        prop_assert!((0.0..=v.config().vsam.deflection_limit).contains(&qs));
        prop_assert!(steps <= SAFE_DEFLECTION_MAX_STEPS, "{steps}");
        // The small deflection model is closed form: finite or NaN/inf only for bad inputs.
        let _ = (v.sdm_torque(x, q), v.sdm_stiffness(x, q), v.sdm_axial_force(x, q));
    }

    #[test]
    fn carlson_is_bounded_everywhere(x in any_f64(), y in any_f64(), z in any_f64()) {
        match carlson::rf_rd(x, y, z) {
            // R_D ~ z^(-3/2) may overflow to +inf for a subnormal z, or underflow to 0 for a
            // huge one: the correctly rounded results. R_F is always representable.
            Ok((rf, rd)) => prop_assert!(rf.is_finite() && rf > 0.0 && rd >= 0.0, "{x} {y} {z}: {rf} {rd}"),
            Err(e) => prop_assert!(e.to_string().contains("outside the allowed range")),
        }
        if let Ok((rf, rd, rdx)) = carlson::rf_rd_rdx(x, y, z) {
            prop_assert!(rf.is_finite() && rf > 0.0 && rd >= 0.0 && rdx >= 0.0);
        }
    }
}

/// The inputs that never returned (no iteration bound in the bracketing loops; NaN in the
/// Carlson duplication) now return a result or a named error, within the bound.
#[test]
fn inputs_that_used_to_hang_return() {
    for y in [1e5, 1e6, 1e15, 1e300, f64::MAX] {
        let mut steps = 0;
        let e = load_for_deflection_steps(y, 0.0, &mut steps).unwrap_err();
        assert!(matches!(e, ElasticaError::Unreachable { .. }), "{y}: {e}");
        let msg = e.to_string();
        assert!(msg.contains("0.99414213562"), "{msg}");
        assert!(steps <= LOAD_FOR_DEFLECTION_MAX_STEPS);
    }
    let mut steps = 0;
    let t = tip_load_steps(5e-324, 0.0, &mut steps).unwrap();
    assert!(t.y >= 0.0 && t.y <= 5e-324 && t.tip_angle.is_finite());
    let a = load_for_deflection(4.65388791e-243, 1.3234449903626064e-103).unwrap();
    assert!((a / (3.0 * 4.65388791e-243) - 1.0).abs() < 1e-15, "{a:e}");
    let a = load_for_deflection(2.2250738585072014e-308, 2.16e-37).unwrap();
    assert!(
        (a / (3.0 * 2.2250738585072014e-308) - 1.0).abs() < 1e-15,
        "{a:e}"
    );
}

/// Messages that contradicted their input: `y = 0.99` is reachable (alpha <= 1e4 bends the
/// tip to 0.9941 at beta = 0), subnormal `y` has a load, and `x_r = 0` is refused with the
/// range it is outside.
#[test]
fn messages_do_not_contradict_the_input() {
    let a = load_for_deflection(0.99, 0.0).unwrap();
    assert!((tip_load(a, 0.0).unwrap().y - 0.99).abs() < 1e-13, "{a}");
    assert!(load_for_deflection(5e-324, 0.0).unwrap() > 0.0);
    let e = load_for_deflection(0.999, 0.0).unwrap_err().to_string();
    assert!(
        e.starts_with("y = 0.999 is outside the allowed range [0, 0.99414213"),
        "{e}"
    );
    let v = Vsam::new(&ActuatorConfig::paper_prototype()).unwrap();
    let e = v.ldm(0.0, 0.1).unwrap_err().to_string();
    assert_eq!(e, "x_r = 0 is outside the allowed range [0.0015, 0.1]");
    let e = tip_load(1.0, 2.0).unwrap_err().to_string();
    assert_eq!(
        e,
        "beta = 2 is outside the allowed range (-1.5707963267948966, 1.5707963267948966)"
    );
    let e = tip_load(-1.0, 0.0).unwrap_err().to_string();
    assert_eq!(e, "alpha = -1 is outside the allowed range [0, 10000]");
    let e = tip_load(f64::NAN, 0.0).unwrap_err().to_string();
    assert_eq!(e, "alpha = NaN is outside the allowed range [0, 10000]");
    assert!(roller_contact_steps(roller_u_max(), &mut 0).is_err());
}

/// Past its peak (beta beyond about 0.5) the deflection falls with the load: the allowed
/// range is up to the peak, and a deflection between y(ALPHA_MAX) and the peak is found on
/// the rising side (the smallest load).
#[test]
fn deflection_peak_bounds_the_range() {
    let beta = 1.0;
    let e = load_for_deflection(0.9, beta).unwrap_err();
    let ElasticaError::Unreachable { y_max, .. } = e else {
        panic!("{e}")
    };
    // The peak found is the peak: no load on a fine grid goes above it.
    let mut top = 0.0f64;
    for k in 0..20000 {
        let a = 1.0 + 9.0 * k as f64 / 20000.0;
        top = top.max(tip_load(a, beta).unwrap().y);
    }
    assert!(y_max >= top && y_max - top < 1e-9, "{y_max} {top}");
    let y = 0.5 * (y_max + tip_load(ALPHA_MAX, beta).unwrap().y);
    let a = load_for_deflection(y, beta).unwrap();
    assert!(
        a < 6.0 && (tip_load(a, beta).unwrap().y - y).abs() < 1e-13,
        "{a}"
    );
}

/// Tiny loads: the closed form agrees with Euler-Bernoulli's linear cantilever
/// (`y = alpha cos(beta) / 3`, tip slope `alpha cos(beta) / 2`, clamp moment `alpha cos(beta)`)
/// and with its second-order correction (the beam-column term `(2/15) alpha^2 sin(beta)
/// cos(beta)`), to 1e-12 relative, down to the smallest loads; the series below
/// `ALPHA_SERIES` and the closed form above it meet without a step.
#[test]
fn tiny_loads_match_linear_theory() {
    use vssea_core::mechanism::elastica::ALPHA_SERIES;
    let rel = |a: f64, b: f64| ((a - b) / b).abs();
    // The example of the report: 4.6e-5 off at 1e-12 before.
    let t = tip_load(1e-12, 0.3).unwrap();
    assert!(
        rel(t.y, 1e-12 * 0.3f64.cos() / 3.0) < 1e-12,
        "{:e}",
        rel(t.y, 1e-12 * 0.3f64.cos() / 3.0)
    );
    let mut worst = 0.0f64;
    for &beta in &[-1.5, -1.0, -0.3, 0.0, 0.1, 0.3, 0.6, 1.0, 1.3, 1.5] {
        let (sb, cb) = f64::sin_cos(beta);
        for k in 0..=120 {
            let alpha = 10f64.powf(-300.0 + 2.5 * k as f64);
            if alpha > 1e-5 {
                break;
            }
            let t = tip_load(alpha, beta).unwrap();
            let a2 = alpha * alpha;
            // Third-order terms are O(alpha^2) relative: below 1e-10 * 0.3 here.
            let tol = 1e-13 + 0.3 * a2;
            let y = alpha * cb / 3.0 + a2 * sb * cb * 2.0 / 15.0;
            let angle = alpha * cb / 2.0 + a2 * sb * cb * 5.0 / 24.0;
            let moment = alpha * cb + a2 * sb * cb / 3.0;
            for (what, got, want) in [
                ("y", t.y, y),
                ("tip_angle", t.tip_angle, angle),
                ("clamp_moment", t.clamp_moment, moment),
            ] {
                let e = rel(got, want);
                assert!(e <= tol, "tip_load({alpha:e}, {beta}).{what} = {got:e}, linear theory {want:e}, error {e:e}");
                if alpha >= ALPHA_SERIES {
                    worst = worst.max(e / tol);
                }
            }
            let dx = (t.x - (1.0 - a2 * cb * cb / 15.0)).abs();
            assert!(dx <= 4e-16, "tip_load({alpha:e}, {beta}).x: {dx:e}");
        }
        // No step between the series and the closed form.
        let below = tip_load(ALPHA_SERIES * (1.0 - 1e-15), beta).unwrap();
        let above = tip_load(ALPHA_SERIES, beta).unwrap();
        assert!(
            rel(above.y, below.y) < 1e-14 && rel(above.tip_angle, below.tip_angle) < 1e-14,
            "{beta}: {below:?} {above:?}"
        );
    }
    println!("worst error of the closed form over its tolerance: {worst:e}");
    // The inverse follows.
    for &beta in &[-1.0, 0.0, 0.3, 1.2] {
        for &y in &[1e-300, 1e-20, 1e-9, 1e-6] {
            let a = load_for_deflection(y, beta).unwrap();
            let lin = 3.0 * y / f64::cos(beta);
            assert!(rel(a, lin) < 1e-12 + lin, "{y} {beta}: {a:e} vs {lin:e}");
        }
    }
}
