//! Contract: the runner over real loopback sockets to the emulated device (in a thread) runs
//! the experiment of the pure simulation and matches it within a stated tolerance.
//!
//! The device is the simulated actuator of the scenario exactly as `sim::run` sets it up
//! (`runner::simulated_backend`); the host decodes its frames with the nominal calibration.
//! On a punctual link (every command inside the device's 0.5 ms window) the only differences
//! are the currents crossing the wire as f32, so the link angle stays within
//! [`PUNCTUAL_TOL`] of the simulation. A command that misses the window acts one period late;
//! a missed host deadline or a stale reading holds the last command for a period. The
//! tolerance that covers those, measured on this 2-core machine under load, is
//! [`LATE_TOL`]. The test asserts the accounting always and picks the tolerance by what
//! the device counted, so a loaded machine makes it looser, never wrong.
//!
//! `ten_second_experiment_matches_the_simulation` is the 10 s experiment; it takes
//! 10 s of wall time, so it is `#[ignore]`d in the default run:
//! `cargo test -p vssea-core --release --test runner_udp -- --ignored --nocapture`.

#[path = "common/loopback.rs"]
mod loopback;

use loopback::*;
use std::time::Duration;
use vssea_core::link::udp::EmulatorOptions;
use vssea_core::realtime::runner::{StopReason, TimingReport};
use vssea_core::sim;
use vssea_core::ActuatorConfig;

/// Link angle tolerance on a punctual link, rad (f32 currents; a few link-encoder counts).
const PUNCTUAL_TOL: f64 = 1e-3;
/// Link angle tolerance when some commands were late or held, rad (of a 0.6 rad swing).
const LATE_TOL: f64 = 2e-2;

fn compare(seconds: f64) {
    let _serial = REAL_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let cfg = ActuatorConfig::paper_prototype();
    let sc = experiment(&cfg, seconds);
    let n = sc.ticks();
    let want = sim::run(&cfg, None, &sc).unwrap();
    let opts = tolerant(&cfg, &sc, 20);
    let emu_opts = EmulatorOptions {
        watchdog_timeout_us: 50_000,
        ..EmulatorOptions::default()
    };
    let o = run_loopback(
        &cfg,
        &sc,
        emu_opts,
        &opts,
        None,
        Duration::from_millis(5),
        |h| h,
    );
    let s = o.log.summary;
    assert_eq!(s.stop, StopReason::Completed, "{}", s.stop);
    assert_eq!(s.rows, n);
    assert_accounting(&o);
    let dev = o.emulator.stats();
    assert_eq!(
        dev.bad_crc + dev.rejected + o.host.bad_crc + o.host.rejected,
        0
    );
    let got = o.log.channel("meas_q_l").unwrap();
    let want_q = want.channel("meas_q_l").unwrap();
    let fresh = o.log.channel("fresh").unwrap();
    let err = (0..n)
        .filter(|&k| fresh[k] == 1.0)
        .map(|k| (got[k] - want_q[k]).abs())
        .fold(0.0, f64::max);
    // The device's last period is never answered; so is the one before the host's first.
    let punctual = dev.missed <= 2 && s.missed == 0 && s.stale_reads == 0;
    eprintln!(
        "{seconds} s: max |q_l(udp) - q_l(sim)| = {err:.3e} rad; punctual {punctual}; \
         host {:?}; device {dev:?}\n{}",
        o.host,
        TimingReport::of(&o.log)
    );
    if punctual {
        assert!(err <= PUNCTUAL_TOL, "punctual link, err {err}");
    }
    assert!(err <= LATE_TOL, "err {err}");
    let last = got[n - 1];
    assert!((last - want_q[n - 1]).abs() <= LATE_TOL, "{last}");
}

#[test]
fn an_experiment_over_loopback_matches_the_simulation() {
    compare(1.0);
}

#[test]
#[ignore = "10 s of real time; see the module docs"]
fn ten_second_experiment_matches_the_simulation() {
    compare(10.0);
}
