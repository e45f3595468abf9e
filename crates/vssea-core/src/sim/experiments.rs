//! The paper's experiments (Section IV, Figs. 9-15) as one table of plain data (feature
//! `std`): every experiment's figure, title, modes, variants and parameters with the paper's
//! defaults and their units, and the scenario each panel runs. The Python layer
//! (`vssea.experiments`, `Simulator.experiment`) and the Rust tests read this table; nothing
//! else lists the experiments.
//!
//! An experiment runs in a *mode* (`"soft"`, `"stiff"`: the prototype's softest and stiffest
//! zero-deflection stiffness) and a *variant* (`"slow"` / `"fast"`, `"regulation"` /
//! `"tracking"`). Its defaults are given by scope: `"*"` (every panel), a mode, a variant, or
//! `"mode/variant"`, later scopes overriding earlier ones. A [`Panel`] names one (experiment,
//! mode, variant) with the paper's defaults (`fig11_stiff_fast`).
//!
//! A panel becomes a [`ScenarioSpec`] through its JSON form (the one a user writes), so a
//! table entry is checked by the same validation as any spec.
//!
//! ```
//! use vssea_core::sim::experiments;
//! use vssea_core::ActuatorConfig;
//! let cfg = ActuatorConfig::paper_prototype();
//! let spec = experiments::panel("fig9_soft").unwrap().spec(&cfg, None).unwrap();
//! assert_eq!(spec.duration, 4.5);
//! ```

use crate::config::ActuatorConfig;
use crate::control::profile::Sample;
use crate::control::{ActuatorController, ControllerConfig, Mode};
use crate::map::TorqueMap;
use crate::sim::spec::{ScenarioSpec, SpecError};
use core::f64::consts::{FRAC_PI_2, PI};
use core::fmt;
use serde_json::{json, Map, Value as Json};
use std::string::{String, ToString};
use std::vec::Vec;
use std::{format, vec};

/// Softest zero-deflection stiffness of the prototype, Nm/rad (Section IV: "21 Nm/rad").
pub const SOFT: f64 = 21.0;
/// Stiffest zero-deflection stiffness of the prototype, Nm/rad (Section IV: "985 Nm/rad").
pub const STIFF: f64 = 985.0;
/// Eq. 14's proportional gain (Fig. 12 caption: Kp = 2500), Nm/rad at the gear output.
pub const EQ14_KP: f64 = 2500.0;
/// Stiffness of the wall the force experiments press against, Nm/rad. The paper does not
/// give its stiffness (Figs. 12 and 14 show a rigid stop); 1e4 Nm/rad is ten times the
/// stiffest spring, so the spring, not the wall, sets the deflection.
pub const WALL_STIFFNESS: f64 = 1e4;
/// Damping of that wall, Nm s/rad (enough to end a contact bounce within a few ms).
pub const WALL_DAMPING: f64 = 20.0;
/// How far inside the roller travel Fig. 13's modulation turns, m (the stiffness loop keeps
/// that margin from the end stops).
pub const ROLLER_INSET: f64 = 2e-5;

/// A parameter's value: a number in the parameter's unit, or a flag.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Value {
    /// A number, in the unit [`param_info`] gives.
    Number(f64),
    /// A switch (`tracking`).
    Flag(bool),
}

impl Value {
    fn kind(&self) -> &'static str {
        match self {
            Value::Number(_) => "number",
            Value::Flag(_) => "bool",
        }
    }
}

impl fmt::Display for Value {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Value::Number(x) => write!(f, "{x}"),
            Value::Flag(b) => write!(f, "{b}"),
        }
    }
}

/// What a parameter is and its unit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ParamInfo {
    /// Name, as in overrides (`load_time`).
    pub name: &'static str,
    /// SI unit (`"1"` for a ratio, `"bool"` for a flag).
    pub unit: &'static str,
    /// What it sets.
    pub description: &'static str,
}

/// Every parameter an experiment may take, with its unit.
pub const PARAMS: &[ParamInfo] = &[
    p(
        "stiffness",
        "Nm/rad",
        "zero-deflection stiffness motor 2 holds",
    ),
    p(
        "stiffness_mean",
        "Nm/rad",
        "mean of the modulated stiffness reference",
    ),
    p("reference", "rad", "reference of the position loop"),
    p(
        "load",
        "Nm",
        "load torque on the link after load_time (enters Eq. 1 as -tau_l)",
    ),
    p("load_time", "s", "when the load is applied"),
    p("duration", "s", "length of the run"),
    p(
        "start",
        "s",
        "when the reference (or the modulation) starts",
    ),
    p("hold", "s", "rest after the roller cycle"),
    p(
        "ramp",
        "s",
        "duration of the ramp of the deflection reference",
    ),
    p(
        "amplitude",
        "rad",
        "amplitude K of the reference (a fraction of the deflection in Fig. 12)",
    ),
    p(
        "frequency",
        "Hz",
        "frequency of the reference or of the modulation",
    ),
    p(
        "deflection",
        "rad",
        "deflection reference q_l - q_g (the paper's sign)",
    ),
    p(
        "torque",
        "Nm",
        "spring torque the deflection reference is chosen for",
    ),
    p(
        "modulation",
        "1",
        "peak-to-peak stiffness modulation as a fraction of the stiffness",
    ),
    p(
        "tracking",
        "bool",
        "sinusoidal deflection reference instead of a step",
    ),
    p(
        "wall_stiffness",
        "Nm/rad",
        "stiffness of the wall at q_l = 0",
    ),
    p("wall_damping", "Nm s/rad", "damping of the wall"),
];

const fn p(name: &'static str, unit: &'static str, description: &'static str) -> ParamInfo {
    ParamInfo {
        name,
        unit,
        description,
    }
}

/// The description and unit of parameter `name`.
pub fn param_info(name: &str) -> Option<&'static ParamInfo> {
    PARAMS.iter().find(|p| p.name == name)
}

/// Parameters whose unit in one experiment differs from [`PARAMS`]': `(experiment, parameter,
/// unit)`. Fig. 12's `amplitude` is the sine's amplitude as a fraction of the deflection step
/// (its scenario multiplies it by the deflection), not an angle.
pub const UNIT_EXCEPTIONS: &[(&str, &str, &str)] = &[("fig12", "amplitude", "1")];

/// Defaults that apply in one scope: `"*"`, a mode, a variant or `"mode/variant"`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scope {
    /// Where the values apply.
    pub key: &'static str,
    /// Parameter name and default.
    pub values: &'static [(&'static str, Value)],
}

/// What the parameters of one panel turn into.
type Build = fn(&Params, &Context<'_>) -> Result<Json, ExperimentError>;

/// One of the paper's experiments.
#[derive(Clone, Copy)]
pub struct Experiment {
    /// `fig9` ... `fig15`.
    pub name: &'static str,
    /// `Fig. 9`.
    pub figure: &'static str,
    /// What it shows.
    pub title: &'static str,
    /// The modes it runs in, in the paper's panel order (empty: the mode does not apply).
    pub modes: &'static [&'static str],
    /// Its variants (empty: one scenario per mode).
    pub variants: &'static [&'static str],
    /// The paper's parameters by scope.
    pub defaults: &'static [Scope],
    /// Whether its scenario is chosen from the torque map (so [`Experiment::spec`] needs one).
    pub needs_map: bool,
    build: Build,
}

impl fmt::Debug for Experiment {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Experiment")
            .field("name", &self.name)
            .field("figure", &self.figure)
            .field("modes", &self.modes)
            .field("variants", &self.variants)
            .field("needs_map", &self.needs_map)
            .finish_non_exhaustive()
    }
}

/// The parameters of one panel: every default with the overrides applied, in table order.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Params {
    /// Name and value.
    pub values: Vec<(&'static str, Value)>,
}

impl Params {
    /// The value of `name`.
    pub fn get(&self, name: &str) -> Option<Value> {
        self.values
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, v)| *v)
    }

    fn set(&mut self, name: &'static str, v: Value) {
        match self.values.iter_mut().find(|(n, _)| *n == name) {
            Some(slot) => slot.1 = v,
            None => self.values.push((name, v)),
        }
    }

    fn num(&self, name: &'static str) -> Result<f64, ExperimentError> {
        match self.get(name) {
            Some(Value::Number(x)) => Ok(x),
            _ => Err(ExperimentError::Missing { name }),
        }
    }

    fn flag(&self, name: &'static str) -> Result<bool, ExperimentError> {
        match self.get(name) {
            Some(Value::Flag(b)) => Ok(b),
            _ => Err(ExperimentError::Missing { name }),
        }
    }
}

/// What a panel's scenario may need beyond its parameters.
#[derive(Clone, Copy)]
pub struct Context<'a> {
    /// The actuator (roller travel, the stiffness loop's inverse model).
    pub config: &'a ActuatorConfig,
    /// The torque map (Fig. 14 chooses its deflection from the map's torque).
    pub map: Option<&'a TorqueMap>,
}

/// Why an experiment, a panel or its parameters were refused.
#[derive(Clone, Debug, PartialEq)]
pub enum ExperimentError {
    /// No experiment or panel of that name.
    Unknown {
        /// The name given.
        name: String,
        /// The names there are.
        choices: String,
    },
    /// A mode or variant the experiment does not have.
    Panel {
        /// The experiment (or panel) name.
        experiment: &'static str,
        /// What is wrong.
        message: String,
    },
    /// An override of a parameter the experiment does not take.
    UnknownParameter {
        /// The experiment.
        experiment: &'static str,
        /// The parameter given.
        name: String,
        /// The parameters it takes.
        allowed: String,
    },
    /// An override of the wrong kind (a flag for a number).
    WrongType {
        /// The experiment.
        experiment: &'static str,
        /// The parameter.
        name: &'static str,
        /// What the parameter takes.
        expected: &'static str,
        /// Its unit.
        unit: &'static str,
        /// What was given.
        got: Value,
    },
    /// A non-finite number.
    NotFinite {
        /// The experiment.
        experiment: &'static str,
        /// The parameter.
        name: &'static str,
        /// The value given.
        value: f64,
    },
    /// A parameter missing from the table (a bug in the table).
    Missing {
        /// The parameter.
        name: &'static str,
    },
    /// The panel needs the torque map and none was given.
    NeedsMap {
        /// The experiment.
        experiment: &'static str,
    },
    /// The torque asked for is beyond what the map's deflection range reaches.
    TorqueOutOfReach {
        /// The torque asked for, Nm.
        torque: f64,
        /// The stiffness, Nm/rad.
        stiffness: f64,
        /// The largest torque the map reaches at that stiffness, Nm.
        max: f64,
    },
    /// A number outside its range.
    OutOfRange {
        /// The quantity, with its unit in the message.
        name: &'static str,
        /// The value given.
        value: f64,
        /// Smallest allowed.
        min: f64,
        /// Largest allowed.
        max: f64,
    },
    /// The actuator configuration is invalid.
    Setup(String),
    /// The scenario the table built does not parse (a bug in the table).
    Spec(SpecError),
}

impl fmt::Display for ExperimentError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use ExperimentError::*;
        match self {
            Unknown { name, choices } => write!(f, "unknown experiment {name:?}; one of {choices}"),
            Panel {
                experiment,
                message,
            } => write!(f, "{experiment}: {message}"),
            UnknownParameter {
                experiment,
                name,
                allowed,
            } => write!(
                f,
                "{experiment}: unknown parameter {name:?}; one of {allowed}"
            ),
            WrongType {
                experiment,
                name,
                expected,
                unit,
                got,
            } => write!(
                f,
                "{experiment}: parameter {name:?} expects a {expected} ({unit}), got {got}"
            ),
            NotFinite {
                experiment,
                name,
                value,
            } => write!(
                f,
                "{experiment}: parameter {name:?} = {value} is not a finite number"
            ),
            Missing { name } => write!(f, "the experiment table has no default for {name:?}"),
            NeedsMap { experiment } => write!(
                f,
                "{experiment}: chooses its deflection from the torque map; give one"
            ),
            TorqueOutOfReach {
                torque,
                stiffness,
                max,
            } => write!(
                f,
                "torque = {torque} Nm is outside the allowed range [0, {max}] (what the map reaches at {stiffness} Nm/rad)"
            ),
            OutOfRange {
                name,
                value,
                min,
                max,
            } => write!(
                f,
                "{name} = {value} is outside the allowed range [{min}, {max}]"
            ),
            Setup(m) => write!(f, "{m}"),
            Spec(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for ExperimentError {}

const WALL: [(&str, Value); 2] = [
    ("wall_stiffness", Value::Number(WALL_STIFFNESS)),
    ("wall_damping", Value::Number(WALL_DAMPING)),
];

const FIG14: &[Scope] = &[
    Scope {
        key: "*",
        values: &[
            ("torque", Value::Number(5.0)),
            ("modulation", Value::Number(0.1)),
            ("frequency", Value::Number(0.5)),
            ("start", Value::Number(2.0)),
            ("duration", Value::Number(4.0)),
            ("ramp", Value::Number(0.5)),
            WALL[0],
            WALL[1],
        ],
    },
    Scope {
        key: "soft",
        values: &[
            ("stiffness", Value::Number(SOFT)),
            ("stiffness_mean", Value::Number(1.05 * SOFT)),
        ],
    },
    Scope {
        key: "stiff",
        values: &[
            ("stiffness", Value::Number(STIFF)),
            ("stiffness_mean", Value::Number(0.95 * STIFF)),
        ],
    },
];

/// The paper's experiments, in figure order.
pub const EXPERIMENTS: &[Experiment] = &[
    Experiment {
        name: "fig9",
        figure: "Fig. 9",
        title: "gear-position PID (Eq. 12) at pi/2 with a load on the link after 2 s",
        modes: &["soft", "stiff"],
        variants: &[],
        defaults: &[
            Scope {
                key: "*",
                values: &[
                    ("reference", Value::Number(FRAC_PI_2)),
                    ("load_time", Value::Number(2.0)),
                    ("duration", Value::Number(4.5)),
                ],
            },
            Scope {
                key: "soft",
                values: &[("stiffness", Value::Number(SOFT)), ("load", Value::Number(5.0))],
            },
            Scope {
                key: "stiff",
                values: &[
                    ("stiffness", Value::Number(STIFF)),
                    ("load", Value::Number(15.0)),
                ],
            },
        ],
        needs_map: false,
        build: |p, _| load_step("gear_position", p),
    },
    Experiment {
        name: "fig10",
        figure: "Fig. 10",
        title: "link-position PID (Eq. 13) at pi/2 with a load on the link",
        modes: &["soft", "stiff"],
        variants: &[],
        defaults: &[
            Scope {
                key: "*",
                values: &[("reference", Value::Number(FRAC_PI_2))],
            },
            Scope {
                key: "soft",
                values: &[
                    ("stiffness", Value::Number(SOFT)),
                    ("load", Value::Number(0.5)),
                    ("load_time", Value::Number(3.0)),
                    ("duration", Value::Number(4.0)),
                ],
            },
            Scope {
                key: "stiff",
                values: &[
                    ("stiffness", Value::Number(STIFF)),
                    ("load", Value::Number(10.0)),
                    ("load_time", Value::Number(2.5)),
                    ("duration", Value::Number(5.0)),
                ],
            },
        ],
        needs_map: false,
        build: |p, _| load_step("link_position", p),
    },
    Experiment {
        name: "fig11",
        figure: "Fig. 11",
        title: "link trajectory tracking (Eq. 13), K (1 - cos(2 pi f (t - 1)))",
        modes: &["soft", "stiff"],
        variants: &["slow", "fast"],
        defaults: &[
            Scope {
                key: "*",
                values: &[("start", Value::Number(1.0))],
            },
            Scope {
                key: "soft",
                values: &[("stiffness", Value::Number(SOFT))],
            },
            Scope {
                key: "stiff",
                values: &[("stiffness", Value::Number(STIFF))],
            },
            Scope {
                key: "slow",
                values: &[
                    ("amplitude", Value::Number(2.0 * PI)),
                    ("frequency", Value::Number(0.1)),
                    ("duration", Value::Number(6.0)),
                ],
            },
            Scope {
                key: "fast",
                values: &[
                    ("amplitude", Value::Number(FRAC_PI_2)),
                    ("frequency", Value::Number(1.0)),
                    ("duration", Value::Number(2.5)),
                ],
            },
        ],
        needs_map: false,
        build: fig11,
    },
    Experiment {
        name: "fig12",
        figure: "Fig. 12",
        title: "force control by the deflection PID (Eq. 14) against a wall",
        modes: &["soft", "stiff"],
        variants: &["regulation", "tracking"],
        defaults: &[
            Scope {
                key: "*",
                values: &[
                    ("start", Value::Number(1.0)),
                    ("duration", Value::Number(4.0)),
                    ("amplitude", Value::Number(0.5)),
                    ("frequency", Value::Number(0.5)),
                    WALL[0],
                    WALL[1],
                ],
            },
            Scope {
                key: "soft",
                values: &[
                    ("stiffness", Value::Number(SOFT)),
                    ("deflection", Value::Number(-0.2)),
                ],
            },
            Scope {
                key: "stiff",
                values: &[
                    ("stiffness", Value::Number(STIFF)),
                    ("deflection", Value::Number(-0.02)),
                ],
            },
            Scope {
                key: "regulation",
                values: &[("tracking", Value::Flag(false))],
            },
            Scope {
                key: "tracking",
                values: &[("tracking", Value::Flag(true))],
            },
        ],
        needs_map: false,
        build: fig12,
    },
    Experiment {
        name: "fig13",
        figure: "Fig. 13",
        title: "stiffness modulation at equilibrium: rollers soft -> stiff -> soft, one (1 - cos) cycle",
        modes: &[],
        variants: &["slow", "fast"],
        defaults: &[
            Scope {
                key: "*",
                values: &[("start", Value::Number(1.0)), ("hold", Value::Number(1.0))],
            },
            Scope {
                key: "slow",
                values: &[("frequency", Value::Number(0.1))],
            },
            Scope {
                key: "fast",
                values: &[("frequency", Value::Number(1.0))],
            },
        ],
        needs_map: false,
        build: fig13,
    },
    Experiment {
        name: "fig14",
        figure: "Fig. 14",
        title: "10 % stiffness modulation at a non-equilibrium position (5 Nm against the wall)",
        modes: &["stiff", "soft"],
        variants: &[],
        defaults: FIG14,
        needs_map: true,
        build: fig14,
    },
    // Fig. 15 is not a run of its own in the paper: it is the energy of the Fig. 14 runs.
    Experiment {
        name: "fig15",
        figure: "Fig. 15",
        title: "energy of stiffness modulation vs the energy stored in the springs (the Fig. 14 runs)",
        modes: &["stiff", "soft"],
        variants: &[],
        defaults: FIG14,
        needs_map: true,
        build: fig14,
    },
];

/// One panel of a figure under a flat name, with the paper's defaults.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Panel {
    /// Flat name (`fig11_stiff_fast`).
    pub name: &'static str,
    /// The experiment.
    pub experiment: &'static str,
    /// Its mode, if the experiment has modes.
    pub mode: Option<&'static str>,
    /// Its variant, if the experiment has variants.
    pub variant: Option<&'static str>,
    /// What it shows.
    pub description: &'static str,
}

const fn panel_of(
    name: &'static str,
    experiment: &'static str,
    mode: Option<&'static str>,
    variant: Option<&'static str>,
    description: &'static str,
) -> Panel {
    Panel {
        name,
        experiment,
        mode,
        variant,
        description,
    }
}

/// Every panel of Figs. 9-14 under its flat name (Fig. 15 is the energy of Fig. 14's).
pub const PANELS: &[Panel] = &[
    panel_of(
        "fig9_soft",
        "fig9",
        Some("soft"),
        None,
        "Eq. 12 holds the gear at pi/2; 5 Nm from 2 s deflect the soft link by ~5/21 rad",
    ),
    panel_of(
        "fig9_stiff",
        "fig9",
        Some("stiff"),
        None,
        "Eq. 12 holds the gear at pi/2; 15 Nm from 2 s deflect the stiff link by ~15/985 rad",
    ),
    panel_of(
        "fig10_stiff",
        "fig10",
        Some("stiff"),
        None,
        "Eq. 13, stiff: the link at pi/2 rejects 10 Nm from 2.5 s",
    ),
    panel_of(
        "fig10_soft",
        "fig10",
        Some("soft"),
        None,
        "Eq. 13, soft: the link loop vibrates (0.5 Nm from 3 s)",
    ),
    panel_of(
        "fig11_stiff_slow",
        "fig11",
        Some("stiff"),
        Some("slow"),
        "Eq. 13, stiff: 2 pi (1 - cos) at 0.1 Hz from 1 s",
    ),
    panel_of(
        "fig11_soft_slow",
        "fig11",
        Some("soft"),
        Some("slow"),
        "Eq. 13, soft: 2 pi (1 - cos) at 0.1 Hz from 1 s",
    ),
    panel_of(
        "fig11_stiff_fast",
        "fig11",
        Some("stiff"),
        Some("fast"),
        "Eq. 13, stiff: pi/2 (1 - cos) at 1 Hz (saturates the drivers)",
    ),
    panel_of(
        "fig11_soft_fast",
        "fig11",
        Some("soft"),
        Some("fast"),
        "Eq. 13, soft: pi/2 (1 - cos) at 1 Hz (fails)",
    ),
    panel_of(
        "fig12_soft",
        "fig12",
        Some("soft"),
        Some("regulation"),
        "Eq. 14, soft: deflection -0.2 rad against a 1e4 Nm/rad wall from 1 s",
    ),
    panel_of(
        "fig12_stiff",
        "fig12",
        Some("stiff"),
        Some("regulation"),
        "Eq. 14, stiff: deflection -0.02 rad against the wall from 1 s",
    ),
    panel_of(
        "fig12_soft_tracking",
        "fig12",
        Some("soft"),
        Some("tracking"),
        "Eq. 14, soft: sinusoidal deflection -0.2 +- 0.1 rad at 0.5 Hz",
    ),
    panel_of(
        "fig12_stiff_tracking",
        "fig12",
        Some("stiff"),
        Some("tracking"),
        "Eq. 14, stiff: sinusoidal deflection -0.02 +- 0.01 rad at 0.5 Hz",
    ),
    panel_of(
        "fig13_slow",
        "fig13",
        None,
        Some("slow"),
        "stiffness soft -> stiff -> soft at equilibrium, one 0.1 Hz (1 - cos) roller cycle",
    ),
    panel_of(
        "fig13_fast",
        "fig13",
        None,
        Some("fast"),
        "stiffness soft -> stiff -> soft at equilibrium, one 1 Hz (1 - cos) roller cycle",
    ),
    panel_of(
        "fig14_soft",
        "fig14",
        Some("soft"),
        None,
        "10 % stiffness modulation at 0.5 Hz at 5 Nm against the wall, soft",
    ),
    panel_of(
        "fig14_stiff",
        "fig14",
        Some("stiff"),
        None,
        "10 % stiffness modulation at 0.5 Hz at 5 Nm against the wall, stiff",
    ),
];

fn names<'a>(it: impl Iterator<Item = &'a str>) -> String {
    it.collect::<Vec<_>>().join(", ")
}

/// The experiment called `name` (`fig9` ... `fig15`).
pub fn experiment(name: &str) -> Result<&'static Experiment, ExperimentError> {
    EXPERIMENTS
        .iter()
        .find(|e| e.name == name)
        .ok_or_else(|| ExperimentError::Unknown {
            name: name.into(),
            choices: names(EXPERIMENTS.iter().map(|e| e.name)),
        })
}

/// The panel called `name` (`fig11_stiff_fast`).
pub fn panel(name: &str) -> Result<&'static Panel, ExperimentError> {
    PANELS
        .iter()
        .find(|p| p.name == name)
        .ok_or_else(|| ExperimentError::Unknown {
            name: name.into(),
            choices: names(PANELS.iter().map(|p| p.name)),
        })
}

/// An experiment (`"fig11"`) or panel (`"fig11_stiff_fast"`) name with an optional mode and
/// variant -> the experiment, its mode and its variant (the first of each if not given).
pub fn resolve(
    name: &str,
    mode: Option<&str>,
    variant: Option<&str>,
) -> Result<
    (
        &'static Experiment,
        Option<&'static str>,
        Option<&'static str>,
    ),
    ExperimentError,
> {
    if let Some(p) = PANELS.iter().find(|p| p.name == name) {
        let e = experiment(p.experiment)?;
        if mode.is_some_and(|m| Some(m) != p.mode) || variant.is_some_and(|v| Some(v) != p.variant)
        {
            return Err(ExperimentError::Panel {
                experiment: p.name,
                message: format!(
                    "names {}; it cannot take mode {} / variant {}",
                    e.label(p.mode, p.variant),
                    mode.unwrap_or("-"),
                    variant.unwrap_or("-")
                ),
            });
        }
        return Ok((e, p.mode, p.variant));
    }
    let e =
        EXPERIMENTS
            .iter()
            .find(|e| e.name == name)
            .ok_or_else(|| ExperimentError::Unknown {
                name: name.into(),
                choices: names(
                    EXPERIMENTS
                        .iter()
                        .map(|e| e.name)
                        .chain(PANELS.iter().map(|p| p.name)),
                ),
            })?;
    let (m, v) = e.check(mode, variant)?;
    Ok((e, m, v))
}

impl Experiment {
    /// Every `(mode, variant)` the paper shows, in its panel order.
    pub fn panels(&self) -> Vec<(Option<&'static str>, Option<&'static str>)> {
        let modes: Vec<Option<&'static str>> = if self.modes.is_empty() {
            vec![None]
        } else {
            self.modes.iter().map(|m| Some(*m)).collect()
        };
        let variants: Vec<Option<&'static str>> = if self.variants.is_empty() {
            vec![None]
        } else {
            self.variants.iter().map(|v| Some(*v)).collect()
        };
        modes
            .iter()
            .flat_map(|m| variants.iter().map(move |v| (*m, *v)))
            .collect()
    }

    /// `fig11/stiff/fast`: the panel's name in file names and reports.
    pub fn label(&self, mode: Option<&str>, variant: Option<&str>) -> String {
        [Some(self.name), mode, variant]
            .into_iter()
            .flatten()
            .collect::<Vec<_>>()
            .join("/")
    }

    /// The unit of parameter `name` in this experiment ([`PARAMS`]', or the experiment's
    /// [`UNIT_EXCEPTIONS`] entry); `""` for a name that is no parameter.
    pub fn unit(&self, name: &str) -> &'static str {
        UNIT_EXCEPTIONS
            .iter()
            .find(|(e, n, _)| *e == self.name && *n == name)
            .map(|(_, _, u)| *u)
            .or_else(|| param_info(name).map(|p| p.unit))
            .unwrap_or("")
    }

    /// Every parameter any panel of this experiment takes, sorted.
    pub fn param_names(&self) -> Vec<&'static str> {
        let mut v: Vec<&'static str> = self
            .defaults
            .iter()
            .flat_map(|s| s.values.iter().map(|(n, _)| *n))
            .collect();
        v.sort_unstable();
        v.dedup();
        v
    }

    /// The mode and variant, defaulted to the first of each and checked.
    pub fn check(
        &self,
        mode: Option<&str>,
        variant: Option<&str>,
    ) -> Result<(Option<&'static str>, Option<&'static str>), ExperimentError> {
        let pick = |given: Option<&str>,
                    choices: &'static [&'static str],
                    what: &str|
         -> Result<Option<&'static str>, ExperimentError> {
            match (given, choices.first()) {
                (None, first) => Ok(first.copied()),
                (Some(g), Some(_)) => choices
                    .iter()
                    .find(|c| **c == g)
                    .map(|c| Some(*c))
                    .ok_or_else(|| ExperimentError::Panel {
                        experiment: self.name,
                        message: format!("{what} {g:?} is not one of {}", choices.join(", ")),
                    }),
                (Some(g), None) => Err(ExperimentError::Panel {
                    experiment: self.name,
                    message: format!("has no {what}s (got {g:?})"),
                }),
            }
        };
        Ok((
            pick(mode, self.modes, "mode")?,
            pick(variant, self.variants, "variant")?,
        ))
    }

    /// The parameters of one panel: the paper's defaults with `overrides` applied. An
    /// override must name a parameter of the panel and be of its kind (a number for a
    /// number, finite; a flag for a flag).
    pub fn params(
        &self,
        mode: Option<&str>,
        variant: Option<&str>,
        overrides: &[(&str, Value)],
    ) -> Result<Params, ExperimentError> {
        let (mode, variant) = self.check(mode, variant)?;
        let both = match (mode, variant) {
            (Some(m), Some(v)) => Some(format!("{m}/{v}")),
            _ => None,
        };
        let mut out = Params::default();
        for key in [Some("*"), mode, variant, both.as_deref()]
            .into_iter()
            .flatten()
        {
            for scope in self.defaults.iter().filter(|s| s.key == key) {
                for (n, v) in scope.values {
                    out.set(n, *v);
                }
            }
        }
        for (name, v) in overrides {
            let Some(&(key, d)) = out.values.iter().find(|(n, _)| n == name) else {
                return Err(ExperimentError::UnknownParameter {
                    experiment: self.name,
                    name: (*name).to_string(),
                    allowed: names(
                        out.values
                            .iter()
                            .map(|(n, _)| *n)
                            .collect::<Vec<_>>()
                            .iter()
                            .copied(),
                    ),
                });
            };
            if core::mem::discriminant(&d) != core::mem::discriminant(v) {
                return Err(ExperimentError::WrongType {
                    experiment: self.name,
                    name: key,
                    expected: d.kind(),
                    unit: self.unit(key),
                    got: *v,
                });
            }
            if let Value::Number(x) = v {
                if !x.is_finite() {
                    return Err(ExperimentError::NotFinite {
                        experiment: self.name,
                        name: key,
                        value: *x,
                    });
                }
            }
            out.set(key, *v);
        }
        Ok(out)
    }

    /// The scenario of `params` in its JSON form (what [`ScenarioSpec::from_json`] reads;
    /// non-finite numbers as the strings `"inf"`, `"-inf"`).
    pub fn spec_json(
        &self,
        params: &Params,
        config: &ActuatorConfig,
        map: Option<&TorqueMap>,
    ) -> Result<Json, ExperimentError> {
        (self.build)(params, &Context { config, map })
    }

    /// The scenario of `params` as a [`ScenarioSpec`].
    pub fn spec(
        &self,
        params: &Params,
        config: &ActuatorConfig,
        map: Option<&TorqueMap>,
    ) -> Result<ScenarioSpec, ExperimentError> {
        let text = self.spec_json(params, config, map)?.to_string();
        ScenarioSpec::from_json(&text).map_err(ExperimentError::Spec)
    }
}

impl Panel {
    /// The experiment this panel belongs to.
    pub fn experiment(&self) -> &'static Experiment {
        // Every panel names an experiment of the table (tested).
        EXPERIMENTS
            .iter()
            .find(|e| e.name == self.experiment)
            .unwrap_or(&EXPERIMENTS[0])
    }

    /// The paper's parameters of this panel.
    pub fn params(&self) -> Result<Params, ExperimentError> {
        self.experiment().params(self.mode, self.variant, &[])
    }

    /// The panel's scenario with the paper's parameters.
    pub fn spec(
        &self,
        config: &ActuatorConfig,
        map: Option<&TorqueMap>,
    ) -> Result<ScenarioSpec, ExperimentError> {
        self.experiment().spec(&self.params()?, config, map)
    }
}

/// A number in a spec's JSON form (`"inf"` where JSON has no literal).
fn n(x: f64) -> Json {
    if x.is_finite() {
        json!(x)
    } else if x.is_nan() {
        json!("nan")
    } else if x > 0.0 {
        json!("inf")
    } else {
        json!("-inf")
    }
}

fn constant(v: f64) -> Json {
    json!({"kind": "constant", "value": n(v)})
}

fn step(time: f64, after: f64) -> Json {
    json!({"kind": "step", "time": n(time), "before": 0.0, "after": n(after)})
}

fn wall(p: &Params) -> Result<Json, ExperimentError> {
    Ok(json!({
        "angle": 0.0,
        "stiffness": n(p.num("wall_stiffness")?),
        "damping": n(p.num("wall_damping")?),
        "side": "above",
    }))
}

fn object(pairs: Vec<(&str, Json)>) -> Json {
    let mut m = Map::new();
    for (k, v) in pairs {
        m.insert(k.into(), v);
    }
    Json::Object(m)
}

/// Figs. 9 and 10: a held reference and stiffness with a load step on the link.
fn load_step(mode: &str, p: &Params) -> Result<Json, ExperimentError> {
    Ok(object(vec![
        ("mode", json!(mode)),
        ("duration", n(p.num("duration")?)),
        ("reference", constant(p.num("reference")?)),
        ("stiffness", constant(p.num("stiffness")?)),
        ("load", step(p.num("load_time")?, p.num("load")?)),
    ]))
}

/// Fig. 11: `K (1 - cos(2 pi f (t - start)))` on the link.
fn fig11(p: &Params, _: &Context<'_>) -> Result<Json, ExperimentError> {
    Ok(object(vec![
        ("mode", json!("link_position")),
        ("duration", n(p.num("duration")?)),
        (
            "reference",
            json!({"kind": "one_minus_cos", "amplitude": n(p.num("amplitude")?),
                   "frequency": n(p.num("frequency")?), "start": n(p.num("start")?)}),
        ),
        ("stiffness", constant(p.num("stiffness")?)),
    ]))
}

/// Fig. 12: a deflection step (regulation) or a sine about it with `amplitude` times its
/// size (tracking), against the wall.
fn fig12(p: &Params, _: &Context<'_>) -> Result<Json, ExperimentError> {
    let dq = p.num("deflection")?;
    let start = p.num("start")?;
    let reference = if p.flag("tracking")? {
        json!({"kind": "sine", "amplitude": n(p.num("amplitude")? * dq),
               "frequency": n(p.num("frequency")?), "offset": n(dq), "start": n(start)})
    } else {
        step(start, dq)
    };
    Ok(object(vec![
        ("mode", json!("deflection")),
        ("duration", n(p.num("duration")?)),
        ("reference", reference),
        ("stiffness", constant(p.num("stiffness")?)),
        ("wall", wall(p)?),
    ]))
}

/// Fig. 13: the rollers from the soft end to the stiff end and back, one `(1 - cos)` cycle,
/// with the gear held (the link at equilibrium).
fn fig13(p: &Params, cx: &Context<'_>) -> Result<Json, ExperimentError> {
    let r = &cx.config.rollers;
    let (x_soft, x_stiff) = (r.max - ROLLER_INSET, r.min + ROLLER_INSET);
    let f = p.num("frequency")?;
    let start = p.num("start")?;
    Ok(object(vec![
        ("mode", json!("gear_position")),
        ("duration", n(p.num("hold")? + 1.0 / f + start)),
        ("motor2_mode", json!("roller")),
        (
            "stiffness",
            json!({"kind": "one_minus_cos", "amplitude": n(0.5 * (x_stiff - x_soft)),
                   "frequency": n(f), "offset": n(x_soft), "start": n(start), "cycles": 1.0}),
        ),
    ]))
}

/// Fig. 14: a ramp to the deflection that gives `torque` against the wall, then a sine
/// modulation of the stiffness reference of `modulation` times the stiffness peak to peak.
///
/// Equal output torque in both modes (the paper's comparison): the deflection loop settles
/// where the spring torque balances its P term, `tau_s(dq) = Kp (dq_ref - dq)`, so the
/// reference is the deflection of the wanted torque plus `torque / Kp` (the integral term,
/// Ki = 15, would take `(Kp + k) / Ki` ~ 200 s to remove that offset).
fn fig14(p: &Params, cx: &Context<'_>) -> Result<Json, ExperimentError> {
    let k = p.num("stiffness")?;
    let tau = p.num("torque")?;
    let map = cx.map.ok_or(ExperimentError::NeedsMap {
        experiment: "fig14",
    })?;
    let dq = -(deflection_for_torque(cx.config, map, k, tau)? + tau / EQ14_KP);
    Ok(object(vec![
        ("mode", json!("deflection")),
        ("duration", n(p.num("duration")?)),
        (
            "reference",
            json!({"kind": "ramp", "start": 0.0, "end": n(p.num("ramp")?), "from": 0.0, "to": n(dq)}),
        ),
        (
            "stiffness",
            json!({"kind": "sine", "amplitude": n(0.5 * p.num("modulation")? * k),
                   "frequency": n(p.num("frequency")?), "offset": n(p.num("stiffness_mean")?),
                   "start": n(p.num("start")?)}),
        ),
        ("wall", wall(p)?),
    ]))
}

/// The deflection (rad, >= 0) at which the map's spring torque is `torque` (Nm) with the
/// rollers where the stiffness loop puts them for the zero-deflection stiffness `stiffness`
/// (Nm/rad): bisection on the monotone torque over the map's deflection range, to 2^-60 of
/// it (60 evaluations).
pub fn deflection_for_torque(
    config: &ActuatorConfig,
    map: &TorqueMap,
    stiffness: f64,
    torque: f64,
) -> Result<f64, ExperimentError> {
    if !(stiffness > 0.0 && stiffness.is_finite()) {
        return Err(ExperimentError::OutOfRange {
            name: "stiffness (Nm/rad)",
            value: stiffness,
            min: f64::MIN_POSITIVE,
            max: f64::MAX,
        });
    }
    let ctl = ActuatorController::new(
        config,
        &ControllerConfig::paper(config, Mode::Deflection),
        1e-3,
    )
    .map_err(|e| ExperimentError::Setup(e.to_string()))?;
    let x = ctl
        .roller_for_stiffness(Sample {
            value: stiffness,
            rate: 0.0,
        })
        .value;
    let view = map.view();
    let q_max = map.grid().q_max;
    let max = view.lookup(x, q_max).torque;
    if !(0.0..=max).contains(&torque) {
        return Err(ExperimentError::TorqueOutOfReach {
            torque,
            stiffness,
            max,
        });
    }
    let (mut lo, mut hi) = (0.0, q_max);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if view.lookup(x, mid).torque < torque {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok(lo)
}

#[cfg(test)]
mod tests {
    use super::*;

    const N: fn(f64) -> Value = Value::Number;

    #[test]
    fn every_panel_names_an_experiment_mode_and_variant_of_the_table() {
        for p in PANELS {
            let e = experiment(p.experiment).unwrap();
            assert_eq!(e.check(p.mode, p.variant).unwrap(), (p.mode, p.variant));
            assert!(e.panels().contains(&(p.mode, p.variant)), "{}", p.name);
        }
        // Every panel of Figs. 9-14 has a flat name, and only those.
        let shown: usize = EXPERIMENTS
            .iter()
            .filter(|e| e.name != "fig15")
            .map(|e| e.panels().len())
            .sum();
        assert_eq!(shown, PANELS.len());
    }

    #[test]
    fn every_parameter_has_a_unit_and_every_default_is_finite() {
        for e in EXPERIMENTS {
            for s in e.defaults {
                let ok = s.key == "*"
                    || e.modes.contains(&s.key)
                    || e.variants.contains(&s.key)
                    || s.key
                        .split_once('/')
                        .is_some_and(|(m, v)| e.modes.contains(&m) && e.variants.contains(&v));
                assert!(ok, "{}: scope {:?}", e.name, s.key);
                for (name, v) in s.values {
                    assert!(param_info(name).is_some(), "{}: {name} has no unit", e.name);
                    if let Value::Number(x) = v {
                        assert!(x.is_finite(), "{}: {name}", e.name);
                    }
                }
            }
        }
    }

    /// Each unit exception names a parameter its experiment takes, and is true: Fig. 12's
    /// `amplitude` scales the deflection (doubling the deflection doubles the sine's amplitude
    /// in rad), while Fig. 11's is an angle itself.
    #[test]
    fn unit_exceptions_are_parameters_of_their_experiment_and_true() {
        for (name, param, unit) in UNIT_EXCEPTIONS {
            let e = experiment(name).unwrap();
            assert!(e.param_names().contains(param), "{name}: {param}");
            assert_eq!(e.unit(param), *unit);
            assert_ne!(
                param_info(param).unwrap().unit,
                *unit,
                "{name}: {param} is no exception"
            );
        }
        assert_eq!(experiment("fig11").unwrap().unit("amplitude"), "rad");
        assert_eq!(experiment("fig11").unwrap().unit("colour"), "");
        let e = experiment("fig12").unwrap();
        let cfg = ActuatorConfig::paper_prototype();
        let sine = |dq: f64| {
            let p = e
                .params(None, Some("tracking"), &[("deflection", Value::Number(dq))])
                .unwrap();
            let spec = e.spec_json(&p, &cfg, None).unwrap();
            spec["reference"]["amplitude"].as_f64().unwrap()
        };
        let a = e
            .params(None, Some("tracking"), &[])
            .unwrap()
            .num("amplitude")
            .unwrap();
        assert_eq!(sine(0.1), a * 0.1);
        assert_eq!(sine(0.2), a * 0.2);
    }

    #[test]
    fn overrides_replace_defaults_and_bad_ones_are_named() {
        let e = experiment("fig11").unwrap();
        let p = e
            .params(Some("stiff"), Some("fast"), &[("frequency", N(2.0))])
            .unwrap();
        assert_eq!(p.get("frequency"), Some(N(2.0)));
        assert_eq!(p.get("stiffness"), Some(N(STIFF)));
        assert_eq!(p.get("amplitude"), Some(N(FRAC_PI_2)));
        let err = e.params(None, None, &[("frequencyy", N(2.0))]).unwrap_err();
        assert!(
            err.to_string().contains("unknown parameter \"frequencyy\""),
            "{err}"
        );
        assert!(err.to_string().contains("frequency"), "{err}");
        let err = e
            .params(None, None, &[("frequency", Value::Flag(true))])
            .unwrap_err();
        assert_eq!(
            err.to_string(),
            "fig11: parameter \"frequency\" expects a number (Hz), got true"
        );
        let err = e
            .params(None, None, &[("duration", N(f64::NAN))])
            .unwrap_err();
        assert!(err.to_string().contains("not a finite number"), "{err}");
        let err = e.params(Some("medium"), None, &[]).unwrap_err();
        assert_eq!(
            err.to_string(),
            "fig11: mode \"medium\" is not one of soft, stiff"
        );
        let err = experiment("fig13")
            .unwrap()
            .params(Some("soft"), None, &[])
            .unwrap_err();
        assert_eq!(err.to_string(), "fig13: has no modes (got \"soft\")");
    }

    #[test]
    fn flat_names_resolve_to_their_panel_and_refuse_another() {
        let (e, m, v) = resolve("fig11_soft_fast", None, None).unwrap();
        assert_eq!((e.name, m, v), ("fig11", Some("soft"), Some("fast")));
        assert!(resolve("fig11_soft_fast", Some("stiff"), None).is_err());
        let (e, m, v) = resolve("fig12", None, Some("tracking")).unwrap();
        assert_eq!((e.name, m, v), ("fig12", Some("soft"), Some("tracking")));
        let err = resolve("fig99", None, None).unwrap_err().to_string();
        assert!(
            err.starts_with("unknown experiment \"fig99\"; one of fig9, "),
            "{err}"
        );
    }

    #[test]
    fn every_panel_builds_a_valid_scenario() {
        let cfg = ActuatorConfig::paper_prototype();
        let map = TorqueMap::build(
            &cfg,
            crate::map::BuildOptions {
                nx: 16,
                nq: 16,
                q_max: None,
            },
        )
        .unwrap();
        for e in EXPERIMENTS {
            for (m, v) in e.panels() {
                let p = e.params(m, v, &[]).unwrap();
                let spec = e.spec(&p, &cfg, Some(&map)).unwrap();
                assert_eq!(spec.duration, p.num("duration").unwrap_or(spec.duration));
                spec.scenario(&cfg).unwrap();
                // needs_map says exactly which experiments need the map.
                assert_eq!(e.spec(&p, &cfg, None).is_err(), e.needs_map, "{}", e.name);
            }
        }
        let err = panel("fig14_soft").unwrap().spec(&cfg, None).unwrap_err();
        assert!(matches!(err, ExperimentError::NeedsMap { .. }));
    }

    #[test]
    fn the_deflection_for_a_torque_inverts_the_map() {
        let cfg = ActuatorConfig::paper_prototype();
        let map = TorqueMap::build(
            &cfg,
            crate::map::BuildOptions {
                nx: 32,
                nq: 32,
                q_max: None,
            },
        )
        .unwrap();
        for k in [SOFT, 100.0, STIFF] {
            let q = deflection_for_torque(&cfg, &map, k, 5.0).unwrap();
            // Near the linear estimate (the spring softens with deflection: a larger q).
            assert!((q / (5.0 / k) - 1.0).abs() < 0.1, "k {k}: {q}");
            // The roller where the stiffness loop puts it (the inverse model, clamped to the
            // travel less its margin: 21 Nm/rad is 6 um beyond it).
            let ctl = ActuatorController::new(
                &cfg,
                &ControllerConfig::paper(&cfg, Mode::Deflection),
                1e-3,
            )
            .unwrap();
            let x = ctl
                .roller_for_stiffness(Sample {
                    value: k,
                    rate: 0.0,
                })
                .value;
            let t = map.view().lookup(x, q).torque;
            assert!((t - 5.0).abs() < 1e-3, "k {k}: x {x} torque {t}");
        }
        let err = deflection_for_torque(&cfg, &map, SOFT, 1e6).unwrap_err();
        assert!(
            err.to_string()
                .starts_with("torque = 1000000 Nm is outside the allowed range [0, "),
            "{err}"
        );
    }
}
