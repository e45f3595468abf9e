//! Contract: the device emulator's host sessions and its watchdog record, over real loopback
//! sockets (the emulator in a thread).
//!
//! - A valid frame from a new sender address starts a new host session: a second host whose
//!   sequence starts at 1 again (a run after a calibration, a runner after a killed one) is
//!   heard, and the watchdog latch survives the change of host.
//! - With `hold_until_enabled` the world clock (plant and load profile) waits for the first
//!   enabling command, so a run with a time-dependent load lines up with `sim::run` tick for
//!   tick; the held periods are counted.
//!
//! (The watchdog record of a trip detected inside `Watchdog::command` is a unit test in
//! `udp.rs`: it needs the device's frame handling without its clock.)
//!
//! These tests assert states and counters, never timing: the waits are generous (a loaded
//! 2-core machine can stall a thread for tens of ms) and a silence that trips the watchdog
//! only gets more certain on a slower machine.

use std::time::{Duration, Instant};
use vssea_core::control::{Commands, Mode, Motor2Mode};
use vssea_core::link::protocol::{Calibration, DeviceStatus, SensorDecoder};
use vssea_core::link::udp::{Emulator, EmulatorOptions, UdpHardware};
use vssea_core::plant::dynamics::SpringModel;
use vssea_core::realtime::runner::simulated_backend;
use vssea_core::sim::Scenario;
use vssea_core::ActuatorConfig;

#[path = "common/loopback.rs"]
mod loopback;

/// One at a time: each test runs an emulator in real time.
use loopback::{with_emulator, REAL_TIME};

fn world(cfg: &ActuatorConfig) -> Scenario<'static> {
    let mut sc = Scenario::new(cfg, Mode::GearPosition, 1.0);
    sc.plant.spring = SpringModel::SmallDeflection;
    sc.controller.motor2_mode = Motor2Mode::Off;
    sc
}

fn host(cfg: &ActuatorConfig, addr: std::net::SocketAddr) -> UdpHardware {
    let cal = Calibration::from_config(cfg).unwrap();
    let dec = SensorDecoder::new(cfg, &cal, 50.0, 1e-3).unwrap();
    // A generous read timeout: a loaded machine may stall the emulator thread.
    UdpHardware::connect(addr, dec, Duration::from_millis(50)).unwrap()
}

/// Read until `pred(status)` holds or `limit` passes; returns whether it held.
fn read_until(hw: &mut UdpHardware, limit: Duration, pred: impl Fn(DeviceStatus) -> bool) -> bool {
    let end = Instant::now() + limit;
    while Instant::now() < end {
        vssea_core::plant::hardware::Hardware::read(hw);
        if hw.fresh() && pred(hw.device_status()) {
            return true;
        }
    }
    false
}

fn send(hw: &mut UdpHardware, i_m1: f64) {
    vssea_core::plant::hardware::Hardware::write(hw, &Commands { i_m1, i_m2: 0.0 });
}

/// Send an enabling command (`hw` must be set enabled) until a sensor frame reports the device
/// ENABLED (at most 2 s); returns whether it did. The first command the device takes is what
/// the tests need; resending only ends once it has been taken.
fn enable(hw: &mut UdpHardware, i_m1: f64) -> bool {
    let end = Instant::now() + Duration::from_secs(2);
    while Instant::now() < end {
        send(hw, i_m1);
        if read_until(hw, Duration::from_millis(5), |st| {
            st.contains(DeviceStatus::ENABLED)
        }) {
            return true;
        }
    }
    false
}

#[test]
fn a_new_host_address_starts_a_new_session_and_the_latch_stays() {
    let _serial = REAL_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let cfg = ActuatorConfig::paper_prototype();
    let sc = world(&cfg);
    let opts = EmulatorOptions {
        // Short enough to trip in the test's silence, long against a loaded machine's
        // stalls while the hosts talk (they only need the device to answer).
        watchdog_timeout_us: 20_000,
        ..EmulatorOptions::default()
    };
    let emu = Emulator::bind(
        simulated_backend(&cfg, None, &sc).unwrap(),
        "127.0.0.1:0",
        opts,
    )
    .unwrap();
    let addr = emu.local_addr().unwrap();
    let ((), emu) = with_emulator(emu, None, || {
        // Host A: 300 frames (its sequence far past 1), then it enables motor 1 and dies.
        let mut a = host(&cfg, addr);
        assert!(a.wait_for_device(Duration::from_secs(2)).unwrap());
        for _ in 0..300 {
            send(&mut a, 0.0);
        }
        assert!(read_until(&mut a, Duration::from_secs(2), |_| true));
        // Enable (repeated until the device reports it: on a loaded machine one datagram can
        // land while the device is not listening), then silence.
        a.set_enabled(true);
        assert!(enable(&mut a, 0.3), "the device never reported ENABLED");
        assert!(
            read_until(&mut a, Duration::from_secs(5), |st| st
                .contains(DeviceStatus::WATCHDOG_TRIPPED)),
            "host A's silence must trip the watchdog"
        );
        drop(a);
        // Host B: a fresh socket whose sequence starts at 1 again. It is heard (the device
        // sends to it), and its enabling commands do not clear the latch.
        let mut b = host(&cfg, addr);
        assert!(
            b.wait_for_device(Duration::from_secs(2)).unwrap(),
            "the device never answered the second host"
        );
        b.set_enabled(true);
        for _ in 0..20 {
            send(&mut b, 0.3);
            vssea_core::plant::hardware::Hardware::read(&mut b);
        }
        assert!(read_until(&mut b, Duration::from_secs(2), |st| st
            .contains(DeviceStatus::WATCHDOG_TRIPPED)
            && !st.contains(DeviceStatus::ENABLED)));
        // Only the explicit reset clears it; then host B's commands are applied (sent
        // between reads, so the re-armed watchdog stays fed).
        b.reset_watchdog();
        let end = Instant::now() + Duration::from_secs(5);
        let mut enabled = false;
        while !enabled && Instant::now() < end {
            send(&mut b, 0.3);
            vssea_core::plant::hardware::Hardware::read(&mut b);
            let st = b.device_status();
            enabled = b.fresh()
                && st.contains(DeviceStatus::ENABLED)
                && !st.contains(DeviceStatus::WATCHDOG_TRIPPED);
        }
        assert!(enabled, "host B enables after its reset");
        b.stop();
    });
    assert_eq!(emu.sessions(), 2);
}

#[test]
fn the_world_clock_waits_for_the_first_enabling_command() {
    let _serial = REAL_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let cfg = ActuatorConfig::paper_prototype();
    let mut sc = world(&cfg);
    // A load that would move the link from the world's first tick.
    sc.load = vssea_core::control::profile::Profile::Constant(2.0);
    let opts = EmulatorOptions {
        watchdog_timeout_us: 1_000_000, // the host only reads here: no trip wanted
        hold_until_enabled: true,
        ..EmulatorOptions::default()
    };
    let emu = Emulator::bind(
        simulated_backend(&cfg, None, &sc).unwrap(),
        "127.0.0.1:0",
        opts,
    )
    .unwrap();
    let addr = emu.local_addr().unwrap();
    let ((), emu) = with_emulator(emu, None, || {
        let mut h = host(&cfg, addr);
        assert!(h.wait_for_device(Duration::from_secs(2)).unwrap());
        // Disabling commands and reads for a while: the world is sampled, never stepped.
        let first = vssea_core::plant::hardware::Hardware::read(&mut h);
        for _ in 0..100 {
            send(&mut h, 0.0);
            vssea_core::plant::hardware::Hardware::read(&mut h);
        }
        let held = vssea_core::plant::hardware::Hardware::read(&mut h);
        assert_eq!(held.counts, first.counts, "the held world does not move");
        // One enabling command (zero current) starts the clock; the load then moves the link.
        h.set_enabled(true);
        assert!(enable(&mut h, 0.0), "the device never reported ENABLED");
        h.set_enabled(false);
        send(&mut h, 0.0);
        let end = Instant::now() + Duration::from_secs(5);
        let mut moved = false;
        while !moved && Instant::now() < end {
            let s = vssea_core::plant::hardware::Hardware::read(&mut h);
            moved = h.fresh() && s.counts[1] != first.counts[1];
        }
        assert!(moved, "the load moves the link once the clock runs");
    });
    assert!(emu.held_periods() >= 100, "{}", emu.held_periods());
    assert!(emu.world_ticks() > 0);
    assert_eq!(emu.held_periods() + emu.world_ticks(), emu.periods());
    assert_eq!(emu.hardware().plant().tick(), emu.world_ticks());
}

#[test]
fn a_time_dependent_load_over_udp_matches_the_simulation_tick_for_tick() {
    let _serial = REAL_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let cfg = ActuatorConfig::paper_prototype();
    // The gear held at 0 on the soft spring (motor 2 off: rollers at the soft end), a 2 Nm
    // load step at 0.3 s: the link deflects ~0.1 rad from that tick on.
    let mut sc = world(&cfg);
    sc.duration = 0.8;
    sc.load = vssea_core::control::profile::Profile::Step {
        time: 0.3,
        before: 0.0,
        after: 2.0,
    };
    let opts = loopback::tolerant(&cfg, &sc, 50);
    let emu_opts = EmulatorOptions {
        watchdog_timeout_us: 50_000, // a loaded machine must not trip it
        hold_until_enabled: true,
        ..EmulatorOptions::default()
    };
    let o = loopback::run_loopback(
        &cfg,
        &sc,
        emu_opts,
        &opts,
        None,
        Duration::from_millis(5),
        |h| h,
    );
    loopback::assert_accounting(&o);
    assert_eq!(
        o.log.summary.stop,
        vssea_core::realtime::runner::StopReason::Completed
    );
    // Held while the host prepared (it watches 50 frames before its clock starts).
    assert!(
        o.emulator.held_periods() >= 50,
        "{}",
        o.emulator.held_periods()
    );
    let sim = vssea_core::sim::run(&cfg, None, &sc).unwrap();
    let want = sim.channel("meas_q_l").unwrap();
    let got = o.log.channel("meas_q_l").unwrap();
    let fresh = o.log.channel("fresh").unwrap();
    // The tick at which the link first moves 0.01 rad: the load step's, within 3 ticks (a
    // late first command or skipped deadlines shift the device against the host by a tick
    // each); without the hold it would come 50+ ticks early.
    let first =
        |v: &[f64], ok: &dyn Fn(usize) -> bool| (0..v.len()).find(|&k| ok(k) && v[k].abs() > 0.01);
    let k_sim = first(want, &|_| true).expect("the simulated link moves");
    let k_udp = first(got, &|k| fresh[k] == 1.0).expect("the device's link moves");
    assert!(k_sim >= 300, "{k_sim}");
    assert!(k_udp.abs_diff(k_sim) <= 3, "udp {k_udp}, sim {k_sim}");
    // And the whole trajectory within the tolerance of runner_udp.rs (late commands).
    let err = (0..got.len())
        .filter(|&k| fresh[k] == 1.0)
        .map(|k| (got[k] - want[k]).abs())
        .fold(0.0, f64::max);
    assert!(err < 2e-2, "max |q_l - sim| = {err}");
}
