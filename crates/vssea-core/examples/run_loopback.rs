//! The run manager on the wall clock against the emulated device over loopback UDP (the emulator in a
//! thread of this process, or a device at `--addr`), or against the simulated actuator in
//! process (`--in-process`), then the timing report: period, lateness, compute and I/O
//! (p50 / p99 / p99.9 / max), overruns, missed deadlines and stale readings, and for the
//! emulated actuator the largest difference from the pure simulation.
//!
//! ```text
//! cargo run --release -p vssea-core --example run_loopback -- [SECONDS] [--addr IP:PORT] [--in-process] [--watchdog-us N] [--rt-priority N]
//! ```
//! `--rt-priority N` runs the runner's thread (and the in-thread emulator's, at N + 1) under
//! SCHED_FIFO (docs/runner.md, "Scheduling"); the report says whether the OS allowed it.
//! `--watchdog-us` sets the in-thread emulator's watchdog (default 5000). `--tolerant` runs the
//! whole duration on a loaded machine: no overrun fault, link loss after 50 stale readings, a
//! 100 ms watchdog (the defaults stop safely at the first long stall, as they should).
//! The experiment is a link-position swing (1 - cos, 0.3 rad, 0.5 Hz) at 400 Nm/rad with the
//! small deflection spring; the runner uses the default options (overruns fault after 10 in a
//! row, link loss after 5 stale readings). With `--addr` the device must run that scenario's
//! actuator (`examples/emulate.rs` runs it at rest with the rollers at the soft end).

use std::sync::atomic::AtomicBool;
use std::time::Duration;
use vssea_core::control::profile::Profile;
use vssea_core::control::Mode;
use vssea_core::link::emulator::{Emulator, EmulatorOptions};
use vssea_core::link::host::UdpHardware;
use vssea_core::link::protocol::{Calibration, SensorDecoder};
use vssea_core::link::LinkClock;
use vssea_core::plant::dynamics::SpringModel;
use vssea_core::realtime::clock::WallClock;
use vssea_core::realtime::manager::{run_scenario, simulated_backend, RunOptions, TimingReport};
use vssea_core::sim::{self, Scenario};
use vssea_core::ActuatorConfig;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let seconds: f64 = args
        .iter()
        .find(|a| !a.starts_with("--") && a.parse::<f64>().is_ok())
        .map_or(10.0, |s| s.parse().unwrap_or(10.0));
    let addr = args
        .iter()
        .position(|a| a == "--addr")
        .and_then(|i| args.get(i + 1).cloned());
    let in_process = args.iter().any(|a| a == "--in-process");
    let watchdog_timeout_us = args
        .iter()
        .position(|a| a == "--watchdog-us")
        .and_then(|i| args.get(i + 1))
        .map_or(Ok(vssea_core::link::protocol::DEFAULT_WATCHDOG_US), |s| {
            s.parse()
        })?;

    let rt_priority: Option<u8> = args
        .iter()
        .position(|a| a == "--rt-priority")
        .and_then(|i| args.get(i + 1))
        .map(|s| s.parse())
        .transpose()?;

    let cfg = ActuatorConfig::paper_prototype();
    let mut sc = Scenario::new(&cfg, Mode::LinkPosition, seconds);
    sc.plant.spring = SpringModel::SmallDeflection;
    sc.reference = Profile::OneMinusCos {
        offset: 0.0,
        amplitude: 0.3,
        frequency: 0.5,
        start: 0.05,
        cycles: f64::INFINITY,
    };
    sc.stiffness = Profile::Constant(400.0);
    // --tolerant: measure a whole run on a loaded machine (no overrun fault, link loss after
    // 50 stale readings, a 100 ms device watchdog) instead of stopping safely at the first stall.
    let tolerant = args.iter().any(|a| a == "--tolerant");
    let mut opts = RunOptions {
        realtime_priority: rt_priority,
        ..RunOptions::for_config(&cfg, sc.dt)?
    };
    if tolerant {
        opts.limits.max_missed_reads = 50;
        opts.limits.max_consecutive_overruns = 0;
    }
    let wall = || WallClock::new(Duration::from_micros(100));
    let watchdog_timeout_us = if tolerant {
        100_000
    } else {
        watchdog_timeout_us
    };
    let stop = AtomicBool::new(false);

    let log = if in_process {
        let mut hw = simulated_backend(&cfg, None, &sc)?;
        run_scenario(&cfg, &sc, &mut hw, &mut wall(), &opts, &stop, &mut |_| true)?
    } else {
        let cal = Calibration::from_config(&cfg)?;
        let dec = SensorDecoder::new(&cfg, &cal, sc.sensors.velocity_cutoff, sc.dt)?;
        let timeout = Duration::from_micros(500);
        match addr {
            Some(a) => {
                let mut hw = UdpHardware::connect(a.as_str(), dec, LinkClock::Wall, timeout)?;
                let log =
                    run_scenario(&cfg, &sc, &mut hw, &mut wall(), &opts, &stop, &mut |_| true)?;
                println!("host link: {:?}", hw.stats());
                log
            }
            None => {
                let device = simulated_backend(&cfg, None, &sc)?;
                let emu_opts = EmulatorOptions {
                    watchdog_timeout_us,
                    realtime_priority: rt_priority.map(|p| p.saturating_add(1).min(99)),
                    ..EmulatorOptions::default()
                };
                let mut emu = Emulator::bind(device, "127.0.0.1:0", emu_opts)?;
                let mut hw =
                    UdpHardware::connect(emu.local_addr()?, dec, LinkClock::Wall, timeout)?;
                let dev_stop = AtomicBool::new(false);
                let (log, dev) = std::thread::scope(|s| {
                    let t = s.spawn(|| emu.run(None, &dev_stop).map(|_| emu.stats()));
                    let log =
                        run_scenario(&cfg, &sc, &mut hw, &mut wall(), &opts, &stop, &mut |_| true);
                    dev_stop.store(true, std::sync::atomic::Ordering::Relaxed);
                    (log, t.join().expect("emulator thread"))
                });
                println!("host link: {:?}\ndevice link: {:?}", hw.stats(), dev?);
                log?
            }
        }
    };
    let s = &log.summary;
    println!(
        "{} rows ({} executed + {} missed) in {:.3?}: {}",
        s.rows, s.executed, s.missed, s.elapsed, s.stop
    );
    println!("scheduling: {}", s.realtime);
    print!("{}", TimingReport::of(&log));
    if s.rows > 0 {
        let want = sim::run(&cfg, None, &sc)?;
        let (a, b) = (
            log.channel("meas_q_l").unwrap(),
            want.channel("meas_q_l").unwrap(),
        );
        let fresh = log.channel("fresh").unwrap();
        let err = (0..s.rows)
            .filter(|&k| fresh[k] == 1.0)
            .map(|k| (a[k] - b[k]).abs())
            .fold(0.0, f64::max);
        println!("max |q_l - q_l(sim)| over fresh rows: {err:.3e} rad");
    }
    Ok(())
}
