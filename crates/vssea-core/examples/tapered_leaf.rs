//! The leaf shape as a design lever (paper Sec. V: "stiffness characteristic can be tuned using
//! the different number, material, and shape of leaf springs"): the prototype's uniform leaf
//! against tapered ones, solved by the shooting solver (`mechanism::leaf`).
//!
//! For each leaf: the zero-deflection stiffness range over the prototype's roller travel, the
//! leaf's mass, and at stiffness settings spaced evenly in log stiffness the roller position, the
//! safe deflection (stress at yield, roller off the leaf, torque peak or the 25 deg hard stop),
//! what limits it, and the spring torque there (the peak safe torque); a setting beyond the
//! travel is taken at the end stop (its own stiffness is printed). The "matched" rows move
//! the rollers' end stops so that the tapered leaf spans the prototype's 21 - 985 Nm/rad.
//!
//! Run: `cargo run --release -p vssea-core --example tapered_leaf`.

use vssea_core::mechanism::profile::LeafProfile;
use vssea_core::mechanism::vsam::{Validity, Vsam};
use vssea_core::ActuatorConfig;

/// Spring steel density, kg/m^3 (51CrV4, EN 10083-3: 7.85 t/m^3; docs/catalogue.md section 6).
const STEEL_DENSITY: f64 = 7850.0;

fn report(name: &str, cfg: &ActuatorConfig, settings: &[f64]) {
    let vsam = Vsam::new(cfg).expect("a valid configuration");
    let (soft, stiff) = vsam.stiffness_range();
    let (lo, hi) = vsam.roller_limits();
    let mass = cfg.leaf.count as f64 * cfg.leaf.volume() * STEEL_DENSITY;
    println!(
        "\n{name}: stiffness {soft:.1} - {stiff:.1} Nm/rad over x_r = {:.2} - {:.2} mm, \
         leaves {:.1} g",
        1e3 * lo,
        1e3 * hi,
        1e3 * mass
    );
    println!("  k0 [Nm/rad]  x_r [mm]  safe q [deg]  limited by                  peak safe torque [Nm]  energy [J]");
    for &k in settings {
        // On the travel (an end stop where the setting is beyond it: its k0 is then printed).
        let x = vsam.roller_for_stiffness(k).clamp(lo, hi);
        let k = vsam.zero_deflection_stiffness(x);
        let (q, why) = vsam.safe_deflection(x);
        let p = vsam.ldm(x, q).expect("the safe deflection is solvable");
        let limit = match why {
            Validity::Valid => "hard stop (25 deg)",
            v => v.reason(),
        };
        println!(
            "  {k:10.1}  {:8.2}  {:12.2}  {limit:26}  {:21.2}  {:10.3}",
            1e3 * x,
            q.to_degrees(),
            p.torque,
            p.energy
        );
    }
}

fn main() {
    let uniform = ActuatorConfig::paper_prototype();
    let taper = |width_tip: f64, thickness_tip: f64| {
        let mut c = uniform;
        c.leaf.profile = LeafProfile::Tapered {
            width_tip,
            thickness_tip,
        };
        c.validate().expect("a valid taper");
        c
    };
    // Same roller travel: the thinner tip softens every setting, most the soft ones.
    let thickness = taper(0.009, 0.001);
    let width = taper(0.0045, 0.0015);
    // The thickness taper with its end stops moved to span 21 - 985 Nm/rad again.
    let mut matched = thickness;
    let v = Vsam::new(&thickness).unwrap();
    matched.rollers.min = v.roller_for_stiffness(985.0);
    matched.rollers.max = v.roller_for_stiffness(21.0);
    matched
        .validate()
        .expect("the matched travel fits the leaf");
    let settings: Vec<f64> = (0..6)
        .map(|k| 21.0 * (985.0f64 / 21.0).powf(k as f64 / 5.0))
        .collect();
    report("uniform 9 x 1.5 mm (the prototype)", &uniform, &settings);
    report(
        "thickness taper 1.5 -> 1.0 mm, same travel",
        &thickness,
        &settings,
    );
    report(
        "thickness taper 1.5 -> 1.0 mm, travel matched to 21 - 985",
        &matched,
        &settings,
    );
    report("width taper 9 -> 4.5 mm, same travel", &width, &settings);
}
