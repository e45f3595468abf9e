//! Contract: a run's recorded current set-points, replayed through the current modes of both
//! motors, reproduce the run's plant bit for bit (what identification from a recorded run
//! rests on: at the true parameters the replay *is* the run), and the replay allocates nothing.
//! Also: the current modes through a scenario spec, and the default motor-2 current of zero.

// A global allocator can only be written with `unsafe`; it forwards to `System`.
#![allow(unsafe_code)]

use common::watched;
use vssea_core::control::profile::Profile;
use vssea_core::control::{Mode, Motor2Mode};
use vssea_core::map::{BuildOptions, TorqueMap};
use vssea_core::plant::dynamics::SpringModel;
use vssea_core::sim::spec::ScenarioSpec;
use vssea_core::sim::{run, run_into, Channel, Recording, Scenario, CHANNELS};
use vssea_core::ActuatorConfig;

mod common;

#[global_allocator]
static GLOBAL: common::Counting = common::Counting;

/// The channels that describe the plant and its drivers (everything but the controller's own
/// terms and references, which differ by construction in a replay).
const PLANT: [Channel; 20] = [
    Channel::GearAngle,
    Channel::GearSpeed,
    Channel::LinkAngle,
    Channel::LinkSpeed,
    Channel::Motor2Angle,
    Channel::Motor2Speed,
    Channel::Roller,
    Channel::Deflection,
    Channel::CurrentCmd1,
    Channel::CurrentRef1,
    Channel::Current1,
    Channel::CurrentCmd2,
    Channel::CurrentRef2,
    Channel::Current2,
    Channel::SpringTorque,
    Channel::AxialForce,
    Channel::KineticEnergy,
    Channel::SpringEnergy,
    Channel::Motor1Electrical,
    Channel::Motor2Electrical,
];

/// A closed-loop run that moves everything: the link PID on a `1 - cos` trajectory, the
/// stiffness ramped (motor 2 drives the rollers against the leaves' axial force), a load step,
/// sensor noise (so the commands carry it).
fn closed_loop<'a>(cfg: &ActuatorConfig, spring: SpringModel) -> Scenario<'a> {
    let mut sc = Scenario::new(cfg, Mode::LinkPosition, 1.5);
    sc.plant.spring = spring;
    sc.reference = Profile::OneMinusCos {
        offset: 0.0,
        amplitude: 0.2,
        frequency: 1.0,
        start: 0.1,
        cycles: f64::INFINITY,
    };
    sc.stiffness = Profile::Ramp {
        start: 0.2,
        end: 1.2,
        from: 900.0,
        to: 150.0,
    };
    sc.load = Profile::Step {
        time: 0.7,
        before: 0.0,
        after: 4.0,
    };
    sc.sensors.angle_noise = 0.4;
    sc.sensors.current_noise = 0.02;
    sc.sensors.seed = 11;
    sc
}

fn replay_of<'a>(cfg: &ActuatorConfig, rec: &'a Recording, sc: &Scenario<'a>) -> Scenario<'a> {
    let mut r = Scenario::new(cfg, Mode::Current, sc.duration);
    r.plant = sc.plant;
    r.load = sc.load;
    r.controller.motor2_mode = Motor2Mode::Current;
    r.reference = Profile::Samples(rec.get(Channel::CurrentCmd1));
    r.stiffness = Profile::Samples(rec.get(Channel::CurrentCmd2));
    r.initial.roller = Some(rec.get(Channel::Roller)[0]);
    r
}

fn assert_same_plant(a: &Recording, b: &Recording) {
    for c in PLANT {
        let (x, y) = (a.get(c), b.get(c));
        let same = x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits());
        assert!(same, "channel {} differs", CHANNELS[c as usize].0);
    }
}

#[test]
fn replayed_set_points_reproduce_the_run_bit_for_bit() {
    let cfg = ActuatorConfig::paper_prototype();
    let map = TorqueMap::build(
        &cfg,
        BuildOptions {
            nx: 64,
            nq: 64,
            q_max: None,
        },
    )
    .unwrap();
    for (spring, m) in [
        (SpringModel::SmallDeflection, None),
        (SpringModel::Map, Some(&map)),
    ] {
        let sc = closed_loop(&cfg, spring);
        let rec = run(&cfg, m, &sc).unwrap();
        // The run did move: the rollers travelled and the load deflected the link.
        let x = rec.get(Channel::Roller);
        assert!(x[x.len() - 1] - x[0] > 0.02, "{spring:?}");
        let replay = replay_of(&cfg, &rec, &sc);
        let out = run(&cfg, m, &replay).unwrap();
        assert_same_plant(&rec, &out);
        // The replay reports the torques the set-points stand for.
        let tau = out.get(Channel::TauM);
        let i1 = rec.get(Channel::CurrentCmd1);
        let nkt = cfg.gear.ratio * cfg.motor1.torque_constant;
        assert!(tau
            .iter()
            .zip(i1)
            .all(|(t, i)| (t - nkt * i).abs() <= 1e-12 * nkt));
        assert!(out.get(Channel::RollerReference).iter().all(|v| v.is_nan()));
    }
}

#[test]
fn a_replay_allocates_nothing() {
    let cfg = ActuatorConfig::paper_prototype();
    let sc = closed_loop(&cfg, SpringModel::SmallDeflection);
    let rec = run(&cfg, None, &sc).unwrap();
    let replay = replay_of(&cfg, &rec, &sc);
    let mut buf = vec![0.0; replay.buffer_len()];
    let (res, n) = watched(|| run_into(&cfg, None, &replay, &mut buf));
    res.unwrap();
    assert_eq!(n, 0, "{n} allocations in a replay");
}

#[test]
fn current_modes_through_a_spec() {
    let cfg = ActuatorConfig::paper_prototype();
    let text = r#"{"mode": "current", "motor2_mode": "current", "duration": 0.2, "spring": "sdm",
        "reference": {"kind": "samples", "values": [0.5, -0.25, 1.0]},
        "initial": {"roller": 0.05}}"#;
    let spec = ScenarioSpec::from_json(text).unwrap();
    let sc = spec.scenario(&cfg).unwrap();
    assert_eq!(
        (sc.controller.mode, sc.controller.motor2_mode),
        (Mode::Current, Motor2Mode::Current)
    );
    // Without a motor-2 reference a current-mode motor 2 carries none (not the stiffness default).
    assert_eq!(sc.stiffness, Profile::Constant(0.0));
    let rec = run(&cfg, None, &sc).unwrap();
    let i1 = rec.get(Channel::CurrentCmd1);
    assert_eq!((i1[0], i1[1], i1[2], i1[199]), (0.5, -0.25, 1.0, 1.0));
    assert!(rec.get(Channel::CurrentCmd2).iter().all(|&i| i == 0.0));
    // 1 A at motor 1 for 0.2 s accelerates the gear; the link's inertia deflects the leaves a
    // little, whose axial force pushes the free rollers toward the free end (never back).
    assert!(rec.get(Channel::GearSpeed)[199] > 0.0);
    let x = rec.get(Channel::Roller);
    assert!(
        x.windows(2).all(|w| w[1] >= w[0]) && x[199] - 0.05 < 1e-5,
        "{}",
        x[199] - 0.05
    );
}

#[test]
fn a_map_serves_every_configuration_with_the_same_spring() {
    let cfg = ActuatorConfig::paper_prototype();
    let opts = BuildOptions {
        nx: 48,
        nq: 48,
        q_max: None,
    };
    let map = TorqueMap::build(&cfg, opts).unwrap();
    // What a fit changes: inertias, friction, damping, efficiencies.
    let mut other = cfg;
    other.link.inertia = 0.05;
    other.motor1.viscous = 2e-4;
    other.vsam.relative_damping = 2.5;
    other.ball_screw.efficiency = 0.9;
    other.gear.efficiency = 0.8;
    assert!(other.same_spring(&cfg));
    let own = TorqueMap::build(&other, opts).unwrap();
    let sc = closed_loop(&other, SpringModel::Map);
    let a = run(&other, Some(&map), &sc).unwrap();
    let b = run(&other, Some(&own), &sc).unwrap();
    assert!(a
        .data
        .iter()
        .zip(&b.data)
        .all(|(x, y)| x.to_bits() == y.to_bits()));
    // Any field the map is built from makes it another spring.
    for change in [
        |c: &mut ActuatorConfig| c.leaf.thickness *= 1.01,
        |c: &mut ActuatorConfig| c.vsam.lever_radius *= 1.01,
        |c: &mut ActuatorConfig| c.vsam.deflection_limit *= 0.99,
        |c: &mut ActuatorConfig| c.rollers.max *= 0.99,
        |c: &mut ActuatorConfig| c.ball_screw.lead *= 1.01,
    ] {
        let mut c = cfg;
        change(&mut c);
        assert!(!c.same_spring(&cfg));
        assert_eq!(
            run(&c, Some(&map), &closed_loop(&c, SpringModel::Map)).unwrap_err(),
            vssea_core::fault::SetupError::MapConfigMismatch
        );
    }
}
