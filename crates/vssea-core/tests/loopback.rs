//! Contract: the whole host -> socket -> device path on loopback, in virtual time. The
//! simulated actuator runs behind the protocol (`link::emulator::Emulator`, in a thread), the
//! run manager drives it through `link::host::UdpHardware`, and both ends run on the stepped
//! link clock: real UDP frames cross the loopback, but a period ends only when both sides have
//! done their part. Every outcome here is exact and the same under any load of the machine.
//!
//! | case                       | exact outcome                                                   |
//! |----------------------------|-----------------------------------------------------------------|
//! | a 10 s experiment          | the log equals the in-process run bit for bit, every channel   |
//! | 10 % loss each way         | completes; each lost sample is one stale reading; the same     |
//! |                            | seeds give the same log bit for bit                             |
//! | 2 ms sensor delay          | every reading is the sample of two periods before              |
//! | 10 % reordering            | each held-back sample is stale on its tick, then dropped       |
//! | 10 % duplicates each way   | every duplicate dropped, exactly as many as sent               |
//! | 10 % corrupted CRC         | every corrupted frame rejected as a bad CRC                     |
//! | emulator gone after 500    | `link_lost` at tick 500 + max_missed_reads - 1, safe stop       |
//! | host gone at tick 300      | device watchdog trips 5 periods after the last command         |
//! | a second host              | refused while the first holds the session; after a trip a new  |
//! |                            | session cannot clear the latch, a watchdog reset can           |
//! | a stepped host, wall device| refused with the reason                                         |

#[path = "common/loopback.rs"]
mod loopback;

use loopback::*;
use std::time::Duration;
use vssea_core::control::profile::Profile;
use vssea_core::control::Commands;
use vssea_core::link::emulator::{Emulator, EmulatorOptions};
use vssea_core::link::faults::LinkFaults;
use vssea_core::link::host::UdpHardware;
use vssea_core::link::protocol::DeviceStatus;
use vssea_core::link::LinkClock;
use vssea_core::plant::hardware::{Backend, BackendError, Reading};
use vssea_core::realtime::manager::{simulated_backend, RunOptions, StopReason};
use vssea_core::realtime::safety::SafetyFault;
use vssea_core::ActuatorConfig;

const SECONDS: f64 = 1.0;

fn faulty(sensor: LinkFaults, command: LinkFaults) -> EmulatorOptions {
    EmulatorOptions {
        sensor_faults: sensor,
        command_faults: command,
        ..stepped_emulator(ALIVE)
    }
}

fn run_with(emu: EmulatorOptions) -> Outcome {
    let cfg = ActuatorConfig::paper_prototype();
    let sc = experiment(&cfg, SECONDS);
    // 20 stale readings in a row before link loss: a seeded pattern of 10 % loss has no run
    // of five (checked by the exact counts below), but a test of counting must not depend on it.
    let opts = with_missed_reads(&cfg, &sc, 20);
    run_loopback(&cfg, &sc, emu, &opts, None, |h| h)
}

/// The run completed every tick, the device confirmed the safe stop, and the link ended near
/// the reference.
fn assert_completed(o: &Outcome) {
    let s = &o.log.summary;
    assert_eq!(s.stop, StopReason::Completed, "{} {s:?}", s.stop);
    assert_eq!(s.rows, o.log.capacity);
    assert_eq!(
        s.stop_confirmed,
        Some(true),
        "the device confirmed the safe stop"
    );
    assert!(s.virtual_time);
    assert_accounting(o);
    let q = o.log.channel("meas_q_l").unwrap();
    let r = o.log.channel("ref").unwrap();
    let k = s.rows - 1;
    assert!((q[k] - r[k]).abs() < 0.05, "q_l {} ref {}", q[k], r[k]);
}

#[test]
fn a_ten_second_experiment_through_sockets_equals_the_in_process_run_bit_for_bit() {
    // Link-position tracking with a load step at 6 s (the world's clock starts with the
    // host's first period, so a time-dependent load lines up tick for tick).
    let cfg = ActuatorConfig::paper_prototype();
    let mut sc = experiment(&cfg, 10.0);
    sc.load = Profile::Step {
        time: 6.0,
        before: 0.0,
        after: 2.0,
    };
    let opts = RunOptions::for_config(&cfg, sc.dt).unwrap();
    let o = run_loopback(&cfg, &sc, stepped_emulator(ALIVE), &opts, None, |h| h);
    assert_completed(&o);
    assert_eq!(o.log.summary.stale_reads, 0);
    let want = in_process(&cfg, &sc, &opts);
    assert_same_log(&o.log, &want);
    // Every frame the device sent was read; every command it got was fresh and on time.
    let dev = o.emulator.stats();
    assert_eq!(dev.sent, o.host.received, "{dev:?} {:?}", o.host);
    assert_eq!(o.host.superseded + o.host.dropped + o.host.bad_crc, 0);
    assert_eq!(dev.dropped + dev.bad_crc + dev.rejected + dev.foreign, 0);
    // Periods finished: the 10 000 of the run (the one the safe stop confirmed on stays open
    // when the host releases the session); each had its command.
    assert_eq!(o.emulator.periods(), 10_000);
    assert_eq!(dev.missed, 0);
}

#[test]
fn ten_percent_loss_each_way_is_exact_and_reproducible() {
    let loss = |seed| LinkFaults {
        loss: 0.1,
        seed,
        ..LinkFaults::default()
    };
    let o = run_with(faulty(loss(1), loss(2)));
    assert_completed(&o);
    let (out, inc) = o.emulator.injected();
    for c in [out, inc] {
        let p = c.lost as f64 / c.frames as f64;
        assert!((0.06..0.14).contains(&p), "{c:?}");
    }
    // Every sample lost on the way is exactly one stale reading on the host.
    assert_eq!(
        o.log.summary.stale_reads as u64, out.lost,
        "{out:?} {:?}",
        o.host
    );
    // The same seeds, the same run: bit for bit.
    let again = run_with(faulty(loss(1), loss(2)));
    assert_same_log(&o.log, &again.log);
    assert_eq!(again.emulator.injected(), (out, inc));
    assert_eq!(again.host, o.host);
}

#[test]
fn a_sensor_delay_of_two_periods_makes_every_reading_two_periods_old() {
    let delay = LinkFaults {
        delay: Duration::from_millis(2),
        ..LinkFaults::default()
    };
    let o = run_with(faulty(delay, LinkFaults::default()));
    let s = &o.log.summary;
    assert_eq!(s.stop, StopReason::Completed, "{}", s.stop);
    assert_accounting(&o);
    let (out, _) = o.emulator.injected();
    assert_eq!(out.delayed, out.frames);
    // Ticks 0 and 1 have nothing yet; from tick 2 on, tick k reads sample k - 2.
    assert_eq!(s.stale_reads, 2);
    let st = o.log.channel("sample_tick").unwrap();
    for (k, &got) in st.iter().enumerate().skip(2) {
        assert_eq!(got, (k - 2) as f64, "tick {k}");
    }
}

#[test]
fn reordered_samples_are_stale_then_dropped() {
    let reorder = LinkFaults {
        reorder: 0.1,
        seed: 3,
        ..LinkFaults::default()
    };
    let o = run_with(faulty(reorder, reorder));
    assert_completed(&o);
    let (out, inc) = o.emulator.injected();
    assert!(out.reordered > 50 && inc.reordered > 50, "{out:?} {inc:?}");
    // A held-back sample is missing on its own tick and arrives behind the next: dropped.
    assert_eq!(o.log.summary.stale_reads as u64, out.reordered);
    assert_eq!(o.host.dropped, out.reordered, "{:?}", o.host);
    assert_eq!(o.emulator.stats().dropped, inc.reordered);
}

#[test]
fn duplicates_are_all_dropped() {
    let dup = |seed| LinkFaults {
        duplicate: 0.1,
        seed,
        ..LinkFaults::default()
    };
    let o = run_with(faulty(dup(4), dup(5)));
    assert_completed(&o);
    assert_eq!(o.log.summary.stale_reads, 0);
    let (out, inc) = o.emulator.injected();
    assert!(out.duplicated > 50 && inc.duplicated > 50);
    // A duplicate sample comes in the same period as its original with the same sequence
    // number: dropped as not newer.
    assert_eq!(o.host.dropped, out.duplicated, "{:?}", o.host);
    assert_eq!(o.emulator.stats().dropped, inc.duplicated);
    // Duplicates change nothing: the log is the clean run's.
    let clean = run_with(stepped_emulator(ALIVE));
    assert_same_log(&o.log, &clean.log);
}

#[test]
fn corrupted_frames_are_rejected_by_their_crc() {
    let bad = |seed| LinkFaults {
        corrupt_crc: 0.1,
        seed,
        ..LinkFaults::default()
    };
    let o = run_with(faulty(bad(6), bad(7)));
    assert_completed(&o);
    let (out, inc) = o.emulator.injected();
    assert!(out.corrupted > 50 && inc.corrupted > 50);
    assert_eq!(o.host.bad_crc, out.corrupted, "{:?}", o.host);
    assert_eq!(o.log.summary.stale_reads as u64, out.corrupted);
    assert_eq!(o.emulator.stats().bad_crc, inc.corrupted);
    assert_eq!(o.host.rejected + o.emulator.stats().rejected, 0);
}

#[test]
fn emulator_gone_mid_run_is_link_loss_at_an_exact_tick_and_a_safe_stop() {
    let cfg = ActuatorConfig::paper_prototype();
    let sc = experiment(&cfg, 2.0);
    let opts = RunOptions::for_config(&cfg, sc.dt).unwrap();
    let max = opts.limits.max_missed_reads;
    // The host waits 300 ms for the dead device's Step, then counts it gone.
    let emu = stepped_emulator(ALIVE);
    let o = {
        let device = simulated_backend(&cfg, None, &sc).unwrap();
        let emulator = Emulator::bind(device, "127.0.0.1:0", emu).unwrap();
        let addr = emulator.local_addr().unwrap();
        let mut hw = host(&cfg, &sc, addr, stepped(300));
        let (log, emulator) = with_emulator(emulator, Some(500), || {
            vssea_core::realtime::manager::run_scenario(
                &cfg,
                &sc,
                &mut hw,
                &mut vssea_core::realtime::clock::SteppedClock::new(),
                &opts,
                &std::sync::atomic::AtomicBool::new(false),
                &mut |_| true,
            )
            .unwrap()
        });
        Outcome {
            log,
            host: hw.stats(),
            emulator,
        }
    };
    let s = &o.log.summary;
    assert_eq!(
        s.fault,
        Some(SafetyFault::LinkLost { missed: max }),
        "{s:?}"
    );
    assert_eq!(o.emulator.periods(), 500);
    let k = 500 + u64::from(max) - 1;
    assert_eq!(s.stop_tick, Some(k));
    assert_eq!(s.rows as u64, k + 1);
    assert_eq!(o.host.peer_timeouts, 1);
    assert_eq!(s.stop_confirmed, Some(false), "nobody confirmed the stop");
    assert_accounting(&o);
    let last = o.log.row(k as usize).unwrap();
    assert_eq!(
        last.safety_fault,
        f64::from(SafetyFault::LinkLost { missed: max }.code())
    );
    assert_eq!(
        (last.i_m1_cmd, last.i_m2_cmd, last.enabled),
        (0.0, 0.0, 0.0)
    );
    assert_eq!(last.stale_in_row, f64::from(max));
    assert_eq!(o.log.row(499).unwrap().fresh, 1.0);
}

/// A host that is killed at tick `die_at`: from then on it sends nothing, not even a stop.
struct Killed {
    hw: UdpHardware,
    die_at: u64,
}

impl Backend for Killed {
    fn timing(&self) -> vssea_core::plant::hardware::BackendTiming {
        self.hw.timing()
    }
    fn prepare(&mut self) -> Result<(), BackendError> {
        self.hw.prepare()
    }
    fn sample(&mut self, tick: u64) -> Result<Reading, BackendError> {
        if tick >= self.die_at {
            return Err(BackendError::Driver { code: -9 });
        }
        self.hw.sample(tick)
    }
    fn apply(&mut self, c: &Commands, enable: bool) -> Result<(), BackendError> {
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
fn host_gone_mid_run_trips_the_device_watchdog_at_its_timeout_in_periods() {
    let cfg = ActuatorConfig::paper_prototype();
    let sc = experiment(&cfg, 1.0);
    let opts = RunOptions::for_config(&cfg, sc.dt).unwrap();
    // The device waits 300 ms for the dead host's Step, then runs on at wall pace, as a
    // device on its own would, until its watchdog trips; it dies 20 periods later.
    let o = run_loopback(&cfg, &sc, stepped_emulator(300), &opts, Some(320), |hw| {
        Killed { hw, die_at: 300 }
    });
    assert!(matches!(o.log.summary.stop, StopReason::Backend(_)));
    let emu = &o.emulator;
    assert_eq!(emu.stats().peer_timeouts, 1);
    let trip = emu.watchdog_trip().expect("the watchdog tripped");
    // The last command answered sample 299 and was taken at the start of period 299; the
    // 5 ms timeout passes at the window's end of period 304 (5.5 ms later): the device held
    // the last command over periods 300-303 and zeroes period 304 on.
    assert_eq!(trip.last_command_period, Some(299));
    assert_eq!(trip.trip_period, 304);
    assert_eq!(trip.last_command_us, 299_000);
    assert_eq!(trip.tripped_us, 304_500);
    assert_eq!(emu.applied(), Commands::default());
    assert_eq!(emu.hardware().last_step().currents, [0.0, 0.0]);
    assert!(emu.watchdog().tripped());
}

/// Read one period from a host, optionally sending a command after it.
fn period(hw: &mut UdpHardware, tick: u64, c: Option<&Commands>) -> DeviceStatus {
    hw.sample(tick).unwrap();
    if let Some(c) = c {
        hw.apply(c, true).unwrap();
    }
    hw.device_status()
}

#[test]
fn the_session_is_the_host_s_and_the_watchdog_latch_outlives_it() {
    let cfg = ActuatorConfig::paper_prototype();
    let sc = experiment(&cfg, 1.0);
    let device = simulated_backend(&cfg, None, &sc).unwrap();
    let emu = Emulator::bind(device, "127.0.0.1:0", stepped_emulator(300)).unwrap();
    let addr = emu.local_addr().unwrap();
    let cmd = Commands {
        i_m1: 0.5,
        i_m2: 0.0,
    };
    let ((), emu) = with_emulator(emu, None, || {
        // Host A enables the drivers, then falls silent without a stop (killed).
        let mut a = host(&cfg, &sc, addr, stepped(ALIVE));
        a.prepare().unwrap();
        let mut k = 0;
        for _ in 0..10 {
            period(&mut a, k, Some(&cmd));
            k += 1;
        }
        assert!(period(&mut a, k, Some(&cmd)).contains(DeviceStatus::ENABLED));
        // Host C while A holds the session: dropped, counted.
        let mut c = host(&cfg, &sc, addr, stepped(200));
        assert!(matches!(c.prepare(), Err(BackendError::NotReady { .. })));
        // A is gone: after 300 ms the device runs on its own and its watchdog trips.
        std::thread::sleep(Duration::from_millis(400));
        // Host B: a new session; it sees the latch and cannot clear it by commanding.
        let mut b = host(&cfg, &sc, addr, stepped(ALIVE));
        b.prepare().unwrap();
        let mut k = 0;
        let mut st = DeviceStatus::NONE;
        for _ in 0..10 {
            st = period(&mut b, k, Some(&cmd));
            k += 1;
        }
        assert!(
            st.contains(DeviceStatus::WATCHDOG_TRIPPED) && !st.contains(DeviceStatus::ENABLED),
            "{st:?}"
        );
        b.reset_watchdog();
        for _ in 0..3 {
            st = period(&mut b, k, Some(&cmd));
            k += 1;
        }
        assert!(
            st.contains(DeviceStatus::ENABLED) && !st.contains(DeviceStatus::WATCHDOG_TRIPPED),
            "{st:?}"
        );
        b.safe_stop();
        assert_eq!(b.stop_confirmed(), Some(true));
    });
    let s = emu.stats();
    assert_eq!(emu.sessions(), 2, "A and B; C never got one");
    assert!(s.foreign >= 2, "C's announce and Step were dropped: {s:?}");
    assert_eq!(s.peer_timeouts, 1);
}

#[test]
fn a_stepped_host_refuses_a_device_on_its_own_clock() {
    let cfg = ActuatorConfig::paper_prototype();
    let sc = experiment(&cfg, 1.0);
    let device = simulated_backend(&cfg, None, &sc).unwrap();
    let wall = EmulatorOptions {
        clock: LinkClock::Wall,
        ..EmulatorOptions::default()
    };
    let emu = Emulator::bind(device, "127.0.0.1:0", wall).unwrap();
    let addr = emu.local_addr().unwrap();
    let (e, _) = with_emulator(emu, None, || {
        let mut hw = host(&cfg, &sc, addr, stepped(ALIVE));
        hw.prepare().unwrap_err()
    });
    let BackendError::NotReady { what } = e else {
        panic!("{e:?}")
    };
    assert!(what.contains("own (wall) clock"), "{what}");
}
