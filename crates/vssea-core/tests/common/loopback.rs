//! Shared set-up of the loopback tests: the simulated actuator of a scenario behind the
//! protocol (`udp::Emulator`, in a thread), the host's `UdpHardware`, and the runner between.

#![allow(dead_code)] // each test binary uses a part

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;
use std::time::Duration;
use vssea_core::control::profile::Profile;
use vssea_core::control::Mode;
use vssea_core::link::protocol::{Calibration, SensorDecoder};
use vssea_core::link::udp::{Emulator, EmulatorOptions, LinkStats, UdpHardware};
use vssea_core::plant::dynamics::SpringModel;
use vssea_core::plant::hardware::{Backend, Hardware, SimulatedHardware};
use vssea_core::realtime::runner::{self, simulated_backend, RunLog, RunOptions};
use vssea_core::realtime::safety::SafetyLimits;
use vssea_core::sim::Scenario;
use vssea_core::ActuatorConfig;

/// The tests here run in real time; one at a time, so they do not steal each other's
/// deadlines.
pub static REAL_TIME: Mutex<()> = Mutex::new(());

/// Host read timeout: the device's command window (0.5 ms).
pub const READ_TIMEOUT: Duration = Duration::from_micros(500);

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

/// Runner options for tests that must not depend on the machine's load: no overrun fault,
/// and a link-loss limit of `max_missed_reads`.
pub fn tolerant(cfg: &ActuatorConfig, sc: &Scenario<'_>, max_missed_reads: u32) -> RunOptions {
    let mut limits = SafetyLimits::from_config(cfg, sc.dt).unwrap();
    limits.max_missed_reads = max_missed_reads;
    RunOptions {
        limits: Some(limits),
        max_consecutive_overruns: 0,
        ..RunOptions::default()
    }
}

/// What one loopback run gives back.
pub struct Outcome {
    pub log: RunLog,
    pub host: LinkStats,
    pub emulator: Emulator<SimulatedHardware<'static>>,
}

/// Stops the emulator thread when dropped (also by a failed assertion).
struct StopOnDrop<'a>(pub &'a AtomicBool);

impl Drop for StopOnDrop<'_> {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Relaxed);
    }
}

/// Run `emu` in a thread (for `periods` periods, `None`: until `body` is done) while `body`
/// runs here; then stop it (also when `body` panics) and hand it back with `body`'s result.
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
        let guard = StopOnDrop(&stop);
        let out = body();
        drop(guard);
        (out, dev.join().unwrap())
    })
}

/// The host backend wrapper the runner drives (lets a test "kill" the host).
pub trait HostWrap: Backend {
    fn inner(&self) -> &UdpHardware;
}

impl HostWrap for UdpHardware {
    fn inner(&self) -> &UdpHardware {
        self
    }
}

/// Run `sc` through the runner against its simulated actuator behind the emulator.
/// `device_periods`: how long the emulator runs (`None`: until the host is done, plus
/// `linger` periods). `wrap` turns the host's `UdpHardware` into the backend the runner drives.
pub fn run_loopback<W: HostWrap>(
    cfg: &ActuatorConfig,
    sc: &Scenario<'static>,
    emu_opts: EmulatorOptions,
    opts: &RunOptions,
    device_periods: Option<u64>,
    linger: Duration,
    wrap: impl FnOnce(UdpHardware) -> W,
) -> Outcome {
    let device = simulated_backend(cfg, None, sc).unwrap();
    let emu = Emulator::bind(device, "127.0.0.1:0", emu_opts).unwrap();
    let addr = emu.local_addr().unwrap();
    let cal = Calibration::from_config(cfg).unwrap();
    let dec = SensorDecoder::new(cfg, &cal, sc.sensors.velocity_cutoff, sc.dt).unwrap();
    // Connect first: the announcement waits in the device's socket, so its first period
    // already has a peer to send to.
    let mut host = wrap(UdpHardware::connect(addr, dec, READ_TIMEOUT).unwrap());
    let (log, emulator) = with_emulator(emu, device_periods, || {
        let log = runner::run(
            cfg,
            sc,
            &mut host,
            opts,
            &AtomicBool::new(false),
            &mut |_| true,
        )
        .unwrap();
        std::thread::sleep(linger);
        log
    });
    Outcome {
        log,
        host: host.inner().stats(),
        emulator,
    }
}

/// Count rows of `channel` equal to `v`.
pub fn count(log: &RunLog, channel: &str, v: f64) -> usize {
    log.channel(channel)
        .unwrap()
        .iter()
        .filter(|&&x| x == v)
        .count()
}

/// The accounting every run must satisfy: each scheduled tick is a row, executed or missed;
/// the flags agree with the counters; stale readings are the host's timed-out reads, and
/// nothing was sent on them.
pub fn assert_accounting(o: &Outcome) {
    let s = &o.log.summary;
    assert_eq!(s.rows, s.executed + s.missed, "{s:?}");
    assert_eq!(count(&o.log, "missed", 1.0), s.missed);
    assert_eq!(count(&o.log, "overrun", 1.0), s.overruns);
    let fresh = o.log.channel("fresh").unwrap();
    let missed = o.log.channel("missed").unwrap();
    let cmd = o.log.channel("i_m1_cmd").unwrap();
    let fault = o.log.channel("safety_fault").unwrap();
    let enabled = o.log.channel("enabled").unwrap();
    let stale: Vec<usize> = (0..s.rows)
        .filter(|&k| missed[k] == 0.0 && fresh[k] == 0.0)
        .collect();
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

/// Sensor frames the device sent that the host never read (after its last read).
pub fn unread(o: &Outcome) -> u64 {
    let dev = o.emulator.stats();
    let h = o.host;
    dev.sent - (h.received + h.dropped + h.bad_crc + h.rejected)
}
