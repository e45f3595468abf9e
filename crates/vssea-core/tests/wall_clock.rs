//! The opt-in wall-clock tier (`cargo test -p vssea-core --features wall-clock-tests --
//! --nocapture`): the run manager and the link on the machine's real clock. These tests assert
//! what holds under any load (every tick is a row, executed or missed; the run ends for a reason
//! the limits define; the bits equal the simulation's until the first skipped deadline) and
//! print the timing report; lateness alone never fails them. The default tests run the same
//! paths in virtual time, exactly.
#![cfg(feature = "wall-clock-tests")]

#[path = "common/loopback.rs"]
mod loopback;

use loopback::*;
use std::sync::atomic::AtomicBool;
use std::time::Duration;
use vssea_core::link::emulator::{Emulator, EmulatorOptions};
use vssea_core::link::LinkClock;
use vssea_core::realtime::clock::WallClock;
use vssea_core::realtime::manager::{
    run_scenario, simulated_backend, RunOptions, StopReason, TimingReport,
};
use vssea_core::sim;
use vssea_core::ActuatorConfig;

fn wall() -> WallClock {
    WallClock::new(Duration::from_micros(100))
}

#[test]
fn the_wall_clock_run_is_the_simulation_until_a_deadline_is_skipped() {
    let cfg = ActuatorConfig::paper_prototype();
    let sc = experiment(&cfg, 1.0);
    let want = sim::run(&cfg, None, &sc).unwrap();
    let mut hw = simulated_backend(&cfg, None, &sc).unwrap();
    let mut opts = RunOptions::for_config(&cfg, sc.dt).unwrap();
    opts.limits.max_consecutive_overruns = 0;
    let log = run_scenario(
        &cfg,
        &sc,
        &mut hw,
        &mut wall(),
        &opts,
        &AtomicBool::new(false),
        &mut |_| true,
    )
    .unwrap();
    let s = &log.summary;
    assert_eq!(s.stop, StopReason::Completed);
    assert_eq!(s.rows, s.executed + s.missed);
    let missed = log.channel("missed").unwrap();
    let first_skip = missed.iter().position(|&m| m == 1.0).unwrap_or(s.rows);
    for name in ["meas_q_l", "meas_q_g", "tau_m", "i_m1_cmd"] {
        let (a, b) = (want.channel(name).unwrap(), log.channel(name).unwrap());
        for k in 0..first_skip {
            assert_eq!(a[k].to_bits(), b[k].to_bits(), "{name} at tick {k}");
        }
    }
    eprintln!(
        "first skipped deadline: {first_skip}\n{}",
        TimingReport::of(&log)
    );
}

#[test]
fn a_wall_clock_loopback_run_accounts_for_every_tick() {
    let cfg = ActuatorConfig::paper_prototype();
    let sc = experiment(&cfg, 2.0);
    let mut opts = with_missed_reads(&cfg, &sc, 50);
    opts.limits.max_consecutive_overruns = 0;
    let emu_opts = EmulatorOptions {
        watchdog_timeout_us: 50_000,
        ..EmulatorOptions::default()
    };
    let device = simulated_backend(&cfg, None, &sc).unwrap();
    let emu = Emulator::bind(device, "127.0.0.1:0", emu_opts).unwrap();
    let mut h = host(&cfg, &sc, emu.local_addr().unwrap(), LinkClock::Wall);
    let (log, emu) = with_emulator(emu, None, || {
        run_scenario(
            &cfg,
            &sc,
            &mut h,
            &mut wall(),
            &opts,
            &AtomicBool::new(false),
            &mut |_| true,
        )
        .unwrap()
    });
    let s = &log.summary;
    assert_eq!(s.rows, s.executed + s.missed, "{s:?}");
    assert!(
        matches!(s.stop, StopReason::Completed | StopReason::Fault(_)),
        "{}",
        s.stop
    );
    eprintln!(
        "{}\nhost {:?}\ndevice {:?}\nstop confirmed: {:?}",
        TimingReport::of(&log),
        h.stats(),
        emu.stats(),
        s.stop_confirmed
    );
}
