//! Contract: a device obeys only its host, and a host survives an ordinary PC.
//!
//! - A session is one host's until it releases it or falls silent: a second host is refused
//!   during a run and while the first merely holds the session, and counted (`foreign`).
//! - With a shared key every frame is authenticated: a host with another key, or with none, is
//!   refused and counted (`bad_mac`); the same key works.
//! - The host can ask the device for a longer watchdog (a Config frame): the trip then comes at
//!   that timeout, in device periods.
//! - The safe stop is acknowledged: with half the commands lost on the way, the disabling
//!   command is resent until the device reports its drivers disabled.
//! - On the wall clock the announce is resent until the device answers (a lost announce does
//!   not fail the connection).
//!
//! Everything on the stepped link clock is exact under any load; the announce test uses the
//! wall clock only as a bound (its outcome does not depend on the machine's speed).

#[path = "common/loopback.rs"]
mod loopback;

use loopback::*;
use std::net::UdpSocket;
use std::time::Duration;
use vssea_core::control::Commands;
use vssea_core::link::emulator::{Emulator, EmulatorOptions};
use vssea_core::link::faults::LinkFaults;
use vssea_core::link::host::UdpHardware;
use vssea_core::link::protocol::{
    decode, encode, Calibration, DeviceStatus, LinkKey, Message, Payload, SensorDecoder,
    SensorFrame,
};
use vssea_core::link::LinkClock;
use vssea_core::plant::hardware::{Backend, BackendError};
use vssea_core::realtime::manager::{simulated_backend, RunOptions, StopReason};
use vssea_core::ActuatorConfig;

fn key(byte: u8) -> LinkKey {
    LinkKey([byte; 32])
}

fn keyed_host(
    cfg: &ActuatorConfig,
    addr: std::net::SocketAddr,
    clock: LinkClock,
    key: Option<LinkKey>,
) -> UdpHardware {
    let cal = Calibration::from_config(cfg).unwrap();
    let dec = SensorDecoder::new(cfg, &cal, 50.0, 1e-3).unwrap();
    UdpHardware::connect_with(addr, dec, clock, Duration::from_micros(800), key).unwrap()
}

#[test]
fn a_second_host_is_refused_during_a_run_and_while_the_first_holds_the_session() {
    let cfg = ActuatorConfig::paper_prototype();
    let sc = experiment(&cfg, 0.3);
    let device = simulated_backend(&cfg, None, &sc).unwrap();
    let emu = Emulator::bind(device, "127.0.0.1:0", stepped_emulator(ALIVE)).unwrap();
    let addr = emu.local_addr().unwrap();
    let cmd = Commands {
        i_m1: 0.5,
        i_m2: 0.0,
    };
    let ((), emu) = with_emulator(emu, None, || {
        // A holds the session: connected, period 0 run, idle.
        let mut a = host(&cfg, &sc, addr, stepped(ALIVE));
        a.prepare().unwrap();
        // B while A holds it: no answer (its frames are dropped and counted).
        let mut b = host(&cfg, &sc, addr, stepped(300));
        assert!(matches!(b.prepare(), Err(BackendError::NotReady { .. })));
        // A runs; B's commands during the run do not reach the plant.
        for k in 0..50 {
            a.sample(k).unwrap();
            a.apply(&cmd, true).unwrap();
            b.apply(
                &Commands {
                    i_m1: -3.0,
                    i_m2: 1.0,
                },
                true,
            )
            .unwrap();
            b.reset_watchdog();
        }
        a.safe_stop();
        assert_eq!(a.stop_confirmed(), Some(true));
    });
    let s = emu.stats();
    assert_eq!(emu.sessions(), 1, "B never got one");
    // B's announce and Step(0), 50 commands and 50 resets.
    assert_eq!(s.foreign, 2 + 50 + 50, "{s:?}");
    assert!(
        emu.hardware().last_step().currents[0] >= 0.0,
        "B's -3 A never applied"
    );
}

#[test]
fn frames_with_another_key_or_none_are_refused_and_the_same_key_works() {
    let cfg = ActuatorConfig::paper_prototype();
    let sc = experiment(&cfg, 0.2);
    let opts = EmulatorOptions {
        key: Some(key(7)),
        ..stepped_emulator(ALIVE)
    };
    let device = simulated_backend(&cfg, None, &sc).unwrap();
    let emu = Emulator::bind(device, "127.0.0.1:0", opts).unwrap();
    let addr = emu.local_addr().unwrap();
    let (log, emu) = with_emulator(emu, None, || {
        for wrong in [Some(key(8)), None] {
            let mut h = keyed_host(&cfg, addr, stepped(300), wrong);
            assert!(matches!(h.prepare(), Err(BackendError::NotReady { .. })));
        }
        let mut h = keyed_host(&cfg, addr, stepped(ALIVE), Some(key(7)));
        let log = vssea_core::realtime::manager::run_scenario(
            &cfg,
            &sc,
            &mut h,
            &mut vssea_core::realtime::clock::SteppedClock::new(),
            &RunOptions::for_config(&cfg, sc.dt).unwrap(),
            &std::sync::atomic::AtomicBool::new(false),
            &mut |_| true,
        )
        .unwrap();
        assert_eq!(h.stats().bad_mac, 0);
        log
    });
    assert_eq!(log.summary.stop, StopReason::Completed);
    assert_eq!(log.summary.stop_confirmed, Some(true));
    // Each wrong host sent an announce and a Step(0): 4 frames refused, none acted on.
    assert_eq!(emu.stats().bad_mac, 4, "{:?}", emu.stats());
    assert_eq!(emu.sessions(), 1);
    // The keyed run equals the unkeyed one: authentication changes no bit.
    let plain = in_process(&cfg, &sc, &RunOptions::for_config(&cfg, sc.dt).unwrap());
    assert_same_log(&log, &plain);
}

#[test]
fn a_requested_watchdog_timeout_is_the_device_s_and_trips_there() {
    // The host asks for 50 ms, runs 100 ticks and dies: the device holds the last command for
    // 50 ms of device time and trips at period 99 + 50 (the command taken at the start of
    // period 99, the timeout passing in the window of period 149).
    let cfg = ActuatorConfig::paper_prototype();
    let sc = experiment(&cfg, 0.5);
    let device = simulated_backend(&cfg, None, &sc).unwrap();
    let emu = Emulator::bind(device, "127.0.0.1:0", stepped_emulator(300)).unwrap();
    let addr = emu.local_addr().unwrap();
    let ((), emu) = with_emulator(emu, Some(200), || {
        let mut h = host(&cfg, &sc, addr, stepped(ALIVE));
        h.request_watchdog_timeout(50_000);
        h.prepare().unwrap();
        assert_eq!(h.device_watchdog_us(), Some(50_000));
        for k in 0..100 {
            h.sample(k).unwrap();
            h.apply(
                &Commands {
                    i_m1: 0.2,
                    i_m2: 0.0,
                },
                true,
            )
            .unwrap();
        }
        // Killed: no stop, no release.
    });
    assert_eq!(emu.watchdog().timeout_us(), 50_000);
    let trip = emu.watchdog_trip().expect("tripped after the host died");
    assert_eq!(
        (trip.last_command_period, trip.trip_period),
        (Some(99), 149)
    );
    assert_eq!(trip.tripped_us - trip.last_command_us, 50_500);
}

/// A run with 30 % of the commands lost on the way (seeded) and a 100 ms device watchdog (so
/// the losses do not trip it): how many disabling commands its safe stop sent, and the outcome.
fn lossy_run(seed: u64) -> (Outcome, u64) {
    let cfg = ActuatorConfig::paper_prototype();
    let sc = experiment(&cfg, 0.3);
    let lossy = EmulatorOptions {
        command_faults: LinkFaults {
            loss: 0.3,
            seed,
            ..LinkFaults::default()
        },
        ..stepped_emulator(ALIVE)
    };
    let opts = with_missed_reads(&cfg, &sc, 50);
    let o = run_loopback(&cfg, &sc, lossy, &opts, None, |mut h| {
        h.request_watchdog_timeout(100_000);
        h
    });
    // Data frames sent: the announce, one command per tick that sent one, the disabling
    // commands of the safe stop, the release.
    let commands = o
        .log
        .channel("enabled")
        .unwrap()
        .iter()
        .filter(|e| **e == 1.0)
        .count() as u64;
    let disables = o.host.sent - 1 - commands - 1;
    (o, disables)
}

#[test]
fn the_safe_stop_is_resent_until_the_device_reports_disabled() {
    // Seed 7 loses the first three disabling commands: each time the device still reports
    // itself enabled in the next period, so the host sends it again; the fourth gets through.
    let (o, disables) = lossy_run(7);
    assert_eq!(
        o.log.summary.stop,
        StopReason::Completed,
        "{}",
        o.log.summary.stop
    );
    assert_eq!(o.log.summary.stop_confirmed, Some(true));
    assert!(!o.emulator.is_enabled(), "the device ends disabled");
    assert_eq!(disables, 4);
    // And a seed whose first disabling command gets through sends exactly one.
    let (o, disables) = lossy_run(5);
    assert_eq!((o.log.summary.stop_confirmed, disables), (Some(true), 1));
}

#[test]
fn a_lost_announce_is_resent_until_the_device_answers() {
    // A device (a plain socket here) that ignores the first announce and starts sending its
    // sensor frames after the second one: the wall-clock prepare resends every 50 ms, so it
    // connects; the outcome does not depend on the machine's speed (2 s bound).
    let cfg = ActuatorConfig::paper_prototype();
    let sc = experiment(&cfg, 0.1);
    let device = UdpSocket::bind("127.0.0.1:0").unwrap();
    device
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    let addr = device.local_addr().unwrap();
    let mut h = host(&cfg, &sc, addr, LinkClock::Wall);
    let dev = std::thread::spawn(move || {
        let mut buf = [0u8; 128];
        let mut announces = 0;
        let mut peer = None;
        while announces < 2 {
            let (n, from) = device.recv_from(&mut buf).unwrap();
            if matches!(decode(&buf[..n]).unwrap().payload, Payload::Command(_)) {
                announces += 1;
                peer = Some(from);
            }
        }
        // Answer: a period's worth of frames, 1 ms apart.
        for seq in 0..120u32 {
            let msg = Message {
                seq,
                timestamp_us: 0,
                payload: Payload::Sensors(SensorFrame {
                    status: DeviceStatus::NONE,
                    ..SensorFrame::default()
                }),
            };
            let mut out = [0u8; 80];
            let n = encode(&msg, &mut out).unwrap();
            device.send_to(&out[..n], peer.unwrap()).unwrap();
            std::thread::sleep(Duration::from_millis(1));
        }
        announces
    });
    h.prepare().unwrap();
    assert_eq!(dev.join().unwrap(), 2);
    assert!(
        h.stats().sent >= 2,
        "the announce was resent: {:?}",
        h.stats()
    );
}
