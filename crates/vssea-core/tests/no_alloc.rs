//! Contract: the loop allocates nothing. A counting global allocator watches this thread
//! while the controller, the simulated hardware and the scenario runner step.

// A global allocator can only be written with `unsafe`; it forwards to `System`.
#![allow(unsafe_code)]

use common::watched;
use vssea_core::control::profile::{Profile, Sample};
use vssea_core::control::{ActuatorController, ControllerConfig, Mode, References};
use vssea_core::map::{BuildOptions, TorqueMap};
use vssea_core::plant::dynamics::{Plant, PlantOptions, State};
use vssea_core::plant::hardware::{Hardware, SimulatedHardware};
use vssea_core::plant::sensors::{SensorModel, SensorOptions};
use vssea_core::sim::{run_into, Scenario};
use vssea_core::ActuatorConfig;

mod common;

#[global_allocator]
static GLOBAL: common::Counting = common::Counting;

#[test]
fn the_loop_allocates_nothing() {
    // Set-up may allocate (the map tables); the loop may not.
    let cfg = ActuatorConfig::paper_prototype();
    let map = TorqueMap::build(
        &cfg,
        BuildOptions {
            nx: 32,
            nq: 32,
            q_max: None,
        },
    )
    .unwrap();
    let dt = 1e-3;
    let noisy = SensorOptions {
        angle_noise: 0.3,
        current_noise: 0.01,
        seed: 3,
        ..SensorOptions::default()
    };
    let mut plant = Plant::new(
        &cfg,
        Some(map.view()),
        &PlantOptions::default(),
        None,
        dt,
        10,
    )
    .unwrap();
    plant.set_state(State::at_rest(&cfg, 0.0, 0.0, 0.05));
    let sensors = SensorModel::new(&cfg, &noisy, dt).unwrap();
    let load = Profile::Sine {
        offset: 0.0,
        amplitude: 3.0,
        frequency: 0.5,
        phase: 0.0,
        start: 0.0,
        cycles: f64::INFINITY,
    };
    let mut hw = SimulatedHardware::new(plant, sensors, load);
    let mut ctl =
        ActuatorController::new(&cfg, &ControllerConfig::paper(&cfg, Mode::LinkPosition), dt)
            .unwrap();
    let reference = Profile::OneMinusCos {
        offset: 0.0,
        amplitude: 0.5,
        frequency: 0.5,
        start: 0.1,
        cycles: f64::INFINITY,
    };
    let stiffness = Profile::Ramp {
        start: 0.0,
        end: 5.0,
        from: 100.0,
        to: 900.0,
    };

    let (snapshot_energy, n) = watched(|| {
        let mut acc = 0.0;
        for k in 0..20_000u64 {
            let s = hw.read();
            let r = References {
                motor1: reference.at(k, dt),
                motor2: stiffness.at(k, dt),
            };
            let (cmd, _report) = ctl.update(&s, &r);
            hw.write(&cmd);
            acc += hw.plant().snapshot().spring.energy;
        }
        acc
    });
    assert!(snapshot_energy.is_finite());
    assert_eq!(n, 0, "read -> update -> write allocated {n} times");

    // The scenario runner, into a buffer allocated beforehand.
    let mut sc = Scenario::new(&cfg, Mode::Deflection, 2.0);
    sc.reference = Profile::Step {
        time: 0.5,
        before: 0.0,
        after: -0.05,
    };
    sc.stiffness = stiffness;
    sc.sensors = noisy;
    let mut buf = vec![0.0; sc.buffer_len()];
    let (summary, n) = watched(|| run_into(&cfg, Some(map.view()), &sc, &mut buf).unwrap());
    assert_eq!(summary.ticks, 2000);
    assert_eq!(n, 0, "run_into allocated {n} times");
    let _ = Sample::default();
}
