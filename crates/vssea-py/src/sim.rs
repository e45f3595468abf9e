//! Scenario runner bindings: a scenario spec (JSON text of `vssea_core::sim::spec::ScenarioSpec`,
//! its sample arrays as float64 arrays) and what to keep (`RecordSpec` JSON) in, the
//! channel-major recording, the metrics and a summary out; a batch of them likewise. The loops
//! run in `vssea_core::sim::{run_record, batch::run_batch}` with the GIL released; nothing here
//! computes anything.

use crate::errors::{Error, R};
use crate::{ActuatorConfig, TorqueMap};
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use vssea_core::fault::SetupError;
use vssea_core::sim::batch::{buffer_offsets, BatchError, BatchOptions, Job};
use vssea_core::sim::spec::{fault_names, RecordSpec, ScenarioSpec, FAULT_NAMES, MAX_TICKS};
use vssea_core::sim::{run_record, Channel, Metric, Record, Summary, CHANNELS};

pub(crate) use crate::errors::ScenarioError;

/// A spec (JSON) with its sample arrays (`{field: float64 array}`, see
/// `ScenarioSpec::set_samples`): arrays cross as arrays, copied once. Errors start with
/// `prefix` (which scenario of a batch).
fn parse_spec(spec: &str, samples: Option<&Bound<'_, PyDict>>, prefix: &str) -> R<ScenarioSpec> {
    let err = |m: String| Error(ScenarioError::new_err(format!("{prefix}{m}")));
    let mut parsed = ScenarioSpec::from_json(spec).map_err(|e| err(e.to_string()))?;
    if let Some(d) = samples {
        for (k, v) in d.iter() {
            let name: String = k.extract().map_err(Error)?;
            let arr: PyReadonlyArray1<'_, f64> = v.extract().map_err(|_| {
                err(format!(
                    "{name}: samples must be a one-dimensional float64 array"
                ))
            })?;
            parsed
                .set_samples(&name, arr.as_array().to_vec())
                .map_err(|e| err(e.to_string()))?;
        }
    }
    Ok(parsed)
}

/// A record (JSON of `vssea_core::sim::spec::RecordSpec`; `None`: every channel, every tick).
fn parse_record(record: Option<&str>) -> R<(Vec<Channel>, Vec<Metric>, usize)> {
    match record {
        None => Ok((Channel::ALL.to_vec(), Vec::new(), 1)),
        Some(text) => {
            let r = RecordSpec::from_json(text)?;
            let (c, m) = r.resolve()?;
            Ok((c, m, r.decimate()))
        }
    }
}

/// `numpy.empty(shape)`: a MemoryError instead of an abort; the core writes every value.
fn empty<'py, D: numpy::ndarray::Dimension>(
    py: Python<'py>,
    shape: impl IntoPyObject<'py>,
) -> R<Bound<'py, numpy::PyArray<f64, D>>> {
    py.import("numpy")
        .and_then(|np| np.call_method1("empty", (shape,)))
        .and_then(|a| Ok(a.cast_into::<numpy::PyArray<f64, D>>()?))
        .map_err(Error)
}

fn summary_dict<'py>(py: Python<'py>, summary: &Summary) -> R<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let s = summary.final_state;
    let state = PyDict::new(py);
    for (k, v) in [
        ("q_m1", s.q_m1),
        ("w_m1", s.w_m1),
        ("q_l", s.q_l),
        ("w_l", s.w_l),
        ("q_m2", s.q_m2),
        ("w_m2", s.w_m2),
    ] {
        state.set_item(k, v).map_err(Error)?;
    }
    let names: Vec<&str> = fault_names(summary.faults).collect();
    d.set_item("ticks", summary.ticks).map_err(Error)?;
    d.set_item("faults", summary.faults.0).map_err(Error)?;
    d.set_item("fault_names", names).map_err(Error)?;
    d.set_item("final_state", state).map_err(Error)?;
    Ok(d)
}

/// Run the scenario `spec` (JSON) on `config`; `map` (a `TorqueMap` built from `config`, or
/// from a configuration with the same spring: `ActuatorConfig::same_spring`) is needed for the
/// map spring model; `samples` maps profile fields to float64 arrays (one value
/// per tick); `record` (JSON: `channels`, `decimate`, `metrics`) chooses what is kept.
/// Returns `(recording, metrics, summary)`: the recording is a `(len(channels), rows)` float64
/// array (every channel of `CHANNELS` at every tick without a record), the metrics a float64
/// array (one per metric), the summary a dict with `ticks`, `faults` (bit set), `fault_names`
/// and `final_state` (rad, rad/s).
#[pyfunction]
#[pyo3(signature = (config, map, spec, samples=None, record=None))]
#[allow(clippy::type_complexity)]
fn run_scenario<'py>(
    py: Python<'py>,
    config: PyRef<'py, ActuatorConfig>,
    map: Option<PyRef<'py, TorqueMap>>,
    spec: &str,
    samples: Option<&Bound<'py, PyDict>>,
    record: Option<&str>,
) -> R<(
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyDict>,
)> {
    let parsed = parse_spec(spec, samples, "")?;
    let (channels, metrics, decimate) = parse_record(record)?;
    let rec = Record {
        channels: &channels,
        decimate,
        metrics: &metrics,
    };
    let cfg = config.0;
    let core_map = map.as_deref().map(|m| &m.0);
    if core_map.is_some_and(|m| !m.config().same_spring(&cfg)) {
        return Err(SetupError::MapConfigMismatch.into());
    }
    let sc = parsed.scenario(&cfg)?;
    rec.validate(sc.ticks(), sc.dt)?;
    let out = empty::<numpy::Ix2>(py, (channels.len(), rec.rows(sc.ticks())))?;
    let m = empty::<numpy::Ix1>(py, metrics.len())?;
    let summary = {
        let mut rw = out.try_readwrite().map_err(|e| Error(e.into()))?;
        let buf = rw.as_slice_mut().map_err(|e| Error(e.into()))?;
        let mut mw = m.try_readwrite().map_err(|e| Error(e.into()))?;
        let mbuf = mw.as_slice_mut().map_err(|e| Error(e.into()))?;
        let view = core_map.map(|m| m.view());
        py.detach(|| run_record(&cfg, view, &sc, &rec, buf, mbuf))?
    };
    Ok((out, m, summary_dict(py, &summary)?))
}

/// Run a batch of scenarios (`vssea_core::sim::batch::run_batch`, GIL released): `jobs` is a
/// list of `(config, map or None, spec JSON, samples dict or None)`, `record` what each keeps
/// (as in `run_scenario`), `threads` (0: the machine's) and `lanes` how it is spread. Returns
/// `(channels, offsets, metrics, summaries)`: one float64 array holding every job's recording
/// (job `i`'s `(len(channels), rows)` block at `channels[offsets[i]:offsets[i + 1]]`), the
/// offsets, a `(len(jobs), len(metrics))` float64 array and one summary dict per job.
#[pyfunction]
#[pyo3(signature = (jobs, record=None, threads=0, lanes=4))]
#[allow(clippy::type_complexity)]
fn run_batch<'py>(
    py: Python<'py>,
    jobs: Vec<(
        PyRef<'py, ActuatorConfig>,
        Option<PyRef<'py, TorqueMap>>,
        String,
        Option<Bound<'py, PyDict>>,
    )>,
    record: Option<&str>,
    threads: usize,
    lanes: usize,
) -> R<(
    Bound<'py, PyArray1<f64>>,
    Vec<usize>,
    Bound<'py, PyArray2<f64>>,
    Vec<Bound<'py, PyDict>>,
)> {
    let (channels, metrics, decimate) = parse_record(record)?;
    let rec = Record {
        channels: &channels,
        decimate,
        metrics: &metrics,
    };
    let at = |index, error| BatchError { index, error };
    let mut specs = Vec::with_capacity(jobs.len());
    let mut configs = Vec::with_capacity(jobs.len());
    for (i, (config, map, spec, samples)) in jobs.iter().enumerate() {
        let s = parse_spec(
            spec,
            samples.as_ref(),
            &format!("scenario {i} of the batch: "),
        )?;
        if map
            .as_deref()
            .is_some_and(|m| !m.0.config().same_spring(&config.0))
        {
            return Err(at(i, SetupError::MapConfigMismatch).into());
        }
        specs.push(s);
        configs.push(config.0);
    }
    let mut core_jobs = Vec::with_capacity(jobs.len());
    for (i, ((spec, cfg), (_, map, _, _))) in specs.iter().zip(&configs).zip(&jobs).enumerate() {
        core_jobs.push(Job {
            config: cfg,
            map: map.as_deref().map(|m| m.0.view()),
            scenario: spec.scenario(cfg).map_err(|e| at(i, e))?,
        });
    }
    let offsets = buffer_offsets(&core_jobs, &rec);
    for (i, j) in core_jobs.iter().enumerate() {
        rec.validate(j.scenario.ticks(), j.scenario.dt)
            .map_err(|e| at(i, e))?;
    }
    let out = empty::<numpy::Ix1>(py, offsets[core_jobs.len()])?;
    let m = empty::<numpy::Ix2>(py, (core_jobs.len(), metrics.len()))?;
    let summaries = {
        let mut rw = out.try_readwrite().map_err(|e| Error(e.into()))?;
        let buf = rw.as_slice_mut().map_err(|e| Error(e.into()))?;
        let mut mw = m.try_readwrite().map_err(|e| Error(e.into()))?;
        let mbuf = mw.as_slice_mut().map_err(|e| Error(e.into()))?;
        let options = BatchOptions { threads, lanes };
        py.detach(|| vssea_core::sim::batch::run_batch(&core_jobs, &rec, buf, mbuf, options))?
    };
    let dicts = summaries
        .iter()
        .map(|s| summary_dict(py, s))
        .collect::<R<Vec<_>>>()?;
    Ok((out, offsets, m, dicts))
}

/// Register the scenario runner, `ScenarioError`, `CHANNELS` (`(name, unit, description)`
/// in row order), `FAULT_NAMES` (`(name, bit)`) and `MAX_TICKS` on the module.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("CHANNELS", CHANNELS.to_vec())?;
    m.add(
        "FAULT_NAMES",
        FAULT_NAMES
            .iter()
            .map(|(n, f)| (*n, f.0))
            .collect::<Vec<_>>(),
    )?;
    m.add("MAX_TICKS", MAX_TICKS)?;
    m.add_function(wrap_pyfunction!(run_scenario, m)?)?;
    m.add_function(wrap_pyfunction!(run_batch, m)?)?;
    Ok(())
}
