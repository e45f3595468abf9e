//! Instruction-count harness (callgrind) for the closed loop: `N` closed-loop milliseconds
//! (sensors -> controller -> 10 RK4 substeps with map lookups), set up like
//! `benches/control.rs`. Run twice with different `N` and take the difference per tick:
//!
//! ```text
//! cargo build --release --example cg_loop
//! valgrind --tool=callgrind target/release/examples/cg_loop 1000
//! valgrind --tool=callgrind target/release/examples/cg_loop 11000
//! ```
//! A second argument `sim` runs `sim::run_into` (every channel recorded) instead.
use vssea_core::control::profile::{Profile, Sample};
use vssea_core::control::{ActuatorController, ControllerConfig, Mode, References};
use vssea_core::map::{BuildOptions, TorqueMap};
use vssea_core::plant::dynamics::{Plant, PlantOptions, State};
use vssea_core::plant::hardware::{Hardware, SimulatedHardware};
use vssea_core::plant::sensors::{SensorModel, SensorOptions};
use vssea_core::ActuatorConfig;

const DT: f64 = 1e-3;

fn main() {
    let mut args = std::env::args().skip(1);
    let n: u64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(10000);
    let mode = args.next().unwrap_or_default();
    let sim = mode == "sim";
    let cfg = ActuatorConfig::paper_prototype();
    let map = TorqueMap::build(&cfg, BuildOptions::default()).unwrap();
    if mode == "batch" {
        // `cg_loop N batch`: N points (10^6 when N < 1000).
        batch(&map, if n >= 1000 { n as usize } else { 1_000_000 });
        return;
    }
    if mode == "lookups" {
        lookups(&map);
        return;
    }
    if mode == "probe" {
        println!("{:?}", torque_axial_probe(&map.view(), 0.05, 0.1));
        println!("{:?}", torque_stiffness_probe(&map.view(), 0.05, 0.1));
        return;
    }
    let load = Profile::Sine {
        offset: 3.0,
        amplitude: 2.0,
        frequency: 0.7,
        phase: 0.0,
        start: 0.0,
        cycles: f64::INFINITY,
    };
    let r = Profile::OneMinusCos {
        offset: 0.0,
        amplitude: 0.5,
        frequency: 0.5,
        start: 0.0,
        cycles: f64::INFINITY,
    };
    if sim {
        let mut sc = vssea_core::sim::Scenario::new(&cfg, Mode::LinkPosition, n as f64 * DT);
        sc.reference = r;
        sc.load = load;
        let mut buf = vec![0.0; sc.buffer_len()];
        let s = vssea_core::sim::run_into(&cfg, Some(map.view()), &sc, &mut buf).unwrap();
        println!("{:?}", s.final_state.q_l);
        return;
    }
    // `linear`: a linear spring instead of the map (isolates the map's share); `ideal`: the
    // ideal current-source drivers (isolates the electrical model's share).
    let opts = match mode.as_str() {
        "linear" => PlantOptions {
            spring: vssea_core::plant::dynamics::SpringModel::Linear { stiffness: 120.0 },
            ..PlantOptions::default()
        },
        "ideal" => PlantOptions {
            motor_model: vssea_core::plant::dynamics::MotorModel::CurrentSource,
            ..PlantOptions::default()
        },
        _ => PlantOptions::default(),
    };
    let mut plant = Plant::new(&cfg, Some(map.view()), &opts, None, DT, 10).unwrap();
    plant.set_state(State::at_rest(&cfg, 0.0, 0.0, 0.05));
    let sensors = SensorModel::new(&cfg, &SensorOptions::default(), DT).unwrap();
    let mut hw = SimulatedHardware::new(plant, sensors, load);
    let mut ctl =
        ActuatorController::new(&cfg, &ControllerConfig::paper(&cfg, Mode::LinkPosition), DT)
            .unwrap();
    // Timed in chunks of 5000 ticks; the fastest chunk is the least disturbed (shared machine).
    let mut best = f64::INFINITY;
    let mut k = 0u64;
    while k < n {
        let t0 = std::time::Instant::now();
        let end = (k + 5000).min(n);
        while k < end {
            let s = hw.read();
            let refs = References {
                motor1: r.at(k, DT),
                motor2: Sample {
                    value: 120.0,
                    rate: 0.0,
                },
            };
            let (cmd, _) = ctl.update(&s, &refs);
            hw.write(&cmd);
            k += 1;
        }
        best = best.min(t0.elapsed().as_nanos() as f64 / 5000.0);
    }
    println!(
        "{:?} (fastest chunk: {best:.1} ns per closed-loop ms)",
        hw.plant().state().q_l
    );
}

/// For reading the lookup's machine code (`objdump -d`).
#[inline(never)]
pub fn torque_axial_probe(m: &vssea_core::map::MapView<'_>, x: f64, q: f64) -> (f64, f64, bool) {
    m.torque_axial(x, q)
}

/// For reading the lookup's machine code (`objdump -d`).
#[inline(never)]
pub fn torque_stiffness_probe(m: &vssea_core::map::MapView<'_>, x: f64, q: f64) -> (f64, f64) {
    m.torque_stiffness(x, q)
}

/// Map lookups along the trajectory of `benches/mechanics.rs`, then at its scattered points
/// (fastest of 200 chunks of 4096). Every output of a lookup is kept (`black_box` of the whole
/// result, as the criterion benches do), so the compiler cannot drop the parts a caller ignores.
fn lookups(map: &TorqueMap) {
    use std::hint::black_box;
    let view = map.view();
    let (lo, hi) = (map.grid().x_min, map.grid().x_max);
    let traj: Vec<(f64, f64)> = (0..4096)
        .map(|k| {
            let t = k as f64 * 1e-4;
            let w = core::f64::consts::TAU;
            let x = lo + (hi - lo) * (0.5 + 0.45 * (w * 0.5 * t).sin());
            (x, 0.35 * (w * 2.0 * t).sin())
        })
        .collect();
    // Scattered points (the 1024-point set of benches/mechanics.rs' "random" lookups).
    let mut s = 1u64;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let random: Vec<(f64, f64)> = (0..4096)
        .map(|_| (lo + (hi - lo) * next(), 0.9 * next() - 0.45))
        .collect();
    fn time<T>(pts: &[(f64, f64)], f: impl Fn(f64, f64) -> T) -> f64 {
        let mut best = f64::INFINITY;
        for _ in 0..200 {
            let t0 = std::time::Instant::now();
            for &(x, q) in pts {
                black_box(f(black_box(x), black_box(q)));
            }
            best = best.min(t0.elapsed().as_nanos() as f64 / pts.len() as f64);
        }
        best
    }
    for (name, pts) in [("trajectory", &traj), ("random", &random)] {
        println!(
            "{name} lookups, fastest chunk: lookup {:.1} ns, torque_stiffness {:.1} ns, torque_axial {:.1} ns",
            time(pts, |x, q| view.lookup(x, q)),
            time(pts, |x, q| view.torque_stiffness(x, q)),
            time(pts, |x, q| view.torque_axial(x, q))
        );
    }
}

/// `lookup_into` over `n` scattered, then ordered points (one thread; fastest of 7 passes).
fn batch(map: &TorqueMap, n: usize) {
    let view = map.view();
    let (lo, hi) = (map.grid().x_min, map.grid().x_max);
    let mut s = 1u64;
    let mut next = || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let x: Vec<f64> = (0..n).map(|_| lo + (hi - lo) * next()).collect();
    let q: Vec<f64> = (0..n).map(|_| 0.9 * next() - 0.45).collect();
    let (mut t, mut k, mut m) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    // The fastest of 7 passes over the points, one thread.
    let mut report = |x: &[f64], q: &[f64], what: &str| {
        let mut best = f64::INFINITY;
        for _ in 0..7 {
            let t0 = std::time::Instant::now();
            view.lookup_into(x, q, &mut t, &mut k, &mut m);
            best = best.min(t0.elapsed().as_nanos() as f64 / n as f64);
        }
        println!(
            "lookup_into, {n} {what} points, one thread: {best:.1} ns per point ({:.1} M/s)",
            1e3 / best
        );
    };
    report(&x, &q, "scattered");
    // Ordered points (what `benches/bench_mechanics.py` calls the trajectory).
    let x: Vec<f64> = (0..n)
        .map(|i| lo + (hi - lo) * i as f64 / (n - 1) as f64)
        .collect();
    let q: Vec<f64> = (0..n)
        .map(|i| 0.4 * (200.0 * i as f64 / (n - 1) as f64).sin())
        .collect();
    report(&x, &q, "ordered");
}
