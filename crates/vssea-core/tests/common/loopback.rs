//! Shared set-up of the loopback tests: the simulated actuator of a scenario behind the
//! protocol (`link::emulator::Emulator`, in a thread), the host's `UdpHardware`, and the run
//! manager between, on the stepped clock (virtual time: a period ends when both sides have
//! done their part, so every outcome is exact under any load).

#![allow(dead_code)] // each test binary uses a part

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;
use vssea_core::control::profile::Profile;
use vssea_core::control::Mode;
use vssea_core::link::emulator::{Emulator, EmulatorOptions};
use vssea_core::link::host::UdpHardware;
use vssea_core::link::protocol::{Calibration, SensorDecoder};
use vssea_core::link::{LinkClock, LinkStats};
use vssea_core::plant::dynamics::SpringModel;
use vssea_core::plant::hardware::{Backend, Hardware, SimulatedHardware};
use vssea_core::realtime::clock::SteppedClock;
use vssea_core::realtime::manager::{run_scenario, simulated_backend, RunLog, RunOptions};
use vssea_core::realtime::safety::SafetyLimits;
use vssea_core::sim::Scenario;
use vssea_core::ActuatorConfig;

/// The stepped link with a peer timeout of `ms` milliseconds: long enough for any scheduling
/// delay of a loaded machine, short enough that a test of a dead peer does not wait long.
pub fn stepped(ms: u64) -> LinkClock {
    LinkClock::Stepped {
        peer_timeout: Duration::from_millis(ms),
    }
}

/// The peer timeout of tests whose peers stay alive: a stall this long is no machine's.
pub const ALIVE: u64 = 20_000;

/// Emulator options on the stepped clock.
pub fn stepped_emulator(peer_timeout_ms: u64) -> EmulatorOptions {
    EmulatorOptions {
        clock: stepped(peer_timeout_ms),
        ..EmulatorOptions::default()
    }
}

/// A link-position experiment with both loops active: a 1 - cos swing of the link at a
/// fixed stiffness, the small deflection spring (cheap in debug builds).
pub fn experiment(cfg: &ActuatorConfig, duration: f64) -> Scenario<'static> {
    let mut sc = Scenario::new(cfg, Mode::LinkPosition, duration);
    sc.plant.spring = SpringModel::SmallDeflection;
    sc.reference = Profile::OneMinusCos {
        offset: 0.0,
        amplitude: 0.3,
        frequency: 0.5,
        start: 0.05,
        cycles: f64::INFINITY,
    };
    sc.stiffness = Profile::Constant(400.0);
    sc
}

/// Manager options with a link-loss limit of `max_missed_reads`.
pub fn with_missed_reads(
    cfg: &ActuatorConfig,
    sc: &Scenario<'_>,
    max_missed_reads: u32,
) -> RunOptions {
    let mut limits = SafetyLimits::from_config(cfg, sc.dt).unwrap();
    limits.max_missed_reads = max_missed_reads;
    RunOptions::new(limits)
}

/// What one loopback run gives back.
pub struct Outcome {
    pub log: RunLog,
    pub host: LinkStats,
    pub emulator: Emulator<SimulatedHardware<'static>>,
}

/// Stops the emulator thread when dropped: always (`always`), or only while unwinding from a
/// failed assertion.
struct StopOnDrop<'a> {
    flag: &'a AtomicBool,
    always: bool,
}

impl Drop for StopOnDrop<'_> {
    fn drop(&mut self) {
        if self.always || std::thread::panicking() {
            self.flag.store(true, Ordering::Relaxed);
        }
    }
}

/// Run `emu` in a thread while `body` runs here and hand it back with `body`'s result:
/// `periods` `None`: stopped when `body` is done; `Some(n)`: it runs its `n` periods (it
/// "dies" after them), also after `body` is done. Stopped at once if `body` panics.
pub fn with_emulator<H: Hardware + Send, T>(
    mut emu: Emulator<H>,
    periods: Option<u64>,
    body: impl FnOnce() -> T,
) -> (T, Emulator<H>) {
    let stop = AtomicBool::new(false);
    std::thread::scope(|s| {
        let dev = s.spawn(|| {
            emu.run(periods, &stop).unwrap();
            emu
        });
        let guard = StopOnDrop {
            flag: &stop,
            always: periods.is_none(),
        };
        let out = body();
        drop(guard);
        (out, dev.join().unwrap())
    })
}

/// The host's link to `addr` for scenario `sc` (nominal calibration) on `clock`.
pub fn host(
    cfg: &ActuatorConfig,
    sc: &Scenario<'_>,
    addr: std::net::SocketAddr,
    clock: LinkClock,
) -> UdpHardware {
    let cal = Calibration::from_config(cfg).unwrap();
    let dec = SensorDecoder::new(cfg, &cal, sc.sensors.velocity_cutoff, sc.dt).unwrap();
    UdpHardware::connect(addr, dec, clock, Duration::from_micros(800)).unwrap()
}

/// The host backend wrapper the manager drives (lets a test "kill" the host).
pub trait HostWrap: Backend {
    fn inner(&self) -> &UdpHardware;
}

impl HostWrap for UdpHardware {
    fn inner(&self) -> &UdpHardware {
        self
    }
}

/// Run `sc` through the manager on the stepped clock against its simulated actuator behind
/// the emulator. `device_periods`: how long the emulator runs (`None`: until the host is
/// done). `wrap` turns the host's `UdpHardware` into the backend the manager drives.
pub fn run_loopback<W: HostWrap>(
    cfg: &ActuatorConfig,
    sc: &Scenario<'static>,
    emu_opts: EmulatorOptions,
    opts: &RunOptions,
    device_periods: Option<u64>,
    wrap: impl FnOnce(UdpHardware) -> W,
) -> Outcome {
    let device = simulated_backend(cfg, None, sc).unwrap();
    let emu = Emulator::bind(device, "127.0.0.1:0", emu_opts).unwrap();
    let addr = emu.local_addr().unwrap();
    let mut host = wrap(host(cfg, sc, addr, emu_opts.clock));
    let (log, emulator) = with_emulator(emu, device_periods, || {
        run_scenario(
            cfg,
            sc,
            &mut host,
            &mut SteppedClock::new(),
            opts,
            &AtomicBool::new(false),
            &mut |_| true,
        )
        .unwrap()
    });
    Outcome {
        log,
        host: host.inner().stats(),
        emulator,
    }
}

/// The same scenario in process: the manager on the stepped clock against the simulated
/// actuator at the wire's precision (f32 currents each way), what the emulator runs.
pub fn in_process(cfg: &ActuatorConfig, sc: &Scenario<'static>, opts: &RunOptions) -> RunLog {
    let mut hw = simulated_backend(cfg, None, sc)
        .unwrap()
        .with_wire_precision(true);
    run_scenario(
        cfg,
        sc,
        &mut hw,
        &mut SteppedClock::new(),
        opts,
        &AtomicBool::new(false),
        &mut |_| true,
    )
    .unwrap()
}

/// Count rows of `channel` equal to `v`.
pub fn count(log: &RunLog, channel: &str, v: f64) -> usize {
    log.channel(channel)
        .unwrap()
        .iter()
        .filter(|&&x| x == v)
        .count()
}

/// The accounting every run must satisfy: each scheduled tick is a row, executed or missed
/// (none missed in virtual time); stale readings are the host's empty reads, and nothing was
/// sent on them.
pub fn assert_accounting(o: &Outcome) {
    let s = &o.log.summary;
    assert_eq!(s.rows, s.executed + s.missed, "{s:?}");
    assert_eq!(
        (s.missed, s.overruns),
        (0, 0),
        "no tick is late in virtual time"
    );
    let fresh = o.log.channel("fresh").unwrap();
    let cmd = o.log.channel("i_m1_cmd").unwrap();
    let fault = o.log.channel("safety_fault").unwrap();
    let enabled = o.log.channel("enabled").unwrap();
    let stale: Vec<usize> = (0..s.rows).filter(|&k| fresh[k] == 0.0).collect();
    assert_eq!(stale.len(), s.stale_reads, "{s:?}");
    assert_eq!(o.host.missed as usize, s.stale_reads, "{:?}", o.host);
    for &k in &stale {
        // Nothing is sent on a stale reading, except the safe stop of a fault it raised.
        let safe_stop = fault[k] != 0.0 && cmd[k] == 0.0 && enabled[k] == 0.0;
        assert!(
            cmd[k].is_nan() || safe_stop,
            "a command was sent on the stale reading of tick {k}"
        );
    }
}

/// Every channel of two logs, bit for bit, over their rows.
pub fn assert_same_log(a: &RunLog, b: &RunLog) {
    assert_eq!(a.summary.rows, b.summary.rows);
    for (name, _, _) in vssea_core::realtime::log::RUN_CHANNELS {
        let (x, y) = (a.channel(name).unwrap(), b.channel(name).unwrap());
        for k in 0..a.summary.rows {
            assert_eq!(
                x[k].to_bits(),
                y[k].to_bits(),
                "{name} at tick {k}: {} vs {}",
                x[k],
                y[k]
            );
        }
    }
}
