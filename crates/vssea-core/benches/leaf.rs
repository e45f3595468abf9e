//! Criterion benches of the shooting solver for leaves of any profile (`mechanism::leaf`): one
//! contact from a cold start (the closed-form start) and from its neighbour on a map column (the
//! map builder's continuation), one LDM point, and the 256 x 256 map of a tapered leaf beside
//! the uniform leaf's closed-form map in the same process (the ratio is the figure to quote on
//! a shared machine). Inputs are seeded (SplitMix64) and cycled.
// `criterion_group!` generates an undocumented function.
#![allow(missing_docs)]

use criterion::{criterion_group, Criterion};
use std::hint::black_box;
use vssea_core::map::{BuildOptions, TorqueMap};
use vssea_core::mechanism::leaf::{LeafContact, LeafSolver};
use vssea_core::mechanism::profile::LeafProfile;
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

/// The tapered leaf of `examples/tapered_leaf.rs`: thickness 1.5 -> 1.0 mm, width 9 mm.
fn tapered() -> ActuatorConfig {
    let mut cfg = ActuatorConfig::paper_prototype();
    cfg.leaf.profile = LeafProfile::Tapered {
        width_tip: 0.009,
        thickness_tip: 0.001,
    };
    cfg
}

fn bench(c: &mut Criterion) {
    let cfg = tapered();
    let solver = LeafSolver::new(&cfg.leaf);
    let vsam = Vsam::new(&cfg).unwrap();
    let (lo, hi) = vsam.roller_limits();
    let r = cfg.vsam.lever_radius;
    let (u, v) = (points(1024, 1), points(1024, 2));
    let mut i = 0usize;
    // Points of the map's grid region, deflections up to 0.48 rad (1.1 x the hard stop).
    let at = |i: usize| {
        let x = lo + (hi - lo) * u[i];
        (x, r * (0.48 * v[i]).sin())
    };
    c.bench_function("leaf/contact, cold start (tapered, map region)", |b| {
        b.iter(|| {
            i = (i + 1) & 1023;
            let (x, y) = at(i);
            black_box(solver.contact(black_box(x), black_box(y), None).unwrap())
        })
    });
    // A column of 256 deflections, each solve started from the last (what the map builder does).
    let column: Vec<f64> = (0..256)
        .map(|j| r * (0.48 * j as f64 / 255.0).sin())
        .collect();
    let x_mid = 0.5 * (lo + hi);
    let mut last: Option<LeafContact> = None;
    c.bench_function(
        "leaf/contact, from the previous deflection (map column)",
        |b| {
            b.iter(|| {
                i = (i + 1) & 255;
                if i == 0 {
                    last = None;
                }
                let c = solver
                    .contact(black_box(x_mid), black_box(column[i]), last.as_ref())
                    .unwrap();
                last = Some(c);
                black_box(c)
            })
        },
    );
    c.bench_function("leaf/vsam ldm point, tapered (cold start)", |b| {
        b.iter(|| {
            i = (i + 1) & 1023;
            let x = lo + (hi - lo) * u[i];
            black_box(vsam.ldm(black_box(x), black_box(0.4 * v[i])).unwrap())
        })
    });
    let mut g = c.benchmark_group("leaf map");
    g.sample_size(10);
    let uniform = ActuatorConfig::paper_prototype();
    g.bench_function(
        "build 256 x 256, uniform leaf (closed form, one core)",
        |b| b.iter(|| black_box(TorqueMap::build(&uniform, BuildOptions::default()).unwrap())),
    );
    g.bench_function("build 256 x 256, tapered leaf (shooting, one core)", |b| {
        b.iter(|| black_box(TorqueMap::build(&cfg, BuildOptions::default()).unwrap()))
    });
    g.finish();
}

criterion_group!(benches, bench);

fn main() {
    benches();
    Criterion::default().configure_from_args().final_summary();
}
