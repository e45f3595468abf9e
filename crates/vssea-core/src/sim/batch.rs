//! Many scenarios at once (feature `std`): a batch of independent runs, each kept as a
//! [`Record`] asks, written into caller-provided buffers, interleaved in lanes on each thread
//! and spread over threads.
//!
//! One closed-loop trajectory is a chain of dependent steps; independent trajectories are not.
//! A thread runs `lanes` scenarios tick by tick in one loop (lane 0's tick `k`, lane 1's tick
//! `k`, ...), each with the same code as [`run_record`](super::run_record), and the batch's
//! groups of lanes are handed to `threads` threads as they come free. Each lane is a pure
//! function of its own job: its channels, metrics and summary are bit-identical to
//! [`run_record`](super::run_record) of the same job alone, whatever the lanes, the threads and
//! the order (tested).
//!
//! Buffers: job `i`'s channels are `out[offsets[i] .. offsets[i + 1]]` ([`buffer_offsets`]: the
//! jobs' [`Record::buffer_len`] summed; jobs may have different durations), channel-major as
//! in [`run_record`](super::run_record); its metrics are `metrics[i * m .. (i + 1) * m]` with
//! `m = record.metrics.len()`.

use super::record::{Record, Recorder};
use super::{back_emf_constants, check_buffers, pre_tick, setup, tick_row, Scenario, Summary};
use crate::config::ActuatorConfig;
use crate::control::ActuatorController;
use crate::fault::{Faults, SetupError};
use crate::map::MapView;
use crate::plant::hardware::{Hardware, SimulatedHardware};
use core::fmt;
use std::sync::Mutex;
use std::vec::Vec;

/// One scenario of a batch on its actuator. Jobs of one configuration share its map (a
/// [`MapView`] borrows the tables).
#[derive(Clone, Copy, Debug)]
pub struct Job<'a> {
    /// The actuator.
    pub config: &'a ActuatorConfig,
    /// Its torque map (required for the map spring model; must come from `config`).
    pub map: Option<MapView<'a>>,
    /// The scenario.
    pub scenario: Scenario<'a>,
}

/// How a batch is spread.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BatchOptions {
    /// Threads (0: the machine's, [`crate::par::available_threads`]); never more than there
    /// are groups of lanes.
    pub threads: usize,
    /// Scenarios interleaved on one thread (>= 1).
    pub lanes: usize,
}

impl Default for BatchOptions {
    /// The machine's threads, 4 lanes each.
    fn default() -> Self {
        BatchOptions {
            threads: 0,
            lanes: 4,
        }
    }
}

/// A batch that cannot run: job `index`'s scenario or record is invalid (nothing ran).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BatchError {
    /// The job's index in the batch (`usize::MAX`: the batch's own buffers or options).
    pub index: usize,
    /// What is wrong.
    pub error: SetupError,
}

impl fmt::Display for BatchError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.index == usize::MAX {
            write!(f, "batch: {}", self.error)
        } else {
            write!(f, "scenario {} of the batch: {}", self.index, self.error)
        }
    }
}

impl std::error::Error for BatchError {}

/// Where each job's channels start in the batch's channel buffer: `jobs.len() + 1` offsets, the
/// last the length the buffer needs.
pub fn buffer_offsets(jobs: &[Job<'_>], record: &Record<'_>) -> Vec<usize> {
    let mut offsets = Vec::with_capacity(jobs.len() + 1);
    let mut at = 0usize;
    offsets.push(0);
    for j in jobs {
        at = at.saturating_add(record.buffer_len(j.scenario.ticks()));
        offsets.push(at);
    }
    offsets
}

/// Run every job, keeping what `record` asks for (see the module docs for the buffers; `out` at
/// least the last of [`buffer_offsets`], `metrics` at least `jobs.len() * record.metrics.len()`).
/// Every job is validated before any runs; the first invalid one is the error. Returns each
/// job's summary, in job order.
pub fn run_batch(
    jobs: &[Job<'_>],
    record: &Record<'_>,
    out: &mut [f64],
    metrics: &mut [f64],
    options: BatchOptions,
) -> Result<Vec<Summary>, BatchError> {
    let batch = |error| BatchError {
        index: usize::MAX,
        error,
    };
    if options.lanes == 0 || options.lanes > 1024 {
        return Err(batch(SetupError::OutOfRange {
            name: "batch.lanes",
            value: options.lanes as f64,
            min: 1.0,
            max: 1024.0,
        }));
    }
    let offsets = buffer_offsets(jobs, record);
    let m = record.metrics.len();
    for (len, needed) in [
        (out.len(), offsets[jobs.len()]),
        (metrics.len(), jobs.len().saturating_mul(m)),
    ] {
        if len < needed {
            return Err(batch(SetupError::BufferTooShort { len, needed }));
        }
    }
    let mut parts = Vec::with_capacity(jobs.len());
    for (index, j) in jobs.iter().enumerate() {
        let at = |error| BatchError { index, error };
        check_buffers(&j.scenario, record, usize::MAX, usize::MAX).map_err(at)?;
        parts.push(setup(j.config, j.map, &j.scenario).map_err(at)?);
    }

    // Each job's own slices of the buffers, in groups of `lanes` jobs.
    let mut slots = Vec::with_capacity(jobs.len());
    let (mut rest_out, mut rest_metrics) = (out, metrics);
    for (i, (j, (hw, ctl))) in jobs.iter().zip(parts).enumerate() {
        let (o, r) = core::mem::take(&mut rest_out).split_at_mut(offsets[i + 1] - offsets[i]);
        let (mm, rm) = core::mem::take(&mut rest_metrics).split_at_mut(m);
        rest_out = r;
        rest_metrics = rm;
        slots.push(Slot {
            index: i,
            job: j,
            hw,
            ctl,
            out: o,
            metrics: mm,
        });
    }
    let mut groups: Vec<Vec<Slot<'_, '_, '_>>> = Vec::new();
    let mut it = slots.into_iter().peekable();
    while it.peek().is_some() {
        groups.push(it.by_ref().take(options.lanes).collect());
    }
    let threads = crate::par::threads_for(groups.len(), 1, options.threads);
    let mut summaries: Vec<Option<Summary>> = std::vec![None; jobs.len()];
    if threads <= 1 {
        for g in groups {
            for (i, s) in run_lanes(g, record) {
                summaries[i] = Some(s);
            }
        }
    } else {
        // Groups are taken from the front as threads come free (durations may differ).
        groups.reverse();
        let queue = Mutex::new(groups);
        let done: Vec<Vec<(usize, Summary)>> = std::thread::scope(|s| {
            let handles: Vec<_> = (0..threads)
                .map(|_| {
                    s.spawn(|| {
                        let mut done = Vec::new();
                        loop {
                            // A poisoned queue means another worker panicked; its join re-raises.
                            let next = queue.lock().ok().and_then(|mut q| q.pop());
                            match next {
                                Some(g) => done.extend(run_lanes(g, record)),
                                None => return done,
                            }
                        }
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
                .collect()
        });
        for (i, s) in done.into_iter().flatten() {
            summaries[i] = Some(s);
        }
    }
    // Every job is in exactly one group and every group ran.
    Ok(summaries.into_iter().flatten().collect())
}

/// One job, set up, with its slices of the batch's buffers.
struct Slot<'j, 'a, 'b> {
    index: usize,
    job: &'j Job<'a>,
    hw: SimulatedHardware<'a>,
    ctl: ActuatorController<'a>,
    out: &'b mut [f64],
    metrics: &'b mut [f64],
}

/// A running scenario of a group.
struct Lane<'j, 'a, 'r, 'b> {
    index: usize,
    scenario: &'j Scenario<'a>,
    hw: SimulatedHardware<'a>,
    ctl: ActuatorController<'a>,
    rec: Recorder<'r, 'b>,
    metrics: &'b mut [f64],
    ticks: usize,
    ke: [f64; 2],
    all: Faults,
}

/// Run a group of set-up jobs tick by tick in one loop (the tick of
/// [`run_record`](super::run_record)); `(job index, summary)` of each.
fn run_lanes<'r>(group: Vec<Slot<'_, '_, '_>>, record: &Record<'r>) -> Vec<(usize, Summary)> {
    let mut lanes: Vec<Lane<'_, '_, 'r, '_>> = group
        .into_iter()
        .map(|s| {
            let sc = &s.job.scenario;
            let ticks = sc.ticks();
            Lane {
                index: s.index,
                scenario: sc,
                hw: s.hw,
                ctl: s.ctl,
                rec: Recorder::new(*record, s.out, ticks, sc.dt),
                metrics: s.metrics,
                ticks,
                ke: back_emf_constants(s.job.config),
                all: Faults::NONE,
            }
        })
        .collect();
    let longest = lanes.iter().map(|l| l.ticks).max().unwrap_or(0);
    for k in 0..longest {
        for l in lanes.iter_mut() {
            if k < l.ticks {
                let t = pre_tick(&mut l.hw, &mut l.ctl, l.scenario, k);
                l.hw.write(&t.cmd);
                let row = tick_row(&t, &l.hw, k, l.scenario.dt, l.ke, &mut l.all);
                l.rec.push(k, &row);
            }
        }
    }
    lanes
        .into_iter()
        .map(|l| {
            l.rec.finish(l.metrics);
            let summary = Summary {
                ticks: l.ticks,
                faults: l.all,
                final_state: *l.hw.plant().state(),
            };
            (l.index, summary)
        })
        .collect()
}
