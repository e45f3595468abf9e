//! Criterion benches of the mechanics core (the speed targets in the README):
//! `tip_load` <= 1 us, one LDM point <= 2 us, 256 x 256 map build <= 0.3 s, a lookup with
//! stiffness <= 25 ns (`map/lookup torque+stiffness`; the full lookup adds the axial force).
//! Inputs are seeded (SplitMix64) and cycled so every iteration sees a different point.
// `criterion_group!` generates an undocumented function.
#![allow(missing_docs)]

use criterion::{criterion_group, Criterion};
use std::hint::black_box;
use vssea_core::map::{BuildOptions, TorqueMap};
use vssea_core::mechanism::elastica::{roller_contact, tip_load};
use vssea_core::mechanism::vsam::Vsam;
use vssea_core::ActuatorConfig;

fn points(n: usize, seed: u64) -> Vec<f64> {
    let mut s = seed;
    (0..n)
        .map(|_| {
            s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = s;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        })
        .collect()
}

/// 4096 samples at 10 kHz of what the loop sees: a 0.5 Hz sweep of the rollers over the travel
/// `[lo, hi]` (m) and a 2 Hz deflection swing of 0.35 rad.
fn trajectory(lo: f64, hi: f64) -> Vec<(f64, f64)> {
    (0..4096)
        .map(|k| {
            let t = k as f64 * 1e-4;
            let w = core::f64::consts::TAU;
            let x = lo + (hi - lo) * (0.5 + 0.45 * (w * 0.5 * t).sin());
            (x, 0.35 * (w * 2.0 * t).sin())
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let cfg = ActuatorConfig::paper_prototype();
    let vsam = Vsam::new(&cfg).unwrap();
    let (lo, hi) = vsam.roller_limits();
    let u = points(1024, 1);
    let v = points(1024, 2);
    let mut i = 0usize;
    c.bench_function(
        "elastica/tip_load (alpha in [0.1,20], beta in [0,0.3])",
        |b| {
            b.iter(|| {
                i = (i + 1) & 1023;
                black_box(tip_load(black_box(0.1 + 19.9 * u[i]), black_box(0.3 * v[i])).unwrap())
            })
        },
    );
    c.bench_function("elastica/roller_contact (y/x in [0.001, 1])", |b| {
        b.iter(|| {
            i = (i + 1) & 1023;
            black_box(roller_contact(black_box(0.001 + u[i])).unwrap())
        })
    });
    c.bench_function("vsam/ldm point (valid region)", |b| {
        b.iter(|| {
            i = (i + 1) & 1023;
            let x = lo + (hi - lo) * u[i];
            black_box(
                vsam.ldm(black_box(x), black_box(0.4 * v[i] * (x / hi)))
                    .unwrap(),
            )
        })
    });
    let map = TorqueMap::build(&cfg, BuildOptions::default()).unwrap();
    let view = map.view();
    c.bench_function("map/lookup torque+stiffness+motor2", |b| {
        b.iter(|| {
            i = (i + 1) & 1023;
            black_box(view.lookup(
                black_box(lo + (hi - lo) * u[i]),
                black_box(0.9 * v[i] - 0.45),
            ))
        })
    });
    // A one-point batch lookup (what a binding's array call does): the previous way asked the
    // OS for its threads on every call; `lookup_par` asks once per process. Same run, same point.
    let (mut t1, mut k1, mut m1) = ([0.0], [0.0], [0.0]);
    let (x1, q1) = ([lo + 0.5 * (hi - lo)], [0.1]);
    c.bench_function(
        "map/one-point batch, threads asked per call (before)",
        |b| {
            b.iter(|| {
                let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
                black_box(cores.min(black_box(x1.len()) >> 16).max(1));
                black_box(view.lookup_into(black_box(&x1), &q1, &mut t1, &mut k1, &mut m1))
            })
        },
    );
    c.bench_function(
        "map/one-point batch, lookup_par (threads asked once)",
        |b| {
            b.iter(|| black_box(view.lookup_par(black_box(&x1), &q1, &mut t1, &mut k1, &mut m1, 0)))
        },
    );
    // What the motor-1 side needs: torque and stiffness only (no axial-force polynomial).
    c.bench_function("map/lookup torque+stiffness", |b| {
        b.iter(|| {
            i = (i + 1) & 1023;
            black_box(view.torque_stiffness(
                black_box(lo + (hi - lo) * u[i]),
                black_box(0.9 * v[i] - 0.45),
            ))
        })
    });
    // What the loop does: 10 kHz samples of a slowly varying (x_r, q) (a 0.5 Hz stiffness sweep
    // and a 2 Hz deflection swing), so consecutive lookups mostly hit the same or a
    // neighbouring cell.
    let traj = trajectory(lo, hi);
    c.bench_function("map/lookup trajectory (10 kHz, slowly varying)", |b| {
        b.iter(|| {
            i = (i + 1) & 4095;
            let (x, q) = traj[i];
            black_box(view.lookup(black_box(x), black_box(q)))
        })
    });
    c.bench_function(
        "map/lookup torque+stiffness trajectory (10 kHz, slowly varying)",
        |b| {
            b.iter(|| {
                i = (i + 1) & 4095;
                let (x, q) = traj[i];
                black_box(view.torque_stiffness(black_box(x), black_box(q)))
            })
        },
    );
    // What the plant's right-hand side needs: torque and axial force, values only.
    c.bench_function(
        "map/lookup torque+axial trajectory (10 kHz, slowly varying)",
        |b| {
            b.iter(|| {
                i = (i + 1) & 4095;
                let (x, q) = traj[i];
                black_box(view.torque_axial(black_box(x), black_box(q)))
            })
        },
    );
    let mut g = c.benchmark_group("map");
    g.sample_size(10);
    g.bench_function("build 256 x 256 (one core)", |b| {
        b.iter(|| black_box(TorqueMap::build(&cfg, BuildOptions::default()).unwrap()))
    });
    g.finish();
}

/// Fastest-chunk figures of the lookups (after criterion's): each lookup kind over 200 chunks
/// of 4096 points, the fastest chunk's mean per point. On a shared machine criterion's mean
/// carries other processes' time; the fastest chunk is the least disturbed estimate of the
/// same work (the `min` that `timeit` recommends). Both are reported.
fn fastest_chunk_report() {
    let cfg = ActuatorConfig::paper_prototype();
    let (lo, hi) = Vsam::new(&cfg).unwrap().roller_limits();
    let map = TorqueMap::build(&cfg, BuildOptions::default()).unwrap();
    let view = map.view();
    let (u, v) = (points(4096, 1), points(4096, 2));
    let random: Vec<(f64, f64)> = u
        .iter()
        .zip(&v)
        .map(|(a, b)| (lo + (hi - lo) * a, 0.9 * b - 0.45))
        .collect();
    let traj = trajectory(lo, hi);
    let fastest = |pts: &[(f64, f64)], f: &dyn Fn(f64, f64) -> f64| {
        let mut best = f64::INFINITY;
        for _ in 0..200 {
            let t0 = std::time::Instant::now();
            for &(x, q) in pts {
                black_box(f(black_box(x), black_box(q)));
            }
            best = best.min(t0.elapsed().as_nanos() as f64 / pts.len() as f64);
        }
        best
    };
    for (name, pts) in [("random", &random), ("trajectory", &traj)] {
        println!(
            "map lookups, fastest of 200 chunks of 4096 ({name}): torque+stiffness {:.1} ns, \
             torque+axial {:.1} ns, full lookup {:.1} ns",
            fastest(pts, &|x, q| view.torque_stiffness(x, q).1),
            fastest(pts, &|x, q| view.torque_axial(x, q).1),
            fastest(pts, &|x, q| view.lookup(x, q).torque),
        );
    }
}

criterion_group!(benches, bench);

fn main() {
    benches();
    Criterion::default().configure_from_args().final_summary();
    fastest_chunk_report();
}
