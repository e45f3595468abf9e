//! Contract: the guided calibration finds the zero offsets of a device whose encoders counted
//! from an arbitrary power-up position, homes the rollers against the plant's end stop, and
//! says in plain words why it fails: link moving, watchdog tripped, driver not applying
//! current, reversed motor, missing end stop, timeout, a watchdog tripped before or during it.
//! Hosted by the run manager on the stepped clock: in process, and through the emulator over
//! loopback on the stepped link (exact under any load).

use std::sync::atomic::AtomicBool;
use std::time::Duration;
use vssea_core::control::calibrate::{CalibrationError, EndStop, HomingOptions};
use vssea_core::control::{Commands, Mode, Motor2Mode};
use vssea_core::link::emulator::{Emulator, EmulatorOptions};
use vssea_core::link::host::UdpHardware;
use vssea_core::link::protocol::{Calibration, DeviceStatus, SensorDecoder};
use vssea_core::link::LinkClock;
use vssea_core::plant::dynamics::{SpringModel, State};
use vssea_core::plant::hardware::{Backend, BackendError, Reading, SimulatedHardware};
use vssea_core::realtime::clock::SteppedClock;
use vssea_core::realtime::manager::{run_calibration, simulated_backend, RunOptions};
use vssea_core::sim::Scenario;
use vssea_core::ActuatorConfig;

const OFFSET: [i64; 3] = [123_456, -98_765, 4_242_424];

fn device(cfg: &ActuatorConfig, roller: f64, gear: f64, link: f64) -> SimulatedHardware<'static> {
    let mut sc = Scenario::new(cfg, Mode::Off, 1.0);
    sc.plant.spring = SpringModel::SmallDeflection;
    sc.controller.motor2_mode = Motor2Mode::Off;
    sc.initial.roller = Some(roller);
    sc.initial.gear = gear;
    sc.initial.link = link;
    simulated_backend(cfg, None, &sc)
        .unwrap()
        .with_encoder_offset(OFFSET)
}

fn nominal(cfg: &ActuatorConfig) -> Calibration {
    Calibration::from_config(cfg).unwrap()
}

fn go<B: Backend + ?Sized>(
    b: &mut B,
    cfg: &ActuatorConfig,
    cal: &Calibration,
    opts: &HomingOptions,
) -> Result<
    (
        Calibration,
        vssea_core::control::calibrate::CalibrationReport,
    ),
    CalibrationError,
> {
    run_calibration(
        b,
        cfg,
        cal,
        opts,
        1e-3,
        &mut SteppedClock::new(),
        &RunOptions::for_config(cfg, 1e-3).unwrap(),
        &AtomicBool::new(false),
        &mut |_| true,
    )
    .outcome
}

/// The calibrated angles of the device's present counts against its true state.
fn check_against_truth(
    cfg: &ActuatorConfig,
    hw: &mut SimulatedHardware<'_>,
    cal: &Calibration,
    gear0: f64,
    link0: f64,
) {
    let s = hw.sample(0).unwrap().sensors;
    let [q_g, q_l, q_m2] = cal.angles(s.counts);
    let truth = *hw.plant().state();
    let rpc = cal.rad_per_count;
    // Gear and link: zero where they were at rest (the procedure's definition).
    assert!((q_g - (truth.q_m1 / cfg.gear.ratio - gear0)).abs() <= 2.0 * rpc[0] / cfg.gear.ratio);
    assert!((q_l - (truth.q_l - link0)).abs() <= 2.0 * rpc[1]);
    // Motor 2: x_r reads the true roller position (the stop's) within a count.
    let x = cfg.eta() * q_m2;
    let x_true = cfg.eta() * truth.q_m2;
    assert!(
        (x - x_true).abs() <= 2.0 * cfg.eta() * rpc[2],
        "x_r {x} truth {x_true}"
    );
}

#[test]
fn homes_from_mid_travel_and_finds_every_zero() {
    let cfg = ActuatorConfig::paper_prototype();
    for (toward, stop) in [
        (EndStop::Max, cfg.rollers.max),
        (EndStop::Min, cfg.rollers.min),
    ] {
        let (g0, l0) = (0.3, 0.3);
        let mut hw = device(&cfg, 0.05, g0, l0);
        let opts = HomingOptions {
            toward,
            ..HomingOptions::default()
        };
        let (cal, rep) = go(&mut hw, &cfg, &nominal(&cfg), &opts).unwrap();
        assert!(!rep.backed_off);
        assert!((rep.travel - (stop - 0.05).abs()).abs() < 1e-3, "{rep:?}");
        assert_eq!(rep.stop_position, stop);
        assert_eq!(
            &rep.zero_counts[..2],
            &[cal.zero_counts[0], cal.zero_counts[1]]
        );
        // The stop is where the plant's stop is (its compliance: micrometres).
        let x_true = cfg.eta() * hw.plant().state().q_m2;
        assert!((x_true - stop).abs() < 1e-4, "{x_true} vs {stop}");
        check_against_truth(&cfg, &mut hw, &cal, g0, l0);
        assert!(hw.is_stopped(), "safe stop at the end");
        eprintln!("{toward:?}: {rep:?}");
    }
}

#[test]
fn starting_at_the_stop_backs_off_first() {
    let cfg = ActuatorConfig::paper_prototype();
    let mut hw = device(&cfg, cfg.rollers.max, 0.0, 0.0);
    let (cal, rep) = go(&mut hw, &cfg, &nominal(&cfg), &HomingOptions::default()).unwrap();
    assert!(rep.backed_off, "{rep:?}");
    check_against_truth(&cfg, &mut hw, &cal, 0.0, 0.0);
}

/// A backend with one thing wrong.
struct Broken<'a> {
    hw: SimulatedHardware<'a>,
    /// The driver ignores its set-points (not enabled, but says it is).
    dead_driver: bool,
    status: DeviceStatus,
}

impl Backend for Broken<'_> {
    fn sample(&mut self, tick: u64) -> Result<Reading, BackendError> {
        let mut r = self.hw.sample(tick)?;
        r.status = r.status | self.status;
        Ok(r)
    }
    fn apply(&mut self, c: &Commands, enable: bool) -> Result<(), BackendError> {
        let c = if self.dead_driver {
            Commands::default()
        } else {
            *c
        };
        self.hw.apply(&c, enable)
    }
    fn safe_stop(&mut self) {
        self.hw.safe_stop();
    }
}

fn broken(hw: SimulatedHardware<'_>) -> Broken<'_> {
    Broken {
        hw,
        dead_driver: false,
        status: DeviceStatus::NONE,
    }
}

#[test]
fn each_failure_says_why() {
    let cfg = ActuatorConfig::paper_prototype();
    let opts = HomingOptions::default();

    // The driver applies nothing: no motion either way.
    let mut b = broken(device(&cfg, 0.05, 0.0, 0.0));
    b.dead_driver = true;
    let e = go(&mut b, &cfg, &nominal(&cfg), &opts).unwrap_err();
    assert_eq!(e.name(), "no_motion");
    assert!(
        e.to_string().contains("motor-2 encoder did not move"),
        "{e}"
    );
    assert!(e.to_string().contains("is the driver enabled?"), "{e}");

    // The motor-2 encoder counts backwards.
    let mut cal = nominal(&cfg);
    cal.rad_per_count[2] = -cal.rad_per_count[2];
    let e = go(&mut device(&cfg, 0.05, 0.0, 0.0), &cfg, &cal, &opts).unwrap_err();
    assert_eq!(e.name(), "wrong_direction", "{e}");
    assert!(e.to_string().contains("reversed"), "{e}");

    // No end stop in the plant: the rollers run past the screw's travel.
    let mut sc = Scenario::new(&cfg, Mode::Off, 1.0);
    sc.plant.spring = SpringModel::SmallDeflection;
    sc.plant.roller_stop_stiffness = 0.0;
    sc.plant.roller_stop_damping = 0.0;
    sc.controller.motor2_mode = Motor2Mode::Off;
    sc.initial.roller = Some(0.05);
    let mut hw = simulated_backend(&cfg, None, &sc).unwrap();
    let e = go(&mut hw, &cfg, &nominal(&cfg), &opts).unwrap_err();
    let CalibrationError::TravelTooLong { travel, allowed } = e else {
        panic!("{e}");
    };
    assert!(
        travel > allowed && e.to_string().contains("is the stop missing"),
        "{e}"
    );

    // The link swings.
    let mut hw = device(&cfg, 0.05, 0.0, 0.0);
    let st = State {
        w_l: 0.5,
        ..*hw.plant().state()
    };
    hw.plant_mut().set_state(st);
    let e = go(&mut hw, &cfg, &nominal(&cfg), &opts).unwrap_err();
    assert!(
        matches!(e, CalibrationError::NotAtRest { signal: "link", .. }),
        "{e}"
    );
    assert!(e.to_string().contains("no load"), "{e}");

    // A watchdog tripped before the calibration began (the first reading says so), and a
    // device fault.
    let mut b = broken(device(&cfg, 0.05, 0.0, 0.0));
    b.status = DeviceStatus::WATCHDOG_TRIPPED;
    let e = go(&mut b, &cfg, &nominal(&cfg), &opts).unwrap_err();
    assert_eq!(e.name(), "watchdog_tripped");
    assert!(
        matches!(e, CalibrationError::Safety { tick: 0, .. }),
        "{e:?}"
    );
    assert!(
        e.to_string()
            .contains("already tripped before the calibration began"),
        "{e}"
    );
    assert!(e.to_string().contains("vssea device reset"), "{e}");
    let mut b = broken(device(&cfg, 0.05, 0.0, 0.0));
    b.status = DeviceStatus::ESTOP;
    assert_eq!(
        go(&mut b, &cfg, &nominal(&cfg), &opts).unwrap_err().name(),
        "device_fault"
    );

    // Too little time.
    let quick = HomingOptions {
        timeout: 0.2,
        ..opts
    };
    let e = go(
        &mut device(&cfg, 0.05, 0.0, 0.0),
        &cfg,
        &nominal(&cfg),
        &quick,
    )
    .unwrap_err();
    assert!(matches!(e, CalibrationError::Timeout { .. }), "{e}");
    assert!(e.to_string().contains("driving the rollers"), "{e}");

    // Bad options name the field.
    let bad = HomingOptions {
        current: 50.0,
        ..opts
    };
    let e = go(
        &mut device(&cfg, 0.05, 0.0, 0.0),
        &cfg,
        &nominal(&cfg),
        &bad,
    )
    .unwrap_err();
    assert!(e.to_string().contains("homing.current = 50"), "{e}");
}

/// The host's stepped link to `addr`.
fn stepped_host(cfg: &ActuatorConfig, addr: std::net::SocketAddr) -> UdpHardware {
    let dec = SensorDecoder::new(cfg, &nominal(cfg), 50.0, 1e-3).unwrap();
    let clock = LinkClock::Stepped {
        peer_timeout: Duration::from_secs(20),
    };
    UdpHardware::connect(addr, dec, clock, Duration::from_micros(500)).unwrap()
}

/// Run `emu` in a thread until `body` is done.
fn with<T>(
    mut emu: Emulator<SimulatedHardware<'static>>,
    body: impl FnOnce() -> T,
) -> (T, Emulator<SimulatedHardware<'static>>) {
    let stop = AtomicBool::new(false);
    std::thread::scope(|s| {
        let dev = s.spawn(|| {
            emu.run(None, &stop).unwrap();
            emu
        });
        let r = body();
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        (r, dev.join().unwrap())
    })
}

#[test]
fn calibrates_through_the_emulator_over_loopback() {
    // The same procedure over sockets as in process: the same ticks, the same zeros.
    let cfg = ActuatorConfig::paper_prototype();
    let opts = EmulatorOptions {
        clock: LinkClock::STEPPED,
        ..EmulatorOptions::default()
    };
    let emu = Emulator::bind(device(&cfg, 0.06, 0.1, 0.1), "127.0.0.1:0", opts).unwrap();
    let addr = emu.local_addr().unwrap();
    let mut host = stepped_host(&cfg, addr);
    let (result, emu) = with(emu, || {
        go(&mut host, &cfg, &nominal(&cfg), &HomingOptions::default())
    });
    let (cal, rep) = result.unwrap();
    let (in_cal, in_rep) = go(
        &mut device(&cfg, 0.06, 0.1, 0.1).with_wire_precision(true),
        &cfg,
        &nominal(&cfg),
        &HomingOptions::default(),
    )
    .unwrap();
    assert_eq!((cal, rep), (in_cal, in_rep), "over the wire as in process");
    let truth = *emu.hardware().plant().state();
    let x_true = cfg.eta() * truth.q_m2;
    assert!((x_true - cfg.rollers.max).abs() < 1e-4);
    assert_eq!(host.stop_confirmed(), Some(true));
}

#[test]
fn a_watchdog_trip_during_the_calibration_says_so() {
    // The commands stop reaching the device (every one lost from the 200th frame on): its
    // watchdog trips mid-procedure, and the calibration says when.
    let cfg = ActuatorConfig::paper_prototype();
    let opts = EmulatorOptions {
        clock: LinkClock::STEPPED,
        ..EmulatorOptions::default()
    };
    let emu = Emulator::bind(device(&cfg, 0.06, 0.0, 0.0), "127.0.0.1:0", opts).unwrap();
    let addr = emu.local_addr().unwrap();
    struct Mute {
        hw: UdpHardware,
        from: u64,
        tick: u64,
    }
    impl Backend for Mute {
        fn timing(&self) -> vssea_core::plant::hardware::BackendTiming {
            self.hw.timing()
        }
        fn prepare(&mut self) -> Result<(), BackendError> {
            self.hw.prepare()
        }
        fn sample(&mut self, tick: u64) -> Result<Reading, BackendError> {
            self.tick = tick;
            self.hw.sample(tick)
        }
        fn apply(&mut self, c: &Commands, enable: bool) -> Result<(), BackendError> {
            if self.tick >= self.from {
                return Ok(()); // lost on the way
            }
            self.hw.apply(c, enable)
        }
        fn safe_stop(&mut self) {
            self.hw.safe_stop()
        }
    }
    let mut host = Mute {
        hw: stepped_host(&cfg, addr),
        from: 200,
        tick: 0,
    };
    let (result, emu) = with(emu, || {
        go(&mut host, &cfg, &nominal(&cfg), &HomingOptions::default())
    });
    let e = result.unwrap_err();
    assert_eq!(e.name(), "watchdog_tripped");
    let trip = emu.watchdog_trip().unwrap();
    // The last command answered sample 199; the trip zeroed period 204; the host reads it in
    // the sample of period 205 (its tick 205).
    assert_eq!(
        (trip.last_command_period, trip.trip_period),
        (Some(199), 204)
    );
    assert_eq!(
        e,
        CalibrationError::Safety {
            fault: vssea_core::realtime::safety::SafetyFault::WatchdogTripped,
            tick: 205
        }
    );
    assert!(
        e.to_string()
            .contains("tripped during the calibration, at tick 205"),
        "{e}"
    );
}
