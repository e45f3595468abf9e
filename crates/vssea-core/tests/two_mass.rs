//! Contract: with a linear spring, the free response of gear and link equals the analytic
//! two-mass solution (undamped, and with the relative damping of the VSAM).
//!
//! With the gear inertia at the output `J_G = N^2 (J_m1 + J_g / N^2)`, the reduced inertia
//! `mu = J_G J_l / (J_G + J_l)`, a relative damping `b` and no other losses, the deflection
//! `q = q_l - q_g` obeys `mu q'' + b q' + k q = 0` and the centre `J_G q_g + J_l q_l` stays put.
//! Tolerances over 2 s (amplitude 0.05 rad): RK4's phase error at 0.1 ms is
//! `~ t w (w h)^4 / 120`, 3e-7 of the amplitude at 985 Nm/rad (w = 182 rad/s).

use vssea_core::plant::dynamics::{Plant, PlantOptions, SpringModel, State};
use vssea_core::ActuatorConfig;

fn config(b_rel: f64) -> ActuatorConfig {
    let mut c = ActuatorConfig::paper_prototype();
    c.vsam.relative_damping = b_rel;
    c.motor1.viscous = 0.0;
    c.gear.viscous = 0.0;
    c.link.viscous = 0.0;
    // No gear loss: the analytic solution has none.
    c.gear.efficiency = 1.0;
    c.gear.backdrive_efficiency = 1.0;
    c
}

fn check(k: f64, b: f64, tol: f64) {
    let cfg = config(b);
    let opts = PlantOptions {
        spring: SpringModel::Linear { stiffness: k },
        ..PlantOptions::default()
    };
    let dt = 1e-3;
    let mut p = Plant::new(&cfg, None, &opts, None, dt, 10).unwrap();
    let q0 = 0.05;
    p.set_state(State::at_rest(&cfg, 0.0, q0, 0.05));
    let n = cfg.gear.ratio;
    let jg = (cfg.motor1.inertia + cfg.gear.inertia / (n * n)) * n * n;
    let jl = cfg.link.inertia;
    let mu = jg * jl / (jg + jl);
    let w0 = (k / mu).sqrt();
    let zeta = b / (2.0 * (k * mu).sqrt());
    let wd = w0 * (1.0 - zeta * zeta).sqrt();
    let mut worst: f64 = 0.0;
    for tick in 1..=2000u64 {
        p.step([0.0, 0.0], 0.0);
        let t = tick as f64 * dt;
        let q = q0 * (-zeta * w0 * t).exp() * ((wd * t).cos() + zeta * w0 / wd * (wd * t).sin());
        let qg = jl * (q0 - q) / (jg + jl);
        let ql = qg + q;
        let s = p.state();
        worst = worst.max((s.q_m1 / n - qg).abs()).max((s.q_l - ql).abs());
    }
    assert!(worst < tol, "k {k} b {b}: worst error {worst:e} rad");
}

#[test]
fn undamped_soft_and_stiff() {
    check(21.0, 0.0, 1e-10);
    check(985.0, 0.0, 5e-8);
}

#[test]
fn with_relative_damping() {
    check(21.0, 1.5, 1e-10);
    check(985.0, 1.5, 5e-8);
}
