//! A firmware-like loop on the host: a fixed 1 ms period on absolute deadlines, running the
//! controller against the simulated hardware (`read -> update -> write`), then a report of
//! the period jitter (p50 / p99 / max) and the compute time per tick.
//!
//! Deadlines are `start + k * period` (never "now + period", which drifts); the thread sleeps
//! until ~50 us before each deadline and spins for the rest. Run with
//! `cargo run --release -p vssea-core --example firmware_loop [seconds]`.
//!
//! Everything the loop touches is set up before the first tick: the torque map, the plant,
//! the sensors, the controller and the statistics buffers. The loop itself does not allocate.

use std::time::{Duration, Instant};
use vssea_core::control::profile::Profile;
use vssea_core::control::{ActuatorController, ControllerConfig, Mode, References};
use vssea_core::map::{BuildOptions, TorqueMap};
use vssea_core::plant::dynamics::{Plant, PlantOptions, State};
use vssea_core::plant::hardware::{Hardware, SimulatedHardware};
use vssea_core::plant::sensors::{SensorModel, SensorOptions};
use vssea_core::ActuatorConfig;

const PERIOD: Duration = Duration::from_millis(1);
const SPIN: Duration = Duration::from_micros(50);

fn percentiles(v: &mut [u64]) -> (u64, u64, u64) {
    v.sort_unstable();
    let q = |p: f64| v[((v.len() as f64 * p) as usize).min(v.len() - 1)];
    (q(0.5), q(0.99), v[v.len() - 1])
}

fn main() {
    let seconds: f64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(5.0);
    let ticks = (seconds * 1000.0) as usize;
    let dt = PERIOD.as_secs_f64();

    // Configure phase: validate and allocate everything.
    let cfg = ActuatorConfig::paper_prototype();
    let map = TorqueMap::build(&cfg, BuildOptions::default()).expect("map");
    let mut plant = Plant::new(
        &cfg,
        Some(map.view()),
        &PlantOptions::default(),
        None,
        dt,
        10,
    )
    .expect("plant");
    plant.set_state(State::at_rest(&cfg, 0.0, 0.0, cfg.rollers.min + 1e-5));
    let sensors = SensorModel::new(&cfg, &SensorOptions::default(), dt).expect("sensors");
    let load = Profile::Step {
        time: 2.0,
        before: 0.0,
        after: 10.0,
    };
    let mut hw = SimulatedHardware::new(plant, sensors, load);
    let mut ctl =
        ActuatorController::new(&cfg, &ControllerConfig::paper(&cfg, Mode::LinkPosition), dt)
            .expect("controller");
    let reference = Profile::OneMinusCos {
        offset: 0.0,
        amplitude: 0.5,
        frequency: 0.5,
        start: 0.5,
        cycles: f64::INFINITY,
    };
    let stiffness = Profile::Constant(985.0);
    let mut period_ns = vec![0u64; ticks];
    let mut late_ns = vec![0u64; ticks];
    let mut compute_ns = vec![0u64; ticks];

    // Run phase.
    let start = Instant::now();
    let mut prev = start;
    for k in 0..ticks {
        let deadline = start + PERIOD * k as u32;
        let now = Instant::now();
        if deadline > now + SPIN {
            std::thread::sleep(deadline - now - SPIN);
        }
        while Instant::now() < deadline {
            std::hint::spin_loop();
        }
        let t0 = Instant::now();
        late_ns[k] = (t0 - deadline).as_nanos() as u64;
        period_ns[k] = (t0 - prev).as_nanos() as u64;
        prev = t0;

        let s = hw.read();
        let r = References {
            motor1: reference.at(k as u64, dt),
            motor2: stiffness.at(k as u64, dt),
        };
        let (cmd, _report) = ctl.update(&s, &r);
        hw.write(&cmd);

        compute_ns[k] = t0.elapsed().as_nanos() as u64;
    }
    let elapsed = start.elapsed();

    let s = hw.plant().snapshot();
    // On absolute deadlines the schedule cannot drift: the last tick starts at its deadline
    // plus that tick's lateness, however late earlier ticks were.
    println!(
        "{ticks} ticks of {PERIOD:?} in {elapsed:.3?}; last tick {:.1} us after its deadline",
        late_ns[ticks - 1] as f64 / 1e3
    );
    println!(
        "final: link {:.4} rad (reference {:.4}), deflection {:.5} rad",
        hw.plant().state().q_l,
        reference.at(ticks as u64 - 1, dt).value,
        s.deflection
    );
    let (p50, p99, max) = percentiles(&mut period_ns[1..]);
    println!(
        "period:       p50 {:8.3} us  p99 {:8.3} us  max {:8.3} us",
        p50 as f64 / 1e3,
        p99 as f64 / 1e3,
        max as f64 / 1e3
    );
    let (p50, p99, max) = percentiles(&mut late_ns);
    println!(
        "lateness:     p50 {:8.3} us  p99 {:8.3} us  max {:8.3} us",
        p50 as f64 / 1e3,
        p99 as f64 / 1e3,
        max as f64 / 1e3
    );
    let (p50, p99, max) = percentiles(&mut compute_ns);
    println!(
        "compute/tick: p50 {:8.3} us  p99 {:8.3} us  max {:8.3} us",
        p50 as f64 / 1e3,
        p99 as f64 / 1e3,
        max as f64 / 1e3
    );
}
