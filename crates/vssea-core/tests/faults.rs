//! Contract: injected link faults end in their documented states, and every tick is either in
//! the log or counted as missed.
//!
//! The emulated device runs the scenario's simulated actuator in a thread behind real
//! loopback sockets; the runner drives it through `UdpHardware`. Faults are drawn from seeded
//! generators per frame (`udp::LinkFaults`), so the injected counts are reproducible; the
//! machine's load only adds stale readings and missed deadlines, which the accounting counts.
//! These tests therefore assert end states, counters and accounting, never timing; the device
//! watchdog is 50 ms and the overrun fault is off, except where the test is about them, so a
//! loaded machine cannot change the end state.
//!
//! | fault                      | documented end state                                           |
//! |----------------------------|----------------------------------------------------------------|
//! | 10 % loss each way         | completes; each lost sample is a stale reading (nothing sent), |
//! |                            | each lost command a device period without a fresh command      |
//! | 2 ms added delay           | completes; every command reaches the device after its window   |
//! |                            | (applied a period late), the link still follows the reference  |
//! | 10 % reordering            | completes; a held-back sample is stale on its tick, then       |
//! |                            | dropped as older than the one read                             |
//! | 10 % duplicates each way   | completes; every duplicate dropped, exactly as many as sent    |
//! | 10 % corrupted CRC         | completes; every corrupted frame rejected as a bad CRC         |
//! | emulator gone mid-run      | `link_lost` fault after `max_missed_reads` (50 here) stale     |
//! |                            | readings,                                                      |
//! |                            | safe stop, log kept up to the fault                            |
//! | host gone mid-run          | device watchdog trips within its timeout (+ 1 period),         |
//! |                            | currents zero, latched against new commands until a reset      |

#[path = "common/loopback.rs"]
mod loopback;

use loopback::*;
use std::time::Duration;
use vssea_core::control::Commands;
use vssea_core::link::protocol::{Calibration, DeviceStatus, SensorDecoder};
use vssea_core::link::udp::{EmulatorOptions, LinkFaults, UdpHardware};
use vssea_core::plant::hardware::{Backend, BackendError, Reading};
use vssea_core::realtime::runner::StopReason;
use vssea_core::realtime::safety::SafetyFault;
use vssea_core::ActuatorConfig;

const SECONDS: f64 = 1.0;

fn faulty(sensor: LinkFaults, command: LinkFaults) -> EmulatorOptions {
    EmulatorOptions {
        watchdog_timeout_us: 50_000,
        sensor_faults: sensor,
        command_faults: command,
        ..EmulatorOptions::default()
    }
}

fn run_with(emu: EmulatorOptions, max_missed_reads: u32) -> Outcome {
    let cfg = ActuatorConfig::paper_prototype();
    let sc = experiment(&cfg, SECONDS);
    let opts = tolerant(&cfg, &sc, max_missed_reads);
    run_loopback(&cfg, &sc, emu, &opts, None, Duration::from_millis(5), |h| h)
}

/// The run completed every tick and the link ended near the reference.
fn assert_completed(o: &Outcome, tol: f64) {
    let s = &o.log.summary;
    assert_eq!(s.stop, StopReason::Completed, "{} {s:?}", s.stop);
    assert_eq!(s.rows, (SECONDS * 1e3) as usize);
    assert_accounting(o);
    let q = o.log.channel("meas_q_l").unwrap();
    let r = o.log.channel("ref").unwrap();
    let last = (0..s.rows).rev().find(|&k| r[k].is_finite()).unwrap();
    assert!(last + 20 > s.rows, "the control ran to the end");
    // The device's frames after the host's last read are the only ones not accounted for.
    assert!(unread(o) <= 20, "{} unread", unread(o));
    assert!(
        (q[last] - r[last]).abs() < tol,
        "q_l {} ref {}",
        q[last],
        r[last]
    );
}

#[test]
fn ten_percent_loss_each_way() {
    let _serial = REAL_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let loss = |seed| LinkFaults {
        loss: 0.1,
        seed,
        ..LinkFaults::default()
    };
    // 20 stale readings in a row before link loss: at 10 % loss five in a row happen about
    // once in 10^5 ticks, but a loaded machine adds its own.
    let o = run_with(faulty(loss(1), loss(2)), 20);
    assert_completed(&o, 0.05);
    let (out, inc) = o.emulator.injected();
    eprintln!("sensor frames {out:?}\ncommands {inc:?}\nhost {:?}", o.host);
    for c in [out, inc] {
        let p = c.lost as f64 / c.frames as f64;
        assert!((0.06..0.14).contains(&p), "{c:?}");
    }
    // Every sample lost on the way is a stale reading on the host (load may add more).
    assert!(o.log.summary.stale_reads as u64 >= out.lost.saturating_sub(o.host.superseded));
    assert!(
        o.emulator.stats().missed >= inc.lost,
        "lost commands leave periods without one"
    );
}

#[test]
fn added_delay_makes_every_command_late() {
    let _serial = REAL_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let delay = LinkFaults {
        delay: Duration::from_millis(2),
        ..LinkFaults::default()
    };
    let o = run_with(faulty(delay, LinkFaults::default()), 20);
    assert_completed(&o, 0.05);
    let (out, _) = o.emulator.injected();
    assert_eq!(out.delayed, out.frames);
    let dev = o.emulator.stats();
    assert_eq!(dev.bad_crc + dev.rejected, 0);
    // Each command answers a sample two periods old: the loop lags the simulation.
    let cfg = ActuatorConfig::paper_prototype();
    let want = vssea_core::sim::run(&cfg, None, &experiment(&cfg, SECONDS)).unwrap();
    let (a, b) = (
        o.log.channel("meas_q_l").unwrap(),
        want.channel("meas_q_l").unwrap(),
    );
    let lag = (0..a.len())
        .map(|k| (a[k] - b[k]).abs())
        .fold(0.0, f64::max);
    // Measured, not asserted (it depends on the load as much as on the delay).
    eprintln!("max |q_l - q_l(sim)| with 2 ms delay: {lag:.3e} rad; device {dev:?}");
}

#[test]
fn reordered_samples_are_stale_then_dropped() {
    let _serial = REAL_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let reorder = LinkFaults {
        reorder: 0.1,
        seed: 3,
        ..LinkFaults::default()
    };
    let o = run_with(faulty(reorder, reorder), 20);
    assert_completed(&o, 0.05);
    let (out, inc) = o.emulator.injected();
    assert!(out.reordered > 50 && inc.reordered > 50, "{out:?} {inc:?}");
    // A held-back sample arrives behind a newer one: dropped, never used.
    assert!(o.host.dropped > 0, "{:?}", o.host);
    assert!(o.host.dropped <= out.reordered);
    assert!(o.emulator.stats().dropped > 0);
}

#[test]
fn duplicates_are_all_dropped() {
    let _serial = REAL_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dup = |seed| LinkFaults {
        duplicate: 0.1,
        seed,
        ..LinkFaults::default()
    };
    let o = run_with(faulty(dup(4), dup(5)), 20);
    assert_completed(&o, 0.05);
    let (out, inc) = o.emulator.injected();
    assert!(out.duplicated > 50 && inc.duplicated > 50);
    // Every duplicate that reached the host was dropped (the last frames may be unread).
    assert!(o.host.dropped <= out.duplicated, "{:?}", o.host);
    assert!(
        out.duplicated <= o.host.dropped + unread(&o),
        "{:?}",
        o.host
    );
    assert_eq!(o.emulator.stats().dropped, inc.duplicated);
}

#[test]
fn corrupted_frames_are_rejected_by_their_crc() {
    let _serial = REAL_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let bad = |seed| LinkFaults {
        corrupt_crc: 0.1,
        seed,
        ..LinkFaults::default()
    };
    let o = run_with(faulty(bad(6), bad(7)), 20);
    assert_completed(&o, 0.05);
    let (out, inc) = o.emulator.injected();
    assert!(out.corrupted > 50 && inc.corrupted > 50);
    assert!(o.host.bad_crc <= out.corrupted, "{:?}", o.host);
    assert!(out.corrupted <= o.host.bad_crc + unread(&o), "{:?}", o.host);
    assert_eq!(o.emulator.stats().bad_crc, inc.corrupted);
    assert_eq!(o.host.rejected + o.emulator.stats().rejected, 0);
}

#[test]
fn emulator_gone_mid_run_is_link_loss_and_a_safe_stop() {
    let _serial = REAL_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let cfg = ActuatorConfig::paper_prototype();
    let sc = experiment(&cfg, 2.0);
    // Link lost after 50 stale readings: the default 5 is a 5 ms device stall, which a
    // loaded machine produces by itself while the emulator is alive.
    let opts = tolerant(&cfg, &sc, 50);
    let o = run_loopback(
        &cfg,
        &sc,
        faulty(LinkFaults::default(), LinkFaults::default()),
        &opts,
        Some(500),
        Duration::ZERO,
        |h| h,
    );
    let s = o.log.summary;
    assert_eq!(s.fault, Some(SafetyFault::LinkLost { missed: 50 }), "{s:?}");
    assert!(matches!(s.stop, StopReason::Fault(_)));
    let k = s.stop_tick.unwrap() as usize;
    assert_eq!(o.emulator.periods(), 500);
    assert!(k < 2000, "{k}");
    // The last 50 readings were stale: the device had stopped sending.
    let fresh = o.log.channel("fresh").unwrap();
    let missed = o.log.channel("missed").unwrap();
    assert!((k - 49..=k).all(|j| fresh[j] == 0.0 || missed[j] == 1.0));
    assert_eq!(s.rows, k + 1);
    assert_accounting(&o);
    let last = o.log.row(k).unwrap();
    assert_eq!(last.safety_fault, 11.0);
    assert_eq!(
        (last.i_m1_cmd, last.i_m2_cmd, last.enabled),
        (0.0, 0.0, 0.0)
    );
    assert_eq!(last.stale_in_row, 50.0);
    // The safe stop went on the wire after the last command (at the fault, and again by the
    // runner's exit guard): sent = announcement + commands + 2 stops.
    let commands = o
        .log
        .channel("enabled")
        .unwrap()
        .iter()
        .filter(|&&e| e == 1.0)
        .count() as u64;
    assert_eq!(o.host.sent, 1 + commands + 2, "{:?}", o.host);
}

/// A host that is killed at tick `die_at`: from then on it sends nothing, not even a stop.
struct Killed {
    hw: UdpHardware,
    die_at: u64,
    dead: bool,
}

impl Backend for Killed {
    fn prepare(&mut self) -> Result<(), BackendError> {
        self.hw.prepare()
    }
    fn sample(&mut self, tick: u64) -> Result<Reading, BackendError> {
        self.dead |= tick >= self.die_at;
        self.hw.sample(tick)
    }
    fn apply(&mut self, c: &Commands, enable: bool) -> Result<(), BackendError> {
        if self.dead {
            return Err(BackendError::Driver { code: -9 });
        }
        self.hw.apply(c, enable)
    }
    fn safe_stop(&mut self) {}
}

impl HostWrap for Killed {
    fn inner(&self) -> &UdpHardware {
        &self.hw
    }
}

#[test]
fn host_gone_mid_run_trips_the_device_watchdog_and_latches() {
    let _serial = REAL_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let cfg = ActuatorConfig::paper_prototype();
    let sc = experiment(&cfg, 1.0);
    let opts = tolerant(&cfg, &sc, 20);
    // 30 ms: a loaded machine's host gaps must not trip it before the host is killed.
    let emu_opts = EmulatorOptions {
        watchdog_timeout_us: 30_000,
        ..EmulatorOptions::default()
    };
    let o = run_loopback(
        &cfg,
        &sc,
        emu_opts,
        &opts,
        None,
        Duration::from_millis(80),
        |hw| Killed {
            hw,
            die_at: 300,
            dead: false,
        },
    );
    let s = o.log.summary;
    assert!(matches!(s.stop, StopReason::Backend(_)), "{}", s.stop);
    assert_accounting(&o);
    let emu = &o.emulator;
    let trip = emu.watchdog_trip().expect("the watchdog tripped");
    let timeout = emu.watchdog().timeout_us();
    assert!(trip.tripped_us - trip.last_command_us > timeout, "{trip:?}");
    let periods = timeout / 1000;
    let last = trip.last_command_period.unwrap();
    assert!(
        trip.trip_period <= last + periods + 1,
        "zeroed {} periods after the last command: {trip:?}",
        trip.trip_period - last
    );
    eprintln!(
        "trip {} us after the last command ({} periods); {trip:?}",
        trip.tripped_us - trip.last_command_us,
        trip.trip_period - last
    );
    assert_eq!(emu.applied(), Commands::default());
    assert_eq!(emu.hardware().last_step().currents, [0.0, 0.0]);
    assert!(emu.watchdog().tripped());
}

#[test]
fn a_tripped_watchdog_stays_latched_until_reset() {
    let _serial = REAL_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let cfg = ActuatorConfig::paper_prototype();
    let sc = experiment(&cfg, 1.0);
    let device = vssea_core::realtime::runner::simulated_backend(&cfg, None, &sc).unwrap();
    // 30 ms: long enough that a loaded machine does not trip it while the host talks.
    let opts = EmulatorOptions {
        watchdog_timeout_us: 30_000,
        ..EmulatorOptions::default()
    };
    let emu = vssea_core::link::udp::Emulator::bind(device, "127.0.0.1:0", opts).unwrap();
    let addr = emu.local_addr().unwrap();
    let cal = Calibration::from_config(&cfg).unwrap();
    let dec = SensorDecoder::new(&cfg, &cal, 50.0, 1e-3).unwrap();
    let mut hw = UdpHardware::connect(addr, dec, Duration::from_millis(20)).unwrap();
    with_emulator(emu, None, || {
        let cmd = Commands {
            i_m1: 0.5,
            i_m2: 0.0,
        };
        let status = |hw: &mut UdpHardware, n: usize, c: Option<&Commands>| {
            for _ in 0..n {
                hw.sample(0).unwrap();
                if let Some(c) = c {
                    hw.apply(c, true).unwrap();
                }
            }
            hw.device_status()
        };
        assert!(status(&mut hw, 30, Some(&cmd)).contains(DeviceStatus::ENABLED));
        std::thread::sleep(Duration::from_millis(60)); // silent: the watchdog trips
        let st = status(&mut hw, 5, None);
        assert!(st.contains(DeviceStatus::WATCHDOG_TRIPPED), "{st:?}");
        // New enabling commands do not clear it.
        let st = status(&mut hw, 30, Some(&cmd));
        assert!(st.contains(DeviceStatus::WATCHDOG_TRIPPED) && !st.contains(DeviceStatus::ENABLED));
        hw.reset_watchdog();
        let st = status(&mut hw, 30, Some(&cmd));
        assert!(st.contains(DeviceStatus::ENABLED), "{st:?}");
        assert!(!st.contains(DeviceStatus::WATCHDOG_TRIPPED), "{st:?}");
        hw.safe_stop();
    });
}
