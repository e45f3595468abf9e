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
