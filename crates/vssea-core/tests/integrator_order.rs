//! Contract: the integrator is fourth order. Halving the RK4 step divides the error by ~16.
//!
//! A smooth, nonlinear, damped run of all three bodies (small deflection model with the
//! rollers free, a constant motor-1 current): the state after 0.2 s with 2, 4 and 8 substeps
//! per 1 ms tick against 256 substeps.

use vssea_core::plant::dynamics::{Plant, PlantOptions, SpringModel, State};
use vssea_core::ActuatorConfig;

fn final_state(substeps: u32) -> [f64; 6] {
    let mut cfg = ActuatorConfig::paper_prototype();
    // An ideal screw and gear: their losses' regularised sign has a knee near zero speed that
    // the coarsest step here (0.5 ms) does not resolve.
    cfg.ball_screw.efficiency = 1.0;
    cfg.ball_screw.backdrive_efficiency = 1.0;
    cfg.gear.efficiency = 1.0;
    cfg.gear.backdrive_efficiency = 1.0;
    let opts = PlantOptions {
        spring: SpringModel::SmallDeflection,
        ..PlantOptions::default()
    };
    let mut p = Plant::new(&cfg, None, &opts, None, 1e-3, substeps).unwrap();
    p.set_state(State::at_rest(&cfg, 0.0, 0.08, 0.03));
    for _ in 0..200 {
        p.step([1.0, 0.0], 0.5);
    }
    let s = p.state();
    [
        s.q_m1 / cfg.gear.ratio,
        s.w_m1 / cfg.gear.ratio,
        s.q_l,
        s.w_l,
        s.q_m2,
        s.w_m2,
    ]
}

fn error(a: &[f64; 6], b: &[f64; 6], scale: &[f64; 6]) -> f64 {
    (0..6)
        .map(|i| ((a[i] - b[i]) / scale[i]).abs())
        .fold(0.0, f64::max)
}

#[test]
fn step_halving_shows_fourth_order() {
    let reference = final_state(256);
    let scale = reference.map(|v| v.abs().max(1e-3));
    let e: Vec<f64> = [2, 4, 8]
        .iter()
        .map(|&n| error(&final_state(n), &reference, &scale))
        .collect();
    let r1 = e[0] / e[1];
    let r2 = e[1] / e[2];
    assert!(
        (12.0..20.0).contains(&r1) && (12.0..20.0).contains(&r2),
        "errors {e:?}, ratios {r1} {r2}"
    );
}
