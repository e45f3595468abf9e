//! Contract: with friction and damping off and no input, the plant conserves energy.
//!
//! Spring model: the small deflection model with its exact potential
//! `U = 12 n E I r^2 (1 - cos(q/2)) / x_r^3` (torque `dU/dq`, axial force `-dU/dx_r`), so the
//! three bodies exchange energy through the spring and the ball screw and nothing else. The
//! rollers are free (motor 2 off), so the leaves push them toward the soft end during the run;
//! the amplitude is chosen so that they stay off the end stops for the 10 s.

use vssea_core::control::{Mode, Motor2Mode};
use vssea_core::plant::dynamics::SpringModel;
use vssea_core::sim::{run, Channel, Initial, Scenario};
use vssea_core::ActuatorConfig;

fn lossless() -> ActuatorConfig {
    let mut c = ActuatorConfig::paper_prototype();
    c.vsam.relative_damping = 0.0;
    c.vsam.relative_friction = 0.0;
    c.motor1.viscous = 0.0;
    c.motor1.coulomb = 0.0;
    c.gear.viscous = 0.0;
    c.link.viscous = 0.0;
    c.link.coulomb = 0.0;
    c.motor2.viscous = 0.0;
    c.motor2.coulomb = 0.0;
    c.ball_screw.efficiency = 1.0;
    c.ball_screw.backdrive_efficiency = 1.0;
    c.gear.efficiency = 1.0;
    c.gear.backdrive_efficiency = 1.0;
    c
}

#[test]
fn total_energy_is_conserved_to_1e_8_over_10_s() {
    let cfg = lossless();
    let mut sc = Scenario::new(&cfg, Mode::Off, 10.0);
    sc.controller.motor2_mode = Motor2Mode::Off;
    sc.plant.spring = SpringModel::SmallDeflection;
    sc.initial = Initial {
        gear: 0.0,
        link: 0.005,
        roller: Some(0.04),
    };
    let rec = run(&cfg, None, &sc).unwrap();
    let (ke, ue, ce) = (
        rec.get(Channel::KineticEnergy),
        rec.get(Channel::SpringEnergy),
        rec.get(Channel::ContactEnergy),
    );
    let e0 = ke[0] + ue[0] + ce[0];
    let mut worst: f64 = 0.0;
    for k in 0..rec.ticks {
        worst = worst.max(((ke[k] + ue[k] + ce[k]) - e0).abs() / e0);
    }
    assert!(worst < 1e-8, "relative energy drift {worst:e}");
    // The energy really moved between the bodies and the rollers really travelled.
    let kmax = ke.iter().cloned().fold(0.0, f64::max);
    assert!(kmax > 0.5 * e0, "{kmax} {e0}");
    let x = rec.get(Channel::Roller);
    assert!(
        x[rec.ticks - 1] - x[0] > 1e-3,
        "rollers moved {:e} m",
        x[rec.ticks - 1] - x[0]
    );
    assert!(
        x.iter().all(|&x| x < cfg.rollers.max),
        "rollers must stay off the end stop"
    );
    assert_eq!(
        rec.get(Channel::ContactEnergy)
            .iter()
            .cloned()
            .fold(0.0, f64::max),
        0.0
    );
}

#[test]
fn angular_momentum_of_gear_and_link_is_conserved() {
    let cfg = lossless();
    let mut sc = Scenario::new(&cfg, Mode::Off, 2.0);
    sc.controller.motor2_mode = Motor2Mode::Off;
    sc.plant.spring = SpringModel::SmallDeflection;
    sc.initial = Initial {
        gear: 0.1,
        link: 0.15,
        roller: Some(0.06),
    };
    let rec = run(&cfg, None, &sc).unwrap();
    let n = cfg.gear.ratio;
    let jg = (cfg.motor1.inertia + cfg.gear.inertia / (n * n)) * n * n;
    let (wg, wl) = (rec.get(Channel::GearSpeed), rec.get(Channel::LinkSpeed));
    for k in 0..rec.ticks {
        let l = jg * wg[k] + cfg.link.inertia * wl[k];
        assert!(l.abs() < 1e-12, "tick {k}: {l:e}");
    }
}

#[test]
fn losses_only_remove_energy() {
    // The prototype's damping and screw losses, motor 2 off: E(t) - E(0) <= 0, strictly
    // decreasing on average, and the SDM's energy bookkeeping closes.
    let cfg = ActuatorConfig::paper_prototype();
    let mut sc = Scenario::new(&cfg, Mode::Off, 2.0);
    sc.controller.motor2_mode = Motor2Mode::Off;
    sc.plant.spring = SpringModel::SmallDeflection;
    sc.initial = Initial {
        gear: 0.0,
        link: 0.1,
        roller: Some(0.05),
    };
    let rec = run(&cfg, None, &sc).unwrap();
    let (ke, ue) = (
        rec.get(Channel::KineticEnergy),
        rec.get(Channel::SpringEnergy),
    );
    let e0 = ke[0] + ue[0];
    let mut prev = e0;
    for k in (0..rec.ticks).step_by(10) {
        let e = ke[k] + ue[k];
        assert!(
            e <= prev * (1.0 + 1e-12),
            "energy rose at tick {k}: {prev} -> {e}"
        );
        prev = e;
    }
    assert!(prev < 0.5 * e0);
}

/// The torque map's spring: torque and axial force are the derivatives of one tabulated
/// energy, so a free, undamped run exchanges energy between the bodies, the leaves and the
/// rollers without drift: to 1e-10 over 10 s at the default step (1 ms, 10 RK4 substeps), with
/// the rollers travelling 19 mm through 75 cells of the map and the link through many of its
/// deflection cells. What is left is RK4's own error: 20 substeps divide it by ~16.
#[test]
fn map_spring_conserves_energy_to_1e_10_over_10_s() {
    use vssea_core::map::{BuildOptions, TorqueMap};
    let cfg = lossless();
    let map = TorqueMap::build(&cfg, BuildOptions::default()).unwrap();
    let drift = |substeps: u32| {
        let mut sc = Scenario::new(&cfg, Mode::Off, 10.0);
        sc.substeps = substeps;
        sc.controller.motor2_mode = Motor2Mode::Off;
        sc.initial = Initial {
            gear: 0.0,
            link: 0.01,
            roller: Some(0.06),
        };
        let rec = run(&cfg, Some(&map), &sc).unwrap();
        assert!(rec.summary.faults.is_empty(), "{:?}", rec.summary.faults);
        let (ke, ue, ce) = (
            rec.get(Channel::KineticEnergy),
            rec.get(Channel::SpringEnergy),
            rec.get(Channel::ContactEnergy),
        );
        let e0 = ke[0] + ue[0] + ce[0];
        let worst = (0..rec.ticks)
            .map(|k| ((ke[k] + ue[k] + ce[k]) - e0).abs() / e0)
            .fold(0.0, f64::max);
        let x = rec.get(Channel::Roller);
        let travel = x.iter().cloned().fold(f64::MIN, f64::max) - x[0];
        let kmax = ke.iter().cloned().fold(0.0, f64::max);
        (worst, travel, kmax / e0)
    };
    let (d10, travel, kfrac) = drift(10);
    assert!(d10 < 1e-10, "relative energy drift {d10:e}");
    assert!(travel > 0.015, "rollers travelled {travel} m");
    assert!(kfrac > 0.5, "kinetic share {kfrac}");
    let (d20, _, _) = drift(20);
    assert!(
        d10 / d20 > 8.0,
        "drift {d10:e} at 10 substeps, {d20:e} at 20"
    );
}

/// The map's torque and axial force integrate to its energy along any path: the work of
/// `(tau, -F_ax)` along a closed loop through many cells is zero and along an open path it
/// equals the energy difference, to rounding (Gauss-Legendre quadrature per cell, exact for the
/// patch polynomials).
#[test]
fn map_torque_and_axial_force_are_the_gradient_of_its_energy() {
    use vssea_core::map::{BuildOptions, TorqueMap};
    let cfg = ActuatorConfig::paper_prototype();
    let map = TorqueMap::build(&cfg, BuildOptions::default()).unwrap();
    let v = map.view();
    // The work of the spring's generalised forces along a straight segment, by 8-point
    // Gauss-Legendre on pieces much shorter than a cell (the integrand is piecewise polynomial).
    let gl: [(f64, f64); 4] = [
        (0.183_434_642_495_649_8, 0.362_683_783_378_362),
        (0.525_532_409_916_329, 0.313_706_645_877_887_3),
        (0.796_666_477_413_626_7, 0.222_381_034_453_374_5),
        (0.960_289_856_497_536_3, 0.101_228_536_290_376_3),
    ];
    let work = |a: (f64, f64), b: (f64, f64)| {
        let pieces = 4000;
        let (dx, dq) = ((b.0 - a.0) / pieces as f64, (b.1 - a.1) / pieces as f64);
        let mut w = 0.0;
        for p in 0..pieces {
            let (x0, q0) = (a.0 + dx * p as f64, a.1 + dq * p as f64);
            for (t, wt) in gl {
                for s in [-t, t] {
                    let u = 0.5 * (1.0 + s);
                    let (t_s, f, _) = v.torque_axial(x0 + u * dx, q0 + u * dq);
                    // dU = tau dq - F dx.
                    w += 0.5 * wt * (t_s * dq - f * dx);
                }
            }
        }
        w
    };
    let pts = [(0.03, 0.02), (0.07, 0.2), (0.05, -0.3), (0.035, 0.01)];
    let mut loop_work = 0.0;
    for i in 0..pts.len() {
        let (a, b) = (pts[i], pts[(i + 1) % pts.len()]);
        let w = work(a, b);
        let du = v.energy(b.0, b.1) - v.energy(a.0, a.1);
        assert!(
            (w - du).abs() < 1e-12 * v.energy(0.05, -0.3),
            "{a:?} -> {b:?}: work {w} dU {du}"
        );
        loop_work += w;
    }
    assert!(loop_work.abs() < 1e-12, "closed loop {loop_work:e} J");
}
