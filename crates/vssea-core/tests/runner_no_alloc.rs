//! Contract: the runner's loop, the safety monitor and the calibration state machine allocate
//! nothing. A counting global allocator watches this thread through a whole `run_into`
//! (set-up included) against the simulated actuator, in free run and in real time, and through
//! a whole calibration.

// A global allocator can only be written with `unsafe`; it forwards to `System`.
#![allow(unsafe_code)]

use common::watched;
use std::sync::atomic::AtomicBool;
use vssea_core::control::calibrate::{CalStep, Calibrator, HomingOptions};
use vssea_core::control::profile::Profile;
use vssea_core::control::{Mode, Motor2Mode};
use vssea_core::link::protocol::Calibration;
use vssea_core::plant::dynamics::SpringModel;
use vssea_core::plant::hardware::Backend;
use vssea_core::realtime::runner::{
    run_into, simulated_backend, Pacing, RunOptions, StopReason, RUN_CHANNELS,
};
use vssea_core::sim::Scenario;
use vssea_core::ActuatorConfig;

mod common;

#[global_allocator]
static GLOBAL: common::Counting = common::Counting;

#[test]
fn the_runner_allocates_nothing() {
    let cfg = ActuatorConfig::paper_prototype();
    let mut sc = Scenario::new(&cfg, Mode::LinkPosition, 0.2);
    sc.plant.spring = SpringModel::SmallDeflection;
    sc.reference = Profile::Step {
        time: 0.01,
        before: 0.0,
        after: 0.1,
    };
    let mut out = vec![0.0; RUN_CHANNELS.len() * sc.ticks()];
    for pacing in [Pacing::FreeRun, Pacing::RealTime] {
        let mut hw = simulated_backend(&cfg, None, &sc).unwrap();
        let opts = RunOptions {
            pacing,
            max_consecutive_overruns: 0,
            ..RunOptions::default()
        };
        let mut rows = 0usize;
        let (summary, allocations) = watched(|| {
            run_into(
                &cfg,
                &sc,
                &mut hw,
                &opts,
                &AtomicBool::new(false),
                &mut |_| {
                    rows += 1;
                    true
                },
                &mut out,
            )
            .unwrap()
        });
        assert_eq!(summary.stop, StopReason::Completed);
        assert_eq!(rows, 200);
        assert_eq!(allocations, 0, "{pacing:?}");
    }
}

#[test]
fn calibration_allocates_nothing() {
    let cfg = ActuatorConfig::paper_prototype();
    let mut sc = Scenario::new(&cfg, Mode::Off, 1.0);
    sc.plant.spring = SpringModel::SmallDeflection;
    sc.controller.motor2_mode = Motor2Mode::Off;
    sc.initial.roller = Some(0.05);
    let mut hw = simulated_backend(&cfg, None, &sc).unwrap();
    let nominal = Calibration::from_config(&cfg).unwrap();
    let (done, allocations) = watched(|| {
        let mut c = Calibrator::new(&cfg, &nominal, &HomingOptions::default(), 1e-3).unwrap();
        for k in 0..20_000u64 {
            let r = hw.sample(k).unwrap();
            match c.step(k, &r) {
                CalStep::Command { commands, enable } => hw.apply(&commands, enable).unwrap(),
                CalStep::Done(..) => return true,
                CalStep::Failed(_) => return false,
            }
        }
        false
    });
    assert!(done);
    assert_eq!(allocations, 0);
}
