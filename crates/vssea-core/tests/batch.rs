//! What a run keeps and many runs at once: a record's channels are the same columns of the full
//! run bit for bit (decimated or not), its metrics are the statistics of the full run's columns,
//! and every lane of a batch equals its scenario run alone bit for bit, whatever the lanes and
//! the threads.

#[path = "common/busy.rs"]
mod busy;
use busy::busy_scenario;
use vssea_core::control::profile::Profile;
use vssea_core::control::Mode;
use vssea_core::fault::SetupError;
use vssea_core::map::{BuildOptions, TorqueMap};
use vssea_core::plant::dynamics::SpringModel;
use vssea_core::sim::batch::{buffer_offsets, run_batch, BatchOptions, Job};
use vssea_core::sim::{
    run_into, run_record, Channel, Metric, Record, Scenario, Statistic, CHANNELS,
};
use vssea_core::ActuatorConfig;

fn map(cfg: &ActuatorConfig) -> TorqueMap {
    TorqueMap::build(
        cfg,
        BuildOptions {
            nx: 32,
            nq: 32,
            q_max: None,
        },
    )
    .unwrap()
}

fn full(cfg: &ActuatorConfig, map: Option<&TorqueMap>, sc: &Scenario<'_>) -> Vec<f64> {
    let mut out = vec![0.0; sc.buffer_len()];
    run_into(cfg, map.map(|m| m.view()), sc, &mut out).unwrap();
    out
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn chosen_channels_are_the_full_runs_columns_bit_for_bit() {
    let cfg = ActuatorConfig::paper_prototype();
    let m = map(&cfg);
    let mut sc = busy_scenario(&cfg, 0.25);
    sc.plant.spring = SpringModel::Map;
    let all = full(&cfg, Some(&m), &sc);
    let n = sc.ticks();
    let channels = [
        Channel::Error,
        Channel::TauM,
        Channel::Time,
        Channel::FaultBits,
    ];
    for decimate in [1, 3, 7, n, n + 5] {
        let rec = Record {
            channels: &channels,
            decimate,
            metrics: &[],
        };
        let mut out = vec![f64::NAN; rec.buffer_len(n)];
        run_record(&cfg, Some(m.view()), &sc, &rec, &mut out, &mut []).unwrap();
        let rows = rec.rows(n);
        for (i, c) in channels.iter().enumerate() {
            let col = &all[*c as usize * n..(*c as usize + 1) * n];
            let want: Vec<f64> = col.iter().step_by(decimate).copied().collect();
            assert_eq!(want.len(), rows);
            assert_eq!(
                bits(&out[i * rows..(i + 1) * rows]),
                bits(&want),
                "{c:?} every {decimate}"
            );
        }
    }
}

#[test]
fn metrics_are_the_statistics_of_the_full_run() {
    let cfg = ActuatorConfig::paper_prototype();
    let sc = busy_scenario(&cfg, 0.3);
    let all = full(&cfg, None, &sc);
    let n = sc.ticks();
    let col = |c: Channel| &all[c as usize * n..(c as usize + 1) * n];
    let w = |c, statistic, start, end| Metric {
        channel: c,
        statistic,
        start,
        end,
    };
    // A band the error stays inside over the run's second half.
    let band = 1.01
        * col(Channel::Error)[n / 2..]
            .iter()
            .fold(0.0f64, |a, v| a.max(v.abs()));
    let metrics = [
        Metric::whole(Channel::Error, Statistic::Rms),
        Metric::whole(Channel::TauM, Statistic::MaxAbs),
        w(Channel::LinkAngle, Statistic::Mean, 0.1, 0.2),
        Metric::whole(Channel::Motor1Electrical, Statistic::Change),
        Metric::whole(
            Channel::Error,
            Statistic::SettlingTime { band, target: 0.0 },
        ),
        w(Channel::Current1, Statistic::Integral, 0.05, f64::INFINITY),
    ];
    let rec = Record {
        channels: &[],
        decimate: 1,
        metrics: &metrics,
    };
    let mut got = [0.0; 6];
    run_record(&cfg, None, &sc, &rec, &mut [], &mut got).unwrap();

    // The same statistics computed here from the full run's columns.
    let dt = sc.dt;
    let e = col(Channel::Error);
    let rms = (e.iter().map(|v| v * v).sum::<f64>() / n as f64).sqrt();
    let peak = col(Channel::TauM)
        .iter()
        .fold(0.0f64, |a, v| a.max(v.abs()));
    let t = col(Channel::Time);
    let window: Vec<f64> = (0..n)
        .filter(|&k| t[k] >= 0.1 && t[k] < 0.2)
        .map(|k| col(Channel::LinkAngle)[k])
        .collect();
    assert_eq!(window.len(), 100);
    let mean = window.iter().sum::<f64>() / window.len() as f64;
    let energy = col(Channel::Motor1Electrical);
    let change = energy[n - 1] - energy[0];
    let last_out = (0..n).rev().find(|&k| e[k].abs() > band);
    let settle = match last_out {
        None => 0.0,
        Some(k) if k == n - 1 => f64::INFINITY,
        Some(k) => t[k] + dt,
    };
    let charge: f64 = (0..n)
        .filter(|&k| t[k] >= 0.05)
        .map(|k| col(Channel::Current1)[k])
        .sum::<f64>()
        * dt;
    let want = [rms, peak, mean, change, settle, charge];
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            *g == w || (g - w).abs() <= 1e-12 * w.abs(),
            "{}: {g} vs {w}",
            metrics[i]
        );
    }
    println!("rms {rms} peak {peak} settle {settle}");
    assert!(
        rms > 0.0 && peak > 0.0 && settle > 0.0 && settle < 0.3,
        "the busy scenario moves and settles"
    );
}

/// Scenarios that differ in everything a batch may vary: configuration, map, mode, gains,
/// profiles (one of samples), seed, duration, spring model.
fn jobs<'a>(
    a: &'a ActuatorConfig,
    map_a: &'a TorqueMap,
    b: &'a ActuatorConfig,
    samples: &'a [f64],
) -> Vec<Job<'a>> {
    let mut out = Vec::new();
    for i in 0..7 {
        let mut sc = busy_scenario(a, 0.15 + 0.02 * i as f64);
        sc.sensors.seed = 100 + i as u64;
        sc.controller.pid.gains.kp *= 1.0 + 0.1 * i as f64;
        let (config, map) = match i % 3 {
            0 => (a, Some(map_a.view())),
            1 => (a, None),
            _ => (b, None),
        };
        if map.is_some() {
            sc.plant.spring = SpringModel::Map;
        }
        if i == 4 {
            sc.reference = Profile::Samples(samples);
        }
        if i == 5 {
            sc = Scenario::new(b, Mode::Torque, 0.1);
            sc.plant.spring = SpringModel::SmallDeflection;
            sc.reference = Profile::Constant(3.0);
        }
        out.push(Job {
            config,
            map,
            scenario: sc,
        });
    }
    out
}

#[test]
fn each_lane_equals_its_scenario_run_alone_bit_for_bit() {
    let a = ActuatorConfig::paper_prototype();
    let mut b = a;
    b.link.inertia *= 1.7;
    let map_a = map(&a);
    let samples: Vec<f64> = (0..150).map(|k| 0.2 * (k as f64 * 0.03).sin()).collect();
    let jobs = jobs(&a, &map_a, &b, &samples);
    let channels = [Channel::LinkAngle, Channel::Error, Channel::CurrentCmd1];
    let metrics = [
        Metric::whole(Channel::Error, Statistic::Rms),
        Metric::whole(Channel::TauM, Statistic::MaxAbs),
    ];
    let rec = Record {
        channels: &channels,
        decimate: 2,
        metrics: &metrics,
    };
    // Each scenario alone.
    let alone: Vec<_> = jobs
        .iter()
        .map(|j| {
            let mut out = vec![0.0; rec.buffer_len(j.scenario.ticks())];
            let mut m = [0.0; 2];
            let s = run_record(j.config, j.map, &j.scenario, &rec, &mut out, &mut m).unwrap();
            (out, m, s)
        })
        .collect();
    let offsets = buffer_offsets(&jobs, &rec);
    for (threads, lanes) in [(1, 1), (1, 3), (2, 2), (2, 4), (3, 1)] {
        let mut out = vec![f64::NAN; offsets[jobs.len()]];
        let mut m = vec![f64::NAN; jobs.len() * 2];
        let summaries = run_batch(
            &jobs,
            &rec,
            &mut out,
            &mut m,
            BatchOptions { threads, lanes },
        )
        .unwrap();
        assert_eq!(summaries.len(), jobs.len());
        for (i, (o, mm, s)) in alone.iter().enumerate() {
            let ctx = format!("job {i}, {threads} threads x {lanes} lanes");
            assert_eq!(bits(&out[offsets[i]..offsets[i + 1]]), bits(o), "{ctx}");
            assert_eq!(bits(&m[2 * i..2 * i + 2]), bits(mm), "{ctx}");
            assert_eq!(summaries[i], *s, "{ctx}");
        }
    }
    // The full record too (run_into's buffer), one job per lane.
    let all = Record::ALL;
    let off = buffer_offsets(&jobs[..3], &all);
    let mut out = vec![0.0; off[3]];
    run_batch(&jobs[..3], &all, &mut out, &mut [], BatchOptions::default()).unwrap();
    for (i, j) in jobs[..3].iter().enumerate() {
        let mut one = vec![0.0; j.scenario.buffer_len()];
        run_into(j.config, j.map, &j.scenario, &mut one).unwrap();
        assert_eq!(bits(&out[off[i]..off[i + 1]]), bits(&one), "job {i}");
    }
    assert_eq!(off[1], CHANNELS.len() * jobs[0].scenario.ticks());
}

#[test]
fn a_bad_scenario_is_named_by_its_index_and_nothing_runs() {
    let a = ActuatorConfig::paper_prototype();
    let map_a = map(&a);
    let samples = [0.0; 10];
    let mut jobs = jobs(&a, &map_a, &a, &samples);
    jobs[3].scenario.dt = -1.0;
    let rec = Record {
        channels: &[Channel::LinkAngle],
        decimate: 1,
        metrics: &[],
    };
    let mut out = vec![7.0; 10_000];
    let e = run_batch(&jobs, &rec, &mut out, &mut [], BatchOptions::default()).unwrap_err();
    assert_eq!(e.index, 3);
    assert!(matches!(
        e.error,
        SetupError::OutOfRange {
            name: "scenario.dt",
            ..
        }
    ));
    assert!(out.iter().all(|v| *v == 7.0), "nothing ran");
    let e = run_batch(&jobs[..1], &rec, &mut [], &mut [], BatchOptions::default()).unwrap_err();
    assert_eq!(e.index, usize::MAX);
    assert!(matches!(e.error, SetupError::BufferTooShort { .. }));
    let e = run_batch(
        &jobs[..1],
        &rec,
        &mut out,
        &mut [],
        BatchOptions {
            threads: 1,
            lanes: 0,
        },
    )
    .unwrap_err();
    assert!(matches!(
        e.error,
        SetupError::OutOfRange {
            name: "batch.lanes",
            ..
        }
    ));
}
