//! Contract: the whole host -> socket -> device path on loopback. The simulated actuator runs
//! behind the protocol in real time (`udp::Emulator`, in a thread here), the controller runs
//! against `udp::UdpHardware`, and the result matches the same experiment in pure simulation;
//! the device watchdog zeroes the currents when the host goes silent and stays latched until
//! an explicit reset.
//!
//! Both tests run in real time over sockets and depend on the machine keeping up with a 1 ms
//! period (on a loaded 2-core machine the device misses command windows and the tests fail),
//! so they are `#[ignore]`d in the default `cargo test` (CI): the project keeps timing out of unit
//! tests. Run them on an idle machine with
//! `cargo test -p vssea-core --release --test protocol_udp -- --ignored --test-threads=1`.

use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};
use vssea_core::control::profile::Profile;
use vssea_core::control::{ActuatorController, Commands, Mode, Motor2Mode, References};
use vssea_core::link::protocol::{Calibration, DeviceStatus, SensorDecoder};
use vssea_core::link::udp::{Emulator, EmulatorOptions, UdpHardware};
use vssea_core::plant::dynamics::{Plant, SpringModel, State};
use vssea_core::plant::hardware::{Hardware, SimulatedHardware};
use vssea_core::plant::sensors::SensorModel;
use vssea_core::sim::{run, Channel, Scenario};
use vssea_core::ActuatorConfig;

fn scenario(cfg: &ActuatorConfig, duration: f64) -> Scenario<'static> {
    let mut sc = Scenario::new(cfg, Mode::GearPosition, duration);
    sc.plant.spring = SpringModel::SmallDeflection;
    sc.controller.motor2_mode = Motor2Mode::Off;
    sc.reference = Profile::Step {
        time: 0.05,
        before: 0.0,
        after: 0.2,
    };
    sc
}

/// The simulated actuator of `sc`, as `sim::run` sets it up (rollers at the soft end).
fn device(cfg: &ActuatorConfig, sc: &Scenario<'static>) -> SimulatedHardware<'static> {
    let mut plant = Plant::new(cfg, None, &sc.plant, None, sc.dt, sc.substeps).unwrap();
    plant.set_state(State::at_rest(cfg, 0.0, 0.0, cfg.rollers.max));
    let sensors = SensorModel::new(cfg, &sc.sensors, sc.dt).unwrap();
    SimulatedHardware::new(plant, sensors, sc.load)
}

#[path = "common/loopback.rs"]
mod loopback;

/// One at a time: each test runs an emulator in real time.
use loopback::{with_emulator, REAL_TIME};

fn host(cfg: &ActuatorConfig, sc: &Scenario<'_>, addr: std::net::SocketAddr) -> UdpHardware {
    let cal = Calibration::from_config(cfg).unwrap();
    let dec = SensorDecoder::new(cfg, &cal, sc.sensors.velocity_cutoff, sc.dt).unwrap();
    UdpHardware::connect(addr, dec, Duration::from_millis(20)).unwrap()
}

#[test]
#[ignore = "real time over loopback; see the module docs"]
fn an_experiment_over_loopback_matches_the_simulation() {
    let _serial = REAL_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let cfg = ActuatorConfig::paper_prototype();
    let sc = scenario(&cfg, 0.4);
    let n = sc.ticks();
    let sim = run(&cfg, None, &sc).unwrap();

    let stop = AtomicBool::new(false);
    let mut emu =
        Emulator::bind(device(&cfg, &sc), "127.0.0.1:0", EmulatorOptions::default()).unwrap();
    let addr = emu.local_addr().unwrap();
    let mut hw = host(&cfg, &sc, addr);
    hw.set_enabled(true);
    let mut ctl = ActuatorController::new(&cfg, &sc.controller, sc.dt).unwrap();
    let (gear, emu) = std::thread::scope(|s| {
        // One period to let the announcement reach the device, then n periods of experiment.
        let device = s.spawn(|| {
            emu.run(Some(n as u64 + 1), &stop).unwrap();
            emu
        });
        let mut gear = Vec::with_capacity(n);
        for k in 0..n {
            let s = hw.read();
            let refs = References {
                motor1: sc.reference.at(k as u64, sc.dt),
                motor2: sc.stiffness.at(k as u64, sc.dt),
            };
            let (cmd, _) = ctl.update(&s, &refs);
            hw.write(&cmd);
            gear.push(s.q_g);
        }
        hw.stop();
        (gear, device.join().unwrap())
    });
    let stats = hw.stats();
    let dev = emu.stats();
    assert!(!emu.watchdog().tripped(), "{:?}", hw.device_status());
    assert!(stats.missed <= 1, "host missed {stats:?}");
    assert_eq!(
        stats.bad_crc + stats.rejected + dev.bad_crc + dev.rejected,
        0
    );
    // Every sample answered within the device's window, except those a loaded machine delays.
    let want = sim.get(Channel::MeasGear);
    let err = gear
        .iter()
        .zip(want)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    eprintln!(
        "max |q_g(udp) - q_g(sim)| = {err:.3e} rad over {n} ticks; host {stats:?}; device {dev:?}"
    );
    // A punctual link differs from the simulation only by the f32 rounding of the currents
    // (at most a count or two of the motor-1 encoder, 1.6e-5 rad each at the gear). The
    // device's last period is never answered. A command that misses the device's window
    // acts one period late; on a loaded machine a few do, and the stated tolerance for
    // that case is 5e-3 rad (2.5 % of the step).
    let count = std::f64::consts::TAU / (4000.0 * cfg.gear.ratio);
    if dev.missed <= 1 {
        assert!(err <= 2.0 * count + 1e-12, "punctual link, err {err}");
    }
    assert!(err < 5e-3, "err {err}");
    assert!(dev.missed < n as u64 / 4, "device missed {dev:?}");
    assert!((gear[n - 1] - 0.2).abs() < 0.02, "{}", gear[n - 1]);
}

#[test]
#[ignore = "real time over loopback; see the module docs"]
fn the_device_watchdog_zeroes_and_latches() {
    let _serial = REAL_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let cfg = ActuatorConfig::paper_prototype();
    let sc = scenario(&cfg, 1.0);
    let emu = Emulator::bind(device(&cfg, &sc), "127.0.0.1:0", EmulatorOptions::default()).unwrap();
    let addr = emu.local_addr().unwrap();
    let mut hw = host(&cfg, &sc, addr);
    hw.set_enabled(true);
    let ((), emu) = with_emulator(emu, None, || {
        let cmd = Commands {
            i_m1: 0.5,
            i_m2: 0.0,
        };
        for _ in 0..50 {
            hw.read();
            hw.write(&cmd);
        }
        assert!(hw.device_status().contains(DeviceStatus::ENABLED));
        // The host goes silent; the device must trip within its 5 ms timeout.
        let silent = Instant::now();
        std::thread::sleep(Duration::from_millis(8));
        let mut tripped = false;
        for _ in 0..20 {
            hw.read();
            if hw.device_status().contains(DeviceStatus::WATCHDOG_TRIPPED) {
                tripped = true;
                break;
            }
        }
        assert!(tripped, "no trip {:?} after silence", silent.elapsed());
        // Latched: commands do not clear it, and the currents stay zero.
        for _ in 0..20 {
            hw.read();
            hw.write(&cmd);
        }
        let st = hw.device_status();
        assert!(st.contains(DeviceStatus::WATCHDOG_TRIPPED) && !st.contains(DeviceStatus::ENABLED));
        assert_eq!(hw.read().i_m1, 0.0, "measured current after the trip");
        // An explicit reset clears it; the next command enables again.
        hw.reset_watchdog();
        for _ in 0..20 {
            hw.read();
            hw.write(&cmd);
        }
        let st = hw.device_status();
        assert!(!st.contains(DeviceStatus::WATCHDOG_TRIPPED), "{st:?}");
        assert!(st.contains(DeviceStatus::ENABLED), "{st:?}");
        hw.stop();
        for _ in 0..20 {
            hw.read();
            if !hw.device_status().contains(DeviceStatus::ENABLED) {
                break;
            }
        }
    });
    assert_eq!(emu.applied(), Commands::default());
    assert!(emu.hardware().last_step().currents == [0.0, 0.0]);
}
