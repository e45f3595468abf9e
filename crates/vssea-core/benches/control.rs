//! Criterion benches of the loop (the README's targets): one control tick (sensors -> PID ->
//! command) <= 100 ns; one closed-loop millisecond (control tick + 10 RK4 substeps with map
//! lookups) <= 1 us; 10 s simulated (scenario runner, every channel recorded) <= 10 ms.
//! After the criterion groups, a latency report: p99.9 and max of the closed-loop tick over
//! 10^6 ticks, each timed on its own.

use criterion::Criterion;
use std::hint::black_box;
use std::time::Instant;
use vssea_core::control::profile::{Profile, Sample};
use vssea_core::control::{ActuatorController, ControllerConfig, Mode, References};
use vssea_core::map::{BuildOptions, TorqueMap};
use vssea_core::plant::dynamics::{Plant, PlantOptions, State};
use vssea_core::plant::hardware::{Hardware, SimulatedHardware};
use vssea_core::plant::sensors::{SensorModel, SensorOptions};
use vssea_core::sim::{run_into, Scenario};
use vssea_core::ActuatorConfig;

const DT: f64 = 1e-3;

fn setup(map: &TorqueMap) -> (SimulatedHardware<'_>, ActuatorController<'_>) {
    let cfg = ActuatorConfig::paper_prototype();
    let mut plant = Plant::new(
        &cfg,
        Some(map.view()),
        &PlantOptions::default(),
        None,
        DT,
        10,
    )
    .unwrap();
    plant.set_state(State::at_rest(&cfg, 0.0, 0.0, 0.05));
    let sensors = SensorModel::new(&cfg, &SensorOptions::default(), DT).unwrap();
    // A load that keeps the spring deflected, so every lookup is away from the q = 0 row.
    let load = Profile::Sine {
        offset: 3.0,
        amplitude: 2.0,
        frequency: 0.7,
        phase: 0.0,
        start: 0.0,
        cycles: f64::INFINITY,
    };
    let hw = SimulatedHardware::new(plant, sensors, load);
    let ctl = ActuatorController::new(&cfg, &ControllerConfig::paper(&cfg, Mode::LinkPosition), DT)
        .unwrap();
    (hw, ctl)
}

fn refs(k: u64) -> References {
    let r = Profile::OneMinusCos {
        offset: 0.0,
        amplitude: 0.5,
        frequency: 0.5,
        start: 0.0,
        cycles: f64::INFINITY,
    };
    References {
        motor1: r.at(k, DT),
        motor2: Sample {
            value: 120.0,
            rate: 0.0,
        },
    }
}

fn bench(c: &mut Criterion) {
    let cfg = ActuatorConfig::paper_prototype();
    let map = TorqueMap::build(&cfg, BuildOptions::default()).unwrap();

    // Sensors -> PID -> command, on a moving state (no plant step).
    let mut sensors = SensorModel::new(&cfg, &SensorOptions::default(), DT).unwrap();
    let mut ctl =
        ActuatorController::new(&cfg, &ControllerConfig::paper(&cfg, Mode::LinkPosition), DT)
            .unwrap();
    let mut k = 0u64;
    let r = References {
        motor1: Sample {
            value: 0.3,
            rate: 0.1,
        },
        motor2: Sample {
            value: 120.0,
            rate: 0.0,
        },
    };
    c.bench_function("control tick (sensors -> PID -> command)", |b| {
        b.iter(|| {
            k += 1;
            let t = k as f64 * 1e-6;
            let st = State {
                q_m1: 30.0 * t,
                w_m1: 30.0,
                q_l: 0.3 * t,
                w_l: 0.3,
                q_m2: 78.0 + t,
                w_m2: 1.0,
            };
            let s = sensors.sample(k, black_box(&st), [0.5, 0.1]);
            black_box(ctl.update(&s, black_box(&r)))
        })
    });

    let (mut hw, mut ctl) = setup(&map);
    let mut k = 0u64;
    c.bench_function(
        "closed-loop millisecond (tick + 10 RK4 substeps, map)",
        |b| {
            b.iter(|| {
                let s = hw.read();
                let (cmd, _) = ctl.update(&s, &refs(k));
                hw.write(black_box(&cmd));
                k += 1;
            })
        },
    );

    let mut sc = Scenario::new(&cfg, Mode::LinkPosition, 10.0);
    sc.reference = Profile::OneMinusCos {
        offset: 0.0,
        amplitude: 1.0,
        frequency: 0.2,
        start: 1.0,
        cycles: f64::INFINITY,
    };
    sc.stiffness = Profile::Constant(600.0);
    sc.load = Profile::Step {
        time: 5.0,
        before: 0.0,
        after: 5.0,
    };
    let mut buf = vec![0.0; sc.buffer_len()];
    let mut g = c.benchmark_group("simulation");
    g.sample_size(20);
    g.bench_function("10 s scenario, all channels recorded", |b| {
        b.iter(|| black_box(run_into(&cfg, Some(map.view()), &sc, &mut buf).unwrap()))
    });
    g.finish();
}

/// p99.9 and max of the closed-loop tick over 10^6 ticks, each timed on its own.
fn latency_report() {
    let cfg = ActuatorConfig::paper_prototype();
    let map = TorqueMap::build(&cfg, BuildOptions::default()).unwrap();
    let (mut hw, mut ctl) = setup(&map);
    let n = 1_000_000usize;
    let mut ns = vec![0u32; n];
    for (k, slot) in ns.iter_mut().enumerate() {
        let t0 = Instant::now();
        let s = hw.read();
        let (cmd, _) = ctl.update(&s, &refs(k as u64));
        hw.write(&cmd);
        *slot = t0.elapsed().as_nanos() as u32;
    }
    ns.sort_unstable();
    let q = |p: f64| ns[((n as f64 * p) as usize).min(n - 1)];
    println!(
        "closed-loop tick latency over {n} ticks: p50 {} ns, p99 {} ns, p99.9 {} ns, max {} ns",
        q(0.5),
        q(0.99),
        q(0.999),
        ns[n - 1]
    );
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    bench(&mut c);
    c.final_summary();
    latency_report();
}
