//! Contract: the run manager's loop, the safety monitor and the calibration state machine
//! allocate nothing. A counting global allocator watches this thread through a whole
//! `run_into` (set-up included) against the simulated actuator, on the stepped clock and on
//! the wall clock, and through a whole calibration hosted by the manager.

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
use vssea_core::realtime::clock::{Clock, SteppedClock, WallClock};
use vssea_core::realtime::log::{RowQueue, RUN_CHANNELS};
use vssea_core::realtime::manager::{run_into, simulated_backend, RunOptions, StopReason};
use vssea_core::sim::Scenario;
use vssea_core::sim::ScenarioController;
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
    let clocks: [Box<dyn Clock>; 2] = [
        Box::new(SteppedClock::new()),
        Box::new(WallClock::new(std::time::Duration::from_micros(100))),
    ];
    for mut clock in clocks {
        let mut hw = simulated_backend(&cfg, None, &sc).unwrap();
        let mut opts = RunOptions::for_config(&cfg, sc.dt).unwrap();
        opts.limits.max_consecutive_overruns = 0;
        let mut rows = 0usize;
        let virtual_time = clock.is_virtual();
        let (summary, allocations) = watched(|| {
            let mut ctl = ScenarioController::new(&cfg, None, &sc).unwrap();
            run_into(
                &mut ctl,
                &mut hw,
                clock.as_mut(),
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
        assert_eq!(allocations, 0, "virtual time: {virtual_time}");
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
    // The same calibration hosted by the manager, into a buffer allocated beforehand.
    let mut hw = simulated_backend(&cfg, None, &sc).unwrap();
    let mut c = Calibrator::new(&cfg, &nominal, &HomingOptions::default(), 1e-3).unwrap();
    let mut out = vec![0.0; RUN_CHANNELS.len() * c.max_ticks() as usize];
    let opts = RunOptions::for_config(&cfg, 1e-3).unwrap();
    let (summary, allocations) = watched(|| {
        run_into(
            &mut c,
            &mut hw,
            &mut SteppedClock::new(),
            &opts,
            &AtomicBool::new(false),
            &mut |_| true,
            &mut out,
        )
        .unwrap()
    });
    assert_eq!(summary.stop, StopReason::Done, "{}", summary.stop);
    assert!(c.outcome().unwrap().is_ok());
    assert_eq!(allocations, 0);
}

/// The queue that carries a run's rows to an observer in another thread (the telemetry
/// callback, the live view) allocates nothing in the loop: allocated before it with the run's
/// tick count, every row is copied in; full, rows are counted as dropped, still without
/// allocating, and the run's own log is complete either way.
#[test]
fn the_telemetry_queue_allocates_nothing() {
    let cfg = ActuatorConfig::paper_prototype();
    let mut sc = Scenario::new(&cfg, Mode::LinkPosition, 0.2);
    sc.plant.spring = SpringModel::SmallDeflection;
    let ticks = sc.ticks();
    for (capacity, kept) in [(ticks, ticks), (50, 50)] {
        let mut out = vec![0.0; RUN_CHANNELS.len() * ticks];
        let mut hw = simulated_backend(&cfg, None, &sc).unwrap();
        let opts = RunOptions::for_config(&cfg, sc.dt).unwrap();
        let mut queue = RowQueue::with_capacity(capacity);
        let (summary, allocations) = watched(|| {
            let mut ctl = ScenarioController::new(&cfg, None, &sc).unwrap();
            run_into(
                &mut ctl,
                &mut hw,
                &mut SteppedClock::new(),
                &opts,
                &AtomicBool::new(false),
                &mut |row| {
                    queue.push(row);
                    true
                },
                &mut out,
            )
            .unwrap()
        });
        assert_eq!(summary.stop, StopReason::Completed);
        assert_eq!(summary.rows, ticks);
        assert_eq!(allocations, 0, "capacity {capacity}");
        assert_eq!(queue.rows().len(), kept);
        assert_eq!(queue.dropped(), (ticks - kept) as u64);
        // The queued rows are the log's first rows, bit for bit.
        for (k, r) in queue.rows().iter().enumerate() {
            for (c, v) in r.iter().enumerate() {
                assert_eq!(
                    v.to_bits(),
                    out[c * ticks + k].to_bits(),
                    "row {k} channel {c}"
                );
            }
        }
        queue.clear();
        assert_eq!(
            (queue.rows().len(), queue.dropped(), queue.capacity()),
            (0, 0, capacity)
        );
    }
}
