//! Contract: the run manager runs the very loop of `sim::run_into`, accounts for every tick,
//! and stops safely on every exit. Time is a dependency: nothing here reads the machine's
//! clock, so every figure is exact under any load.
//!
//! - On the stepped clock against the in-process simulated actuator, the manager reproduces
//!   `sim::run_into` bit for bit on every shared channel (sensors, references, controller
//!   terms, currents, faults), with and without a torque map, in every mode.
//! - The schedule's policy, on a scripted clock (time passes only where the test says: a
//!   backend call that "takes" 3.5 ms moves it by 3.5 ms): a tick that overruns by whole
//!   periods makes the manager skip those deadlines (logged, counted, not caught up);
//!   consecutive overruns raise the `overruns` fault at exactly the limit.
//! - Stop flag, safety fault, backend error, observer stop and a panic all end in a safe stop
//!   with the log kept; the fault log says what happened, built in the core.
//! - A backend on its own clock refuses the stepped clock, a stepped one the wall clock.

use std::cell::Cell;
use std::rc::Rc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;
use vssea_core::control::profile::Profile;
use vssea_core::control::{Commands, Mode, Motor2Mode};
use vssea_core::map::{BuildOptions, TorqueMap};
use vssea_core::plant::dynamics::{SpringModel, Wall, WallSide};
use vssea_core::plant::hardware::{Backend, BackendError, Reading, SimulatedHardware};
use vssea_core::realtime::clock::{Clock, SteppedClock};
use vssea_core::realtime::log::{channel_index, RUN_CHANNELS};
use vssea_core::realtime::manager::{
    run_scenario, simulated_backend, RunLog, RunOptions, StopReason,
};
use vssea_core::realtime::safety::{SafetyFault, SafetyLimits};
use vssea_core::sim;
use vssea_core::ActuatorConfig;

/// Channels both logs have, with the same meaning.
const SHARED: &[&str] = &[
    "t",
    "meas_q_g",
    "meas_q_l",
    "meas_q_m2",
    "meas_deflection",
    "est_w_g",
    "est_w_l",
    "est_w_m2",
    "est_deflection_rate",
    "meas_i_m1",
    "meas_i_m2",
    "ref",
    "ref_rate",
    "ref_stiffness",
    "ref_x_r",
    "error",
    "tau_m",
    "tau_m2",
    "i_m1_cmd",
    "i_m2_cmd",
];

#[path = "common/busy.rs"]
mod busy;
use busy::busy_scenario;

fn opts(cfg: &ActuatorConfig) -> RunOptions {
    RunOptions::for_config(cfg, 1e-3).unwrap()
}

/// A clock the test moves: time passes only when a backend call says it took time
/// ([`ScriptedClock::spend`]) or when the manager waits for a deadline (it jumps there). Not
/// virtual: the manager judges lateness, overruns and skipped deadlines on it as on the wall
/// clock, but every figure is exact.
#[derive(Clone, Default)]
struct ScriptedClock(Rc<Cell<Duration>>);

impl ScriptedClock {
    fn spend(&self, d: Duration) {
        self.0.set(self.0.get() + d);
    }
}

impl Clock for ScriptedClock {
    fn now(&self) -> Duration {
        self.0.get()
    }
    fn wait_until(&mut self, t: Duration) {
        if t > self.0.get() {
            self.0.set(t);
        }
    }
    fn is_virtual(&self) -> bool {
        false
    }
}

/// Run `sc` on the stepped clock.
fn run<B: Backend + ?Sized>(
    cfg: &ActuatorConfig,
    sc: &sim::Scenario<'_>,
    be: &mut B,
    opts: &RunOptions,
    stop: &AtomicBool,
    observer: &mut dyn FnMut(&vssea_core::realtime::log::TickRow) -> bool,
) -> Result<RunLog, vssea_core::fault::SetupError> {
    run_scenario(cfg, sc, be, &mut SteppedClock::new(), opts, stop, observer)
}

fn never_stop() -> AtomicBool {
    AtomicBool::new(false)
}

/// Compare every shared channel bit for bit over rows `0..rows` where `keep(row)`.
fn assert_same_bits(sim: &sim::Recording, log: &RunLog, keep: impl Fn(usize) -> bool) -> usize {
    let mut compared = 0;
    for name in SHARED {
        let a = sim.channel(name).unwrap();
        let b = log.channel(name).unwrap();
        for k in (0..log.summary.rows).filter(|&k| keep(k)) {
            assert_eq!(
                a[k].to_bits(),
                b[k].to_bits(),
                "{name} at tick {k}: sim {} runner {}",
                a[k],
                b[k]
            );
            compared += 1;
        }
    }
    let fa = sim.channel("faults").unwrap();
    let fb = log.channel("faults").unwrap();
    for k in (0..log.summary.rows).filter(|&k| keep(k)) {
        // The runner logs the controller's faults; the simulation adds the plant's.
        let (a, b) = (fa[k] as u16, fb[k] as u16);
        assert_eq!(a & b, b, "tick {k}: controller faults {b:#x} not in {a:#x}");
    }
    compared
}

#[test]
fn the_stepped_clock_reproduces_the_simulation_bit_for_bit() {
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
    for with_map in [false, true] {
        let mut sc = busy_scenario(&cfg, 0.4);
        if with_map {
            sc.plant.spring = SpringModel::Map;
        }
        let m = with_map.then_some(&map);
        let sim = sim::run(&cfg, m, &sc).unwrap();
        let mut hw = simulated_backend(&cfg, m.map(|m| m.view()), &sc).unwrap();
        let mut seen = 0usize;
        let log = run(&cfg, &sc, &mut hw, &opts(&cfg), &never_stop(), &mut |row| {
            assert_eq!(row.tick as usize, seen, "observer sees every row in order");
            seen += 1;
            true
        })
        .unwrap();
        let s = &log.summary;
        assert_eq!(s.stop, StopReason::Completed, "{}", s.stop);
        assert_eq!((s.rows, s.executed, s.missed), (400, 400, 0));
        assert_eq!(seen, 400);
        let n = assert_same_bits(&sim, &log, |_| true);
        assert_eq!(n, SHARED.len() * 400);
        // The plant ends where the simulation's does (the safe stop does not step it).
        assert_eq!(hw.plant().state(), &sim.summary.final_state);
        assert!(hw.is_stopped(), "safe stop on completion");
        assert!(log.channel("enabled").unwrap().iter().all(|&e| e == 1.0));
    }
}

#[test]
fn other_modes_reproduce_the_simulation() {
    let cfg = ActuatorConfig::paper_prototype();
    for (mode, m2) in [
        (Mode::GearPosition, Motor2Mode::Off),
        (Mode::Deflection, Motor2Mode::Roller),
        (Mode::Torque, Motor2Mode::Stiffness),
    ] {
        let mut sc = busy_scenario(&cfg, 0.2);
        sc.controller = vssea_core::control::ControllerConfig::paper(&cfg, mode);
        sc.controller.motor2_mode = m2;
        sc.reference = Profile::Step {
            time: 0.02,
            before: 0.0,
            after: if mode == Mode::Torque { 2.0 } else { 0.05 },
        };
        if m2 == Motor2Mode::Roller {
            sc.stiffness = Profile::Constant(0.05);
        }
        if mode == Mode::Deflection {
            // Force control against a wall, as in the paper (a free link would run away).
            sc.wall = Some(Wall {
                angle: 0.0,
                stiffness: 1e4,
                damping: 20.0,
                side: WallSide::Above,
            });
            sc.load = Profile::Constant(0.0);
            sc.reference = Profile::Step {
                time: 0.02,
                before: 0.0,
                after: -0.05,
            };
        }
        let sim = sim::run(&cfg, None, &sc).unwrap();
        let mut hw = simulated_backend(&cfg, None, &sc).unwrap();
        let log = run(&cfg, &sc, &mut hw, &opts(&cfg), &never_stop(), &mut |_| {
            true
        })
        .unwrap();
        assert_eq!(log.summary.stop, StopReason::Completed, "{mode:?}");
        assert_same_bits(&sim, &log, |_| true);
    }
}

/// A simulated actuator with injected trouble.
struct Troubled<'a> {
    hw: SimulatedHardware<'a>,
    clock: ScriptedClock,
    /// `sample()` takes this long at these ticks (on the scripted clock).
    slow: fn(u64) -> Option<Duration>,
    /// `sample()` fails from this tick.
    fail_at: Option<u64>,
    stops: usize,
    applied_after_stop: bool,
}

impl<'a> Troubled<'a> {
    fn new(hw: SimulatedHardware<'a>) -> Self {
        Troubled {
            hw,
            clock: ScriptedClock::default(),
            slow: |_| None,
            fail_at: None,
            stops: 0,
            applied_after_stop: false,
        }
    }
}

impl Backend for Troubled<'_> {
    fn sample(&mut self, tick: u64) -> Result<Reading, BackendError> {
        self.clock.spend(Duration::from_micros(50));
        if let Some(d) = (self.slow)(tick) {
            self.clock.spend(d);
        }
        if self.fail_at.is_some_and(|f| tick >= f) {
            return Err(BackendError::Driver { code: 7 });
        }
        self.hw.sample(tick)
    }
    fn apply(&mut self, c: &Commands, enable: bool) -> Result<(), BackendError> {
        self.applied_after_stop |= self.stops > 0;
        self.hw.apply(c, enable)
    }
    fn safe_stop(&mut self) {
        self.stops += 1;
        self.hw.safe_stop();
    }
}

/// Run `sc` against `be` on its scripted clock.
fn run_scripted(
    cfg: &ActuatorConfig,
    sc: &sim::Scenario<'_>,
    be: &mut Troubled<'_>,
    opts: &RunOptions,
) -> RunLog {
    let mut clock = be.clock.clone();
    run_scenario(cfg, sc, be, &mut clock, opts, &never_stop(), &mut |_| true).unwrap()
}

#[test]
fn whole_lost_periods_are_skipped_counted_and_logged() {
    // Every read takes 50 us; the read of tick 20 takes 3.55 ms: it ends at 23.55 ms, after
    // deadlines 21, 22 and 23. Ticks 21 and 22 are skipped (their whole period passed), tick
    // 23 runs 0.55 ms late, and nothing is caught up.
    let cfg = ActuatorConfig::paper_prototype();
    let sc = busy_scenario(&cfg, 0.1);
    let mut be = Troubled::new(simulated_backend(&cfg, None, &sc).unwrap());
    be.slow = |k| (k == 20).then_some(Duration::from_micros(3500));
    let mut opts = opts(&cfg);
    opts.limits.max_consecutive_overruns = 0;
    let log = run_scripted(&cfg, &sc, &mut be, &opts);
    let s = &log.summary;
    assert_eq!(s.stop, StopReason::Completed);
    assert_eq!((s.rows, s.executed, s.missed, s.overruns), (100, 98, 2, 1));
    let row = |k| log.row(k).unwrap();
    assert_eq!(row(20).overrun, 1.0);
    assert_eq!(
        (row(21).missed, row(22).missed, row(23).missed),
        (1.0, 1.0, 0.0)
    );
    assert!(row(21).meas_q_l.is_nan() && row(21).i_m1_cmd.is_nan());
    assert!(
        (row(23).lateness - 550e-6).abs() < 1e-12,
        "{}",
        row(23).lateness
    );
    assert!(
        (row(23).period - 3.55e-3).abs() < 1e-12,
        "{}",
        row(23).period
    );
    assert_eq!(row(24).lateness, 0.0, "back on its deadlines");
    assert_eq!(
        (
            row(20).overruns_in_row,
            row(22).overruns_in_row,
            row(23).overruns_in_row
        ),
        (1.0, 3.0, 0.0)
    );
    assert_eq!(row(99).missed_total as usize, s.missed);
    assert_eq!(be.stops, 1);
}

#[test]
fn consecutive_overruns_raise_a_fault_at_exactly_the_limit() {
    // From tick 10 every read takes 1.55 ms: ticks 10, 11 overrun, 12 is skipped, 13 and 14
    // overrun: five late ticks in a row, so the fault comes before tick 15 runs.
    let cfg = ActuatorConfig::paper_prototype();
    let sc = busy_scenario(&cfg, 0.2);
    let mut be = Troubled::new(simulated_backend(&cfg, None, &sc).unwrap());
    be.slow = |k| (k >= 10).then_some(Duration::from_micros(1500));
    let mut opts = opts(&cfg);
    opts.limits.max_consecutive_overruns = 5;
    let log = run_scripted(&cfg, &sc, &mut be, &opts);
    let s = &log.summary;
    assert_eq!(
        s.fault,
        Some(SafetyFault::Overruns {
            consecutive: 5,
            limit: 5
        })
    );
    assert!(matches!(s.stop, StopReason::Fault(_)));
    assert_eq!((s.rows, s.executed, s.missed, s.overruns), (15, 14, 1, 4));
    assert_eq!(s.stop_tick, Some(15));
    assert!(be.stops >= 1 && !be.applied_after_stop);
    let ev = s.faults.events();
    assert_eq!(
        ev.last().map(|e| (e.tick, e.name())),
        Some((15, "overruns"))
    );
}

#[test]
fn a_safety_fault_sends_zero_and_stops() {
    let cfg = ActuatorConfig::paper_prototype();
    let sc = busy_scenario(&cfg, 0.4);
    let mut limits = SafetyLimits::from_config(&cfg, sc.dt).unwrap();
    limits.max_link_speed = 0.2;
    let opts = RunOptions::new(limits);
    let mut hw = simulated_backend(&cfg, None, &sc).unwrap();
    let log = run(&cfg, &sc, &mut hw, &opts, &never_stop(), &mut |_| true).unwrap();
    let s = &log.summary;
    let Some(f @ SafetyFault::LinkSpeed { value, limit }) = s.fault else {
        panic!("{s:?}");
    };
    assert!(value.abs() > 0.2 && limit == 0.2);
    assert!(f.to_string().contains("limits.max_link_speed"), "{f}");
    let k = s.stop_tick.unwrap() as usize;
    assert_eq!(s.rows, k + 1, "the faulted tick is the last row");
    let last = log.row(k).unwrap();
    assert_eq!(last.safety_fault, f64::from(f.code()));
    assert_eq!(
        (last.i_m1_cmd, last.i_m2_cmd, last.enabled),
        (0.0, 0.0, 0.0)
    );
    assert!(log.row(k - 1).unwrap().safety_fault == 0.0);
    assert!(hw.is_stopped());
}

#[test]
fn backend_error_stop_flag_observer_and_panic_all_stop_safely() {
    let cfg = ActuatorConfig::paper_prototype();
    let sc = busy_scenario(&cfg, 0.2);
    let fresh = || Troubled::new(simulated_backend(&cfg, None, &sc).unwrap());

    let mut be = fresh();
    be.fail_at = Some(30);
    let log = run(&cfg, &sc, &mut be, &opts(&cfg), &never_stop(), &mut |_| {
        true
    })
    .unwrap();
    assert_eq!(
        log.summary.stop,
        StopReason::Backend(BackendError::Driver { code: 7 })
    );
    assert_eq!((log.summary.rows, log.summary.stop_tick), (31, Some(30)));
    assert!(log.row(30).unwrap().meas_q_l.is_nan());
    assert!(be.stops >= 1 && !be.applied_after_stop);

    let stop = never_stop();
    let mut be = fresh();
    let log = run(&cfg, &sc, &mut be, &opts(&cfg), &stop, &mut |row| {
        if row.tick == 49.0 {
            stop.store(true, Ordering::Relaxed);
        }
        true
    })
    .unwrap();
    assert_eq!(log.summary.stop, StopReason::StopFlag);
    assert_eq!(log.summary.rows, 50);
    assert!(be.stops >= 1);

    let mut be = fresh();
    let log = run(&cfg, &sc, &mut be, &opts(&cfg), &never_stop(), &mut |row| {
        row.tick < 9.0
    })
    .unwrap();
    assert_eq!(log.summary.stop, StopReason::Observer);
    assert_eq!(log.summary.rows, 10);
    assert!(be.stops >= 1);

    let mut be = fresh();
    let caught = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        run(&cfg, &sc, &mut be, &opts(&cfg), &never_stop(), &mut |row| {
            assert!(row.tick < 5.0, "observer bug");
            true
        })
    }));
    assert!(caught.is_err());
    assert!(be.stops >= 1, "the drop guard stopped the backend");
    assert!(be.hw.is_stopped());
}

#[test]
fn setup_errors_name_the_problem() {
    let cfg = ActuatorConfig::paper_prototype();
    let sc = busy_scenario(&cfg, 0.01);
    let mut hw = simulated_backend(&cfg, None, &sc).unwrap();
    let mut out = vec![0.0; 5];
    let mut ctl = sim::ScenarioController::new(&cfg, None, &sc).unwrap();
    let e = vssea_core::realtime::manager::run_into(
        &mut ctl,
        &mut hw,
        &mut SteppedClock::new(),
        &opts(&cfg),
        &never_stop(),
        &mut |_| true,
        &mut out,
    )
    .unwrap_err();
    assert!(e.to_string().contains("5 values"), "{e}");
    let mut limits = SafetyLimits::from_config(&cfg, sc.dt).unwrap();
    limits.max_deflection = -1.0;
    let opts = RunOptions::new(limits);
    let e = run(&cfg, &sc, &mut hw, &opts, &never_stop(), &mut |_| true).unwrap_err();
    assert!(e.to_string().contains("limits.max_deflection = -1"), "{e}");
    assert_eq!(channel_index("safety_fault"), Some(RUN_CHANNELS.len() - 3));
}

/// A device whose link turns at a constant `speed` (rad/s) on its own clock, one sample per
/// control tick, decoded by the host's `SensorDecoder` (as a Python driver's readings are).
struct Spinning {
    decoder: vssea_core::link::protocol::SensorDecoder,
    speed: f64,
    dt: f64,
    /// Motor-2 counts that put the rollers at the soft end.
    m2: i64,
    clock: ScriptedClock,
}

impl Backend for Spinning {
    fn sample(&mut self, tick: u64) -> Result<Reading, BackendError> {
        if tick == 150 {
            // A 4 ms stall: deadlines 151-153 pass.
            self.clock.spend(Duration::from_millis(4));
        }
        let per_rad = 40_000.0 / std::f64::consts::TAU; // link: 10000 ppr x4
        let link = (self.speed * tick as f64 * self.dt * per_rad).round() as i64;
        let frame = vssea_core::link::protocol::SensorFrame {
            counts: [0, link, self.m2],
            currents: [0.0, 0.0],
            command_seq: 0,
            status: vssea_core::link::protocol::DeviceStatus::ENABLED,
        };
        Ok(Reading {
            sensors: self.decoder.sample(tick, &frame),
            status: vssea_core::link::protocol::DeviceStatus::ENABLED,
            fresh: true,
        })
    }

    fn apply(&mut self, _c: &Commands, _enable: bool) -> Result<(), BackendError> {
        Ok(())
    }

    fn safe_stop(&mut self) {}
}

#[test]
fn link_speed_after_skipped_deadlines_is_not_overestimated() {
    // The link turns at 5 rad/s, the limit is 8 rad/s. A 4 ms stall skips deadlines: the
    // reading after the gap is several periods of motion, and the speed estimate must divide
    // it by those periods (before: by one, reading ~2x the speed after the low-pass, a
    // `link_speed_limit` fault).
    let cfg = ActuatorConfig::paper_prototype();
    let mut sc = busy_scenario(&cfg, 0.3);
    sc.controller.motor2_mode = vssea_core::control::Motor2Mode::Off;
    let cal = vssea_core::link::protocol::Calibration::from_config(&cfg).unwrap();
    let mut be = Spinning {
        decoder: vssea_core::link::protocol::SensorDecoder::new(&cfg, &cal, 50.0, sc.dt).unwrap(),
        speed: 5.0,
        dt: sc.dt,
        m2: (cfg.rollers.max / cfg.eta() * 4000.0 / std::f64::consts::TAU).round() as i64,
        clock: ScriptedClock::default(),
    };
    let mut limits = vssea_core::realtime::safety::SafetyLimits::from_config(&cfg, sc.dt).unwrap();
    limits.max_link_speed = 8.0;
    limits.max_deflection = 10.0; // the gear stays at 0 while the link turns
    limits.max_consecutive_overruns = 0;
    let opts = RunOptions::new(limits);
    let mut clock = be.clock.clone();
    let log = run_scenario(
        &cfg,
        &sc,
        &mut be,
        &mut clock,
        &opts,
        &never_stop(),
        &mut |_| true,
    )
    .unwrap();
    let s = &log.summary;
    assert_eq!(s.missed, 3, "the stall skipped deadlines: {s:?}");
    assert_eq!(s.stop, StopReason::Completed, "{s:?}");
    // After the gap the estimate is the true speed (within the counts' quantization, 0.16
    // rad/s per tick before the low-pass; before the fix: 9-10 rad/s).
    let w = log.channel("est_w_l").unwrap();
    let missed = log.channel("missed").unwrap();
    let after = (151..w.len()).find(|&i| missed[i] == 0.0).unwrap();
    assert!(
        (w[after] - 5.0).abs() < 0.5,
        "est_w_l {} after the gap",
        w[after]
    );
    let worst = w
        .iter()
        .filter(|x| x.is_finite())
        .fold(0.0f64, |a, &x| a.max(x));
    assert!(worst < 5.5, "largest est_w_l {worst}");
}

/// A backend that only says which clocks it runs under.
struct Timed(vssea_core::plant::hardware::BackendTiming);

impl Backend for Timed {
    fn timing(&self) -> vssea_core::plant::hardware::BackendTiming {
        self.0
    }
    fn sample(&mut self, _tick: u64) -> Result<Reading, BackendError> {
        unreachable!("a mismatched clock is refused before anything is read")
    }
    fn apply(&mut self, _c: &Commands, _enable: bool) -> Result<(), BackendError> {
        unreachable!()
    }
    fn safe_stop(&mut self) {}
}

#[test]
fn a_backend_refuses_the_clock_it_cannot_run_on() {
    use vssea_core::plant::hardware::BackendTiming;
    use vssea_core::realtime::clock::WallClock;
    let cfg = ActuatorConfig::paper_prototype();
    let sc = busy_scenario(&cfg, 0.01);
    let e = run(
        &cfg,
        &sc,
        &mut Timed(BackendTiming::OwnClock),
        &opts(&cfg),
        &never_stop(),
        &mut |_| true,
    )
    .unwrap_err();
    assert!(
        e.to_string()
            .contains("runs on the wall clock, the run was given the stepped clock"),
        "{e}"
    );
    let mut wall = WallClock::new(Duration::from_micros(100));
    let e = run_scenario(
        &cfg,
        &sc,
        &mut Timed(BackendTiming::Stepped),
        &mut wall,
        &opts(&cfg),
        &never_stop(),
        &mut |_| true,
    )
    .unwrap_err();
    assert!(e.to_string().contains("runs on the stepped clock"), "{e}");
}
