//! Scenarios as owned, deserializable plain data (feature `std`): what the Python surface (or
//! a file, or another process) sends, turned into a borrowed [`Scenario`] by
//! [`ScenarioSpec::scenario`].
//!
//! Only `mode` and `duration` are required. Every omitted field takes the value of
//! [`Scenario::new`]: the paper's gains for the mode (Eqs. 12-14, see
//! [`ControllerConfig::paper`](crate::control::ControllerConfig::paper)), 1 ms control with 10
//! RK4 substeps, the default plant and sensor options, zero reference, the stiffest setting,
//! no load, no wall, the torque-map spring. Unknown fields are rejected.
//!
//! Names are `snake_case` (`"gear_position"`, `"one_minus_cos"`). A profile is tagged by
//! `kind`: `{"kind": "step", "time": 2.0, "after": 5.0}`. JSON has no literal for infinity
//! or NaN, so every number may also be given as the string `"inf"`, `"-inf"` or `"nan"`;
//! values are then checked by the same validation as the Rust API, whose errors name the
//! field (`scenario.reference`, `pid.kp`, `wall.stiffness`, ...).
//!
//! ```
//! # use vssea_core::{sim::spec::ScenarioSpec, ActuatorConfig};
//! let text = r#"{"mode": "gear_position", "duration": 4.5, "spring": "sdm",
//!                "reference": {"kind": "constant", "value": 1.5707963267948966},
//!                "load": {"kind": "step", "time": 2.0, "after": 5.0}}"#;
//! let spec = ScenarioSpec::from_json(text).unwrap();
//! let cfg = ActuatorConfig::paper_prototype();
//! let rec = vssea_core::sim::run(&cfg, None, &spec.scenario(&cfg).unwrap()).unwrap();
//! assert_eq!(rec.ticks, 4500);
//! ```

use crate::config::ActuatorConfig;
use crate::control::profile::Profile;
use crate::control::{Derivative, Mode, Motor2Mode, PidConfig, PidGains};
use crate::fault::{Faults, SetupError};
use crate::plant::dynamics::{CurrentLimit, MotorModel, SpringModel, Wall, WallSide};
use crate::sim::{Channel, Initial, Metric, Scenario, Statistic, CHANNELS};
use core::fmt;
use serde::de::{self, Deserializer, Visitor};
use serde::Deserialize;
use std::vec::Vec;

/// The longest recording a spec may ask for, ticks: one hour at the default 1 ms (1.6 GB of
/// channels). The bindings allocate the recording before the loop runs; this bounds it.
pub const MAX_TICKS: usize = 3_600_000;

pub use crate::fault::FAULT_NAMES;

/// The names of the faults in `faults`, in bit order.
pub fn fault_names(faults: Faults) -> impl Iterator<Item = &'static str> {
    FAULT_NAMES
        .iter()
        .filter(move |(_, f)| faults.contains(*f))
        .map(|(n, _)| *n)
}

/// One experiment as owned data. See the module docs for the defaults and the JSON form.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioSpec {
    /// What motor 1 regulates.
    pub mode: ModeSpec,
    /// Duration, s; the recording has `round(duration / dt)` rows.
    #[serde(deserialize_with = "num")]
    pub duration: f64,
    /// Control period, s (default 1e-3).
    #[serde(default, deserialize_with = "opt_num")]
    pub dt: Option<f64>,
    /// RK4 plant steps per control period (default 10).
    #[serde(default)]
    pub substeps: Option<u32>,
    /// Motor-1 PID gains, referred to the gear output: `kp` Nm/rad, `ki` Nm/(rad s), `kd`
    /// Nm s/rad (default: the paper's for the mode).
    #[serde(default)]
    pub gains: Option<GainsSpec>,
    /// Motor-1 PID output saturation, Nm at the gear output (default `N kt1 I_peak`).
    #[serde(default, deserialize_with = "opt_num")]
    pub output_limit: Option<f64>,
    /// Motor-1 PID integral clamp, Nm (default the output limit).
    #[serde(default, deserialize_with = "opt_num")]
    pub integral_limit: Option<f64>,
    /// Motor-1 PID derivative source (default `"on_error"`).
    #[serde(default)]
    pub derivative: Option<DerivativeSpec>,
    /// What motor 2 regulates (default `"stiffness"`).
    #[serde(default)]
    pub motor2_mode: Option<Motor2ModeSpec>,
    /// Motor-2 PID gains on the motor-2 angle: `kp` Nm/rad, `ki` Nm/(rad s), `kd` Nm s/rad
    /// (default [`ROLLER_GAINS`](crate::control::ROLLER_GAINS)).
    #[serde(default)]
    pub motor2_gains: Option<GainsSpec>,
    /// Motor-2 PID output saturation, Nm (default `kt2 I_peak`).
    #[serde(default, deserialize_with = "opt_num")]
    pub motor2_output_limit: Option<f64>,
    /// Motor-2 PID integral clamp, Nm (default the output limit).
    #[serde(default, deserialize_with = "opt_num")]
    pub motor2_integral_limit: Option<f64>,
    /// Motor-2 PID derivative source (default `"on_error"`).
    #[serde(default)]
    pub motor2_derivative: Option<DerivativeSpec>,
    /// Motor-1 reference: rad (positions, deflection in the paper's sign), Nm at the gear
    /// output (torque mode) or A (current mode). Default 0.
    #[serde(default)]
    pub reference: Option<ProfileSpec>,
    /// Motor-2 reference: zero-deflection stiffness, Nm/rad (`"stiffness"` mode), roller
    /// position `x_r`, m (`"roller"` mode), or current, A (`"current"` mode). Default: the
    /// stiffest setting.
    #[serde(default)]
    pub stiffness: Option<ProfileSpec>,
    /// External load torque `tau_l` on the link (Eq. 1; a positive load deflects the link
    /// negatively), Nm. Default 0.
    #[serde(default)]
    pub load: Option<ProfileSpec>,
    /// Eq. 1's disturbance `tau_m1^dis` on motor 1, Nm at the motor shaft (enters as
    /// `-tau_m1^dis`). Default 0.
    #[serde(default)]
    pub motor1_disturbance: Option<ProfileSpec>,
    /// Eq. 1's disturbance `tau_m2^dis` on motor 2, Nm (enters as `-tau_m2^dis`). Default 0.
    #[serde(default)]
    pub motor2_disturbance: Option<ProfileSpec>,
    /// Force-control environment (default none).
    #[serde(default)]
    pub wall: Option<WallSpec>,
    /// Initial condition, at rest (default: gear and link at 0, rollers where the motor-2
    /// reference at `t = 0` puts them).
    #[serde(default)]
    pub initial: Option<InitialSpec>,
    /// Spring model (default `"map"`, which needs a torque map built from the configuration).
    #[serde(default)]
    pub spring: Option<SpringSpec>,
    /// Sensor options.
    #[serde(default)]
    pub sensors: Option<SensorSpec>,
    /// Plant model options.
    #[serde(default)]
    pub plant: Option<PlantSpec>,
}

/// Motor-1 mode ([`Mode`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModeSpec {
    /// Zero current.
    Off,
    /// Open loop: the reference is `tau_m`, Nm at the gear output.
    Torque,
    /// Open loop: the reference is motor 1's current set-point, A.
    Current,
    /// Eq. 12, gear angle (rad).
    GearPosition,
    /// Eq. 13, link angle (rad).
    LinkPosition,
    /// Eq. 14, deflection `q_l - q_g` (rad, the paper's sign).
    Deflection,
}

/// Motor-2 mode ([`Motor2Mode`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Motor2ModeSpec {
    /// Zero current.
    Off,
    /// The reference is the zero-deflection stiffness, Nm/rad.
    Stiffness,
    /// The reference is the roller position `x_r`, m.
    Roller,
    /// The reference is the local stiffness at the measured deflection, Nm/rad.
    StiffnessAtDeflection,
    /// Open loop: the reference is motor 2's current set-point, A.
    Current,
}

/// Derivative source of a PID ([`Derivative`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DerivativeSpec {
    /// `Kd (r_dot - y_dot)`, as Eqs. 12-14.
    OnError,
    /// `-Kd y_dot`.
    OnMeasurement,
}

/// PID gains, in the loop's units (see the field that holds them).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GainsSpec {
    /// Proportional gain.
    #[serde(deserialize_with = "num")]
    pub kp: f64,
    /// Integral gain.
    #[serde(deserialize_with = "num")]
    pub ki: f64,
    /// Derivative gain.
    #[serde(deserialize_with = "num")]
    pub kd: f64,
}

/// A time profile ([`Profile`]), tagged by `kind`. Values are in the units of the quantity
/// driven (rad, Nm, Nm/rad, m); times in s, frequencies in Hz, phases in rad.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ProfileSpec {
    /// `value` at all times.
    Constant {
        /// The value.
        #[serde(deserialize_with = "num")]
        value: f64,
    },
    /// `before` for `t < time`, `after` from `time` on.
    Step {
        /// Switching time, s.
        #[serde(deserialize_with = "num")]
        time: f64,
        /// Value before the step (default 0).
        #[serde(default, deserialize_with = "num")]
        before: f64,
        /// Value from the step on.
        #[serde(deserialize_with = "num")]
        after: f64,
    },
    /// `from` until `start`, linear to `to` at `end`, then `to`.
    Ramp {
        /// Start of the ramp, s.
        #[serde(deserialize_with = "num")]
        start: f64,
        /// End of the ramp, s (> `start`).
        #[serde(deserialize_with = "num")]
        end: f64,
        /// Value before the ramp (default 0).
        #[serde(default, deserialize_with = "num")]
        from: f64,
        /// Value after the ramp.
        #[serde(deserialize_with = "num")]
        to: f64,
    },
    /// `offset + amplitude sin(2 pi frequency (t - start) + phase)` from `start` on, for
    /// `cycles` periods; `offset` before.
    Sine {
        /// Mean value (default 0).
        #[serde(default, deserialize_with = "num")]
        offset: f64,
        /// Amplitude.
        #[serde(deserialize_with = "num")]
        amplitude: f64,
        /// Frequency, Hz.
        #[serde(deserialize_with = "num")]
        frequency: f64,
        /// Phase at `start`, rad (default 0).
        #[serde(default, deserialize_with = "num")]
        phase: f64,
        /// Start time, s (default 0).
        #[serde(default, deserialize_with = "num")]
        start: f64,
        /// Number of periods (default `"inf"`: forever).
        #[serde(default = "infinity", deserialize_with = "num")]
        cycles: f64,
    },
    /// The paper's Fig. 11 trajectory `offset + amplitude (1 - cos(2 pi frequency (t -
    /// start)))` from `start` on, for `cycles` periods; `offset` before.
    OneMinusCos {
        /// Value before the start (default 0).
        #[serde(default, deserialize_with = "num")]
        offset: f64,
        /// Amplitude `K` (half the peak-to-peak swing).
        #[serde(deserialize_with = "num")]
        amplitude: f64,
        /// Frequency, Hz.
        #[serde(deserialize_with = "num")]
        frequency: f64,
        /// Start time, s (default 0).
        #[serde(default, deserialize_with = "num")]
        start: f64,
        /// Number of periods (default `"inf"`: forever).
        #[serde(default = "infinity", deserialize_with = "num")]
        cycles: f64,
    },
    /// One value per control tick (value `k` at `t = k dt`), the last held after the end.
    Samples {
        /// The samples.
        #[serde(deserialize_with = "nums")]
        values: Vec<f64>,
    },
}

impl ProfileSpec {
    /// The profile, borrowing the samples.
    pub fn profile(&self) -> Profile<'_> {
        match *self {
            ProfileSpec::Constant { value } => Profile::Constant(value),
            ProfileSpec::Step {
                time,
                before,
                after,
            } => Profile::Step {
                time,
                before,
                after,
            },
            ProfileSpec::Ramp {
                start,
                end,
                from,
                to,
            } => Profile::Ramp {
                start,
                end,
                from,
                to,
            },
            ProfileSpec::Sine {
                offset,
                amplitude,
                frequency,
                phase,
                start,
                cycles,
            } => Profile::Sine {
                offset,
                amplitude,
                frequency,
                phase,
                start,
                cycles,
            },
            ProfileSpec::OneMinusCos {
                offset,
                amplitude,
                frequency,
                start,
                cycles,
            } => Profile::OneMinusCos {
                offset,
                amplitude,
                frequency,
                start,
                cycles,
            },
            ProfileSpec::Samples { ref values } => Profile::Samples(values),
        }
    }
}

/// Which side of a wall the link is on ([`WallSide`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WallSideSpec {
    /// The wall blocks `q_l > angle`.
    #[default]
    Above,
    /// The wall blocks `q_l < angle`.
    Below,
}

/// A spring-damper wall acting on the link only in contact ([`Wall`]).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WallSpec {
    /// Contact angle of the link, rad.
    #[serde(deserialize_with = "num")]
    pub angle: f64,
    /// Contact stiffness, Nm/rad.
    #[serde(deserialize_with = "num")]
    pub stiffness: f64,
    /// Contact damping, Nm s/rad.
    #[serde(deserialize_with = "num")]
    pub damping: f64,
    /// Which side is blocked (default `"above"`).
    #[serde(default)]
    pub side: WallSideSpec,
}

/// Initial condition, at rest ([`Initial`]).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialSpec {
    /// Gear angle `q_g`, rad (default 0).
    #[serde(default, deserialize_with = "num")]
    pub gear: f64,
    /// Link angle `q_l`, rad (default 0).
    #[serde(default, deserialize_with = "num")]
    pub link: f64,
    /// Roller position `x_r`, m from the clamp (default: where the motor-2 reference at
    /// `t = 0` puts it; the soft end when motor 2 is off).
    #[serde(default, deserialize_with = "opt_num")]
    pub roller: Option<f64>,
}

/// Spring model ([`SpringModel`]): `"map"`, `"sdm"`, `"sdm_eq11"` or `{"linear": k}`.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SpringSpec {
    /// The torque map of the large deflection model.
    Map,
    /// Eq. 8 with the conservative axial force ([`SpringModel::SmallDeflection`]).
    Sdm,
    /// Eq. 8 with Eq. 11's axial force ([`SpringModel::SmallDeflectionEq11`]).
    SdmEq11,
    /// A linear torsion spring, Nm/rad, with no axial force.
    Linear(#[serde(deserialize_with = "num")] f64),
}

/// Sensor options ([`SensorOptions`](crate::plant::sensors::SensorOptions)); omitted fields keep
/// their defaults.
#[derive(Clone, Copy, Debug, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorSpec {
    /// Cut-off of the velocity low-pass, Hz (default 50; `"inf"`: raw backward difference).
    #[serde(default, deserialize_with = "opt_num")]
    pub velocity_cutoff: Option<f64>,
    /// Standard deviation of the angle jitter before quantization, encoder counts (default 0).
    #[serde(default, deserialize_with = "opt_num")]
    pub angle_noise: Option<f64>,
    /// Standard deviation of the current measurement noise, A (default 0).
    #[serde(default, deserialize_with = "opt_num")]
    pub current_noise: Option<f64>,
    /// Seed of the noise generator (default 0).
    #[serde(default)]
    pub seed: Option<u64>,
}

/// Driver current limit model ([`CurrentLimit`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CurrentLimitSpec {
    /// No limit (analysis only).
    None,
    /// Clamp to the peak current.
    Peak,
    /// Peak, then continuous once the I^2t estimate exceeds it (the default).
    PeakThenContinuous,
}

/// Driver and motor model ([`MotorModel`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MotorModelSpec {
    /// An ideal current source.
    CurrentSource,
    /// The motor as an electrical machine behind its driver (the default).
    Electrical,
}

/// Plant model options ([`PlantOptions`](crate::plant::dynamics::PlantOptions)); omitted fields keep
/// their defaults.
#[derive(Clone, Copy, Debug, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantSpec {
    /// Regularisation speed of the Coulomb-like terms on the motor shafts, rad/s at the motor
    /// (default 1).
    #[serde(default, deserialize_with = "opt_num")]
    pub friction_speed: Option<f64>,
    /// Regularisation speed of the link's and the relative friction, rad/s (default 0.1).
    #[serde(default, deserialize_with = "opt_num")]
    pub link_friction_speed: Option<f64>,
    /// Width of the transmitted torque's smoothed magnitude in the gear's loss, Nm (default 1).
    #[serde(default, deserialize_with = "opt_num")]
    pub gear_load_smoothing: Option<f64>,
    /// Driver and motor model (default `"electrical"`).
    #[serde(default)]
    pub motor_model: Option<MotorModelSpec>,
    /// Deflection hard-stop stiffness, Nm/rad (default 2e4).
    #[serde(default, deserialize_with = "opt_num")]
    pub deflection_stop_stiffness: Option<f64>,
    /// Deflection hard-stop damping, Nm s/rad (default 250).
    #[serde(default, deserialize_with = "opt_num")]
    pub deflection_stop_damping: Option<f64>,
    /// Roller end-stop stiffness, N/m (default 1e8).
    #[serde(default, deserialize_with = "opt_num")]
    pub roller_stop_stiffness: Option<f64>,
    /// Roller end-stop damping, N s/m (default 2e5).
    #[serde(default, deserialize_with = "opt_num")]
    pub roller_stop_damping: Option<f64>,
    /// Driver current limit model (default `"peak_then_continuous"`).
    #[serde(default)]
    pub current_limit: Option<CurrentLimitSpec>,
    /// Time constant of the drivers' I^2t estimate, s (default 170).
    #[serde(default, deserialize_with = "opt_num")]
    pub thermal_time_constant: Option<f64>,
    /// Whether the drivers fade the current beyond the motors' maximum speed (default false).
    #[serde(default)]
    pub speed_limit: Option<bool>,
}

impl From<ModeSpec> for Mode {
    fn from(m: ModeSpec) -> Mode {
        match m {
            ModeSpec::Off => Mode::Off,
            ModeSpec::Torque => Mode::Torque,
            ModeSpec::Current => Mode::Current,
            ModeSpec::GearPosition => Mode::GearPosition,
            ModeSpec::LinkPosition => Mode::LinkPosition,
            ModeSpec::Deflection => Mode::Deflection,
        }
    }
}

impl From<Motor2ModeSpec> for Motor2Mode {
    fn from(m: Motor2ModeSpec) -> Motor2Mode {
        match m {
            Motor2ModeSpec::Off => Motor2Mode::Off,
            Motor2ModeSpec::Stiffness => Motor2Mode::Stiffness,
            Motor2ModeSpec::Roller => Motor2Mode::Roller,
            Motor2ModeSpec::StiffnessAtDeflection => Motor2Mode::StiffnessAtDeflection,
            Motor2ModeSpec::Current => Motor2Mode::Current,
        }
    }
}

impl From<DerivativeSpec> for Derivative {
    fn from(d: DerivativeSpec) -> Derivative {
        match d {
            DerivativeSpec::OnError => Derivative::OnError,
            DerivativeSpec::OnMeasurement => Derivative::OnMeasurement,
        }
    }
}

impl From<GainsSpec> for PidGains {
    fn from(g: GainsSpec) -> PidGains {
        PidGains {
            kp: g.kp,
            ki: g.ki,
            kd: g.kd,
        }
    }
}

impl From<WallSpec> for Wall {
    fn from(w: WallSpec) -> Wall {
        Wall {
            angle: w.angle,
            stiffness: w.stiffness,
            damping: w.damping,
            side: match w.side {
                WallSideSpec::Above => WallSide::Above,
                WallSideSpec::Below => WallSide::Below,
            },
        }
    }
}

impl From<SpringSpec> for SpringModel {
    fn from(s: SpringSpec) -> SpringModel {
        match s {
            SpringSpec::Map => SpringModel::Map,
            SpringSpec::Sdm => SpringModel::SmallDeflection,
            SpringSpec::SdmEq11 => SpringModel::SmallDeflectionEq11,
            SpringSpec::Linear(stiffness) => SpringModel::Linear { stiffness },
        }
    }
}

impl From<MotorModelSpec> for MotorModel {
    fn from(m: MotorModelSpec) -> MotorModel {
        match m {
            MotorModelSpec::CurrentSource => MotorModel::CurrentSource,
            MotorModelSpec::Electrical => MotorModel::Electrical,
        }
    }
}

impl From<CurrentLimitSpec> for CurrentLimit {
    fn from(c: CurrentLimitSpec) -> CurrentLimit {
        match c {
            CurrentLimitSpec::None => CurrentLimit::None,
            CurrentLimitSpec::Peak => CurrentLimit::Peak,
            CurrentLimitSpec::PeakThenContinuous => CurrentLimit::PeakThenContinuous,
        }
    }
}

/// Overwrite the PID settings the spec gives.
fn apply_pid(
    pid: &mut PidConfig,
    gains: Option<GainsSpec>,
    output_limit: Option<f64>,
    integral_limit: Option<f64>,
    derivative: Option<DerivativeSpec>,
) {
    if let Some(g) = gains {
        pid.gains = g.into();
    }
    if let Some(u) = output_limit {
        pid.output_limit = u;
        // The integral clamp follows the output limit unless given.
        pid.integral_limit = u;
    }
    if let Some(i) = integral_limit {
        pid.integral_limit = i;
    }
    if let Some(d) = derivative {
        pid.derivative = d.into();
    }
}

/// A scenario spec that does not parse: the path of the field as the user wrote it
/// (`mode`, `load.kind`, `gains.kp`, `stiffness.values[3]`) and what is wrong with it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SpecError {
    /// Dotted path of the field (empty for the document itself).
    pub path: std::string::String,
    /// What is wrong (serde's message, without positions in the JSON text).
    pub message: std::string::String,
}

impl fmt::Display for SpecError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.path.is_empty() || self.path == "." {
            write!(f, "invalid scenario: {}", self.message)
        } else {
            write!(f, "{}: {}", self.path, self.message)
        }
    }
}

impl std::error::Error for SpecError {}

impl ScenarioSpec {
    /// Parse a spec from JSON text. Errors name the field by its path, never a position in
    /// the JSON text (which a caller building the spec from data never wrote).
    pub fn from_json(text: &str) -> Result<Self, SpecError> {
        let de = &mut serde_json::Deserializer::from_str(text);
        serde_path_to_error::deserialize(de).map_err(|e| {
            let path = std::format!("{}", e.path());
            let inner = e.into_inner();
            let full = std::format!("{inner}");
            let suffix = std::format!(" at line {} column {}", inner.line(), inner.column());
            let message: std::string::String = full.strip_suffix(&suffix).unwrap_or(&full).into();
            // serde_json's word for "not a string or an object where an enum was expected".
            let message = if message == "expected value" {
                "expected a name in quotes (a string: one of the names this field takes)".into()
            } else {
                message
            };
            SpecError { path, message }
        })
    }

    /// The profile fields that take samples, in the spec's order.
    pub const PROFILE_FIELDS: [&'static str; 5] = [
        "reference",
        "stiffness",
        "load",
        "motor1_disturbance",
        "motor2_disturbance",
    ];

    /// Set the profile `field` (one of [`PROFILE_FIELDS`](Self::PROFILE_FIELDS)) to `values`,
    /// one per tick: how an array crosses from a caller that holds it as an array (a 10k-sample
    /// reference as JSON text costs more than the run). The values are checked with the rest
    /// of the scenario when it is set up.
    pub fn set_samples(&mut self, field: &str, values: Vec<f64>) -> Result<(), SpecError> {
        let slot = match field {
            "reference" => &mut self.reference,
            "stiffness" => &mut self.stiffness,
            "load" => &mut self.load,
            "motor1_disturbance" => &mut self.motor1_disturbance,
            "motor2_disturbance" => &mut self.motor2_disturbance,
            _ => {
                return Err(SpecError {
                    path: field.into(),
                    message: std::format!(
                        "not a profile field (samples go to one of: {})",
                        Self::PROFILE_FIELDS.join(", ")
                    ),
                })
            }
        };
        *slot = Some(ProfileSpec::Samples { values });
        Ok(())
    }

    /// Whether the spring model is the torque map (and so needs one).
    pub fn needs_map(&self) -> bool {
        matches!(self.spring.unwrap_or(SpringSpec::Map), SpringSpec::Map)
    }

    /// The scenario on `config`, borrowing the sample vectors. Values are validated when the
    /// scenario is set up ([`run_into`](crate::sim::run_into)); this only refuses a recording
    /// longer than [`MAX_TICKS`], so that a caller can allocate [`Scenario::buffer_len`]
    /// values safely.
    pub fn scenario(&self, config: &ActuatorConfig) -> Result<Scenario<'_>, SetupError> {
        let mut sc = Scenario::new(config, self.mode.into(), self.duration);
        if let Some(dt) = self.dt {
            sc.dt = dt;
        }
        if let Some(n) = self.substeps {
            sc.substeps = n;
        }
        let c = &mut sc.controller;
        apply_pid(
            &mut c.pid,
            self.gains,
            self.output_limit,
            self.integral_limit,
            self.derivative,
        );
        if let Some(m) = self.motor2_mode {
            c.motor2_mode = m.into();
        }
        apply_pid(
            &mut c.motor2_pid,
            self.motor2_gains,
            self.motor2_output_limit,
            self.motor2_integral_limit,
            self.motor2_derivative,
        );
        if let Some(p) = &self.reference {
            sc.reference = p.profile();
        }
        if let Some(p) = &self.stiffness {
            sc.stiffness = p.profile();
        } else if self.motor2_mode == Some(Motor2ModeSpec::Current) {
            // The default motor-2 reference is a stiffness; as a current it would be hundreds
            // of amperes. A current-mode motor 2 without a reference carries none.
            sc.stiffness = Profile::Constant(0.0);
        }
        if let Some(p) = &self.load {
            sc.load = p.profile();
        }
        if let Some(p) = &self.motor1_disturbance {
            sc.motor1_disturbance = p.profile();
        }
        if let Some(p) = &self.motor2_disturbance {
            sc.motor2_disturbance = p.profile();
        }
        sc.wall = self.wall.map(Wall::from);
        if let Some(i) = self.initial {
            sc.initial = Initial {
                gear: i.gear,
                link: i.link,
                roller: i.roller,
            };
        }
        if let Some(s) = self.spring {
            sc.plant.spring = s.into();
        }
        if let Some(s) = self.sensors {
            let o = &mut sc.sensors;
            o.velocity_cutoff = s.velocity_cutoff.unwrap_or(o.velocity_cutoff);
            o.angle_noise = s.angle_noise.unwrap_or(o.angle_noise);
            o.current_noise = s.current_noise.unwrap_or(o.current_noise);
            o.seed = s.seed.unwrap_or(o.seed);
        }
        if let Some(p) = self.plant {
            let o = &mut sc.plant;
            o.friction_speed = p.friction_speed.unwrap_or(o.friction_speed);
            o.link_friction_speed = p.link_friction_speed.unwrap_or(o.link_friction_speed);
            o.gear_load_smoothing = p.gear_load_smoothing.unwrap_or(o.gear_load_smoothing);
            if let Some(m) = p.motor_model {
                o.motor_model = m.into();
            }
            o.deflection_stop_stiffness = p
                .deflection_stop_stiffness
                .unwrap_or(o.deflection_stop_stiffness);
            o.deflection_stop_damping = p
                .deflection_stop_damping
                .unwrap_or(o.deflection_stop_damping);
            o.roller_stop_stiffness = p.roller_stop_stiffness.unwrap_or(o.roller_stop_stiffness);
            o.roller_stop_damping = p.roller_stop_damping.unwrap_or(o.roller_stop_damping);
            if let Some(c) = p.current_limit {
                o.current_limit = c.into();
            }
            o.thermal_time_constant = p.thermal_time_constant.unwrap_or(o.thermal_time_constant);
            o.speed_limit = p.speed_limit.unwrap_or(o.speed_limit);
        }
        let ticks = sc.ticks();
        if ticks > MAX_TICKS {
            return Err(SetupError::OutOfRange {
                name: "scenario.ticks (duration / dt)",
                value: ticks as f64,
                min: 0.0,
                max: MAX_TICKS as f64,
            });
        }
        Ok(sc)
    }
}

/// What a run keeps, as plain data (the JSON form of a [`Record`]): channel names, the
/// decimation and the metrics. Omitted fields: every channel, every tick, no metrics.
///
/// ```
/// # use vssea_core::sim::spec::RecordSpec;
/// let r = RecordSpec::from_json(r#"{"channels": ["error"], "decimate": 10,
///     "metrics": [{"channel": "error", "statistic": "rms", "start": 1.0},
///                 {"channel": "error", "statistic": "settling_time", "band": 0.01}]}"#).unwrap();
/// let (channels, metrics) = r.resolve().unwrap();
/// assert_eq!((channels.len(), metrics.len()), (1, 2));
/// ```
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordSpec {
    /// Channel names of [`CHANNELS`](crate::sim::CHANNELS), in buffer order (default: all).
    #[serde(default)]
    pub channels: Option<Vec<std::string::String>>,
    /// Keep every `decimate`-th tick (default 1).
    #[serde(default)]
    pub decimate: Option<usize>,
    /// Metrics computed while the run runs.
    #[serde(default)]
    pub metrics: Vec<MetricSpec>,
}

/// One metric of a [`RecordSpec`] ([`Metric`]).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MetricSpec {
    /// Channel name.
    pub channel: std::string::String,
    /// Statistic name ([`Statistic::NAMES`]).
    pub statistic: std::string::String,
    /// Window start, s (default 0).
    #[serde(default, deserialize_with = "num")]
    pub start: f64,
    /// Window end, s (default `"inf"`: the end of the run).
    #[serde(default = "infinity", deserialize_with = "num")]
    pub end: f64,
    /// Settling band half-width, channel units (`settling_time` only; default 0).
    #[serde(default, deserialize_with = "num")]
    pub band: f64,
    /// Settling target, channel units (`settling_time` only; default 0).
    #[serde(default, deserialize_with = "num")]
    pub target: f64,
}

impl RecordSpec {
    /// Parse a record from JSON text; errors name the field by its path.
    pub fn from_json(text: &str) -> Result<Self, SpecError> {
        let de = &mut serde_json::Deserializer::from_str(text);
        serde_path_to_error::deserialize(de).map_err(|e| {
            let path = std::format!("{}", e.path());
            let inner = e.into_inner();
            let full = std::format!("{inner}");
            let suffix = std::format!(" at line {} column {}", inner.line(), inner.column());
            let message = full.strip_suffix(&suffix).unwrap_or(&full).into();
            SpecError { path, message }
        })
    }

    /// The decimation (default 1).
    pub fn decimate(&self) -> usize {
        self.decimate.unwrap_or(1)
    }

    /// The channels and metrics by value; an unknown name is an error naming its place
    /// (`channels[2]`, `metrics[0].statistic`) and the names allowed.
    pub fn resolve(&self) -> Result<(Vec<Channel>, Vec<Metric>), SpecError> {
        let channel = |name: &str, path: std::string::String| {
            Channel::from_name(name).ok_or_else(|| SpecError {
                path,
                message: std::format!(
                    "unknown channel {name:?} (one of: {})",
                    CHANNELS.iter().map(|c| c.0).collect::<Vec<_>>().join(", ")
                ),
            })
        };
        let channels = match &self.channels {
            None => Channel::ALL.to_vec(),
            Some(names) => names
                .iter()
                .enumerate()
                .map(|(i, n)| channel(n, std::format!("channels[{i}]")))
                .collect::<Result<_, _>>()?,
        };
        let metrics = self
            .metrics
            .iter()
            .enumerate()
            .map(|(i, m)| {
                let c = channel(&m.channel, std::format!("metrics[{i}].channel"))?;
                let s = Statistic::from_name(&m.statistic, m.band, m.target).ok_or_else(|| {
                    SpecError {
                        path: std::format!("metrics[{i}].statistic"),
                        message: std::format!(
                            "unknown statistic {:?} (one of: {})",
                            m.statistic,
                            Statistic::NAMES
                        ),
                    }
                })?;
                Ok(Metric {
                    channel: c,
                    statistic: s,
                    start: m.start,
                    end: m.end,
                })
            })
            .collect::<Result<_, SpecError>>()?;
        Ok((channels, metrics))
    }
}

fn infinity() -> f64 {
    f64::INFINITY
}

/// A number, or one of the strings `"inf"`, `"-inf"`, `"nan"` (JSON has no literal for them).
struct Num(f64);

impl<'de> Deserialize<'de> for Num {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = Num;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a number (or \"inf\", \"-inf\", \"nan\")")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Num, E> {
                Ok(Num(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Num, E> {
                Ok(Num(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Num, E> {
                Ok(Num(v as f64))
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<Num, E> {
                match v {
                    "inf" | "+inf" | "infinity" | "Infinity" => Ok(Num(f64::INFINITY)),
                    "-inf" | "-infinity" | "-Infinity" => Ok(Num(f64::NEG_INFINITY)),
                    "nan" | "NaN" => Ok(Num(f64::NAN)),
                    _ => Err(E::invalid_value(de::Unexpected::Str(v), &self)),
                }
            }
        }
        d.deserialize_any(V)
    }
}

fn num<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Num::deserialize(d).map(|n| n.0)
}

fn opt_num<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
    Option::<Num>::deserialize(d).map(|o| o.map(|n| n.0))
}

/// Samples, at most [`MAX_TICKS`] of them: a longer list is refused while it is read, so
/// that a runaway profile never costs more than the longest recording's memory.
fn nums<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
    struct V;
    impl<'de> Visitor<'de> for V {
        type Value = Vec<f64>;
        fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            write!(f, "a list of at most {MAX_TICKS} numbers")
        }
        fn visit_seq<A: de::SeqAccess<'de>>(self, mut seq: A) -> Result<Vec<f64>, A::Error> {
            let mut out = Vec::with_capacity(seq.size_hint().unwrap_or(0).min(1 << 16));
            while let Some(Num(v)) = seq.next_element()? {
                if out.len() == MAX_TICKS {
                    return Err(de::Error::invalid_length(MAX_TICKS + 1, &self));
                }
                out.push(v);
            }
            Ok(out)
        }
    }
    d.deserialize_seq(V)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::{ControllerConfig, DEFLECTION_GAINS, ROLLER_GAINS};
    use crate::sim::run;
    use std::format;
    use std::string::ToString;

    fn parse(text: &str) -> Result<ScenarioSpec, SpecError> {
        ScenarioSpec::from_json(text)
    }

    #[test]
    fn a_number_where_a_name_belongs_is_named() {
        let e = parse(r#"{"mode": 3, "duration": 1}"#).unwrap_err();
        assert_eq!(e.path, "mode");
        assert!(e.message.starts_with("expected a name in quotes"), "{e}");
    }

    #[test]
    fn minimal_spec_is_scenario_new() {
        let cfg = ActuatorConfig::paper_prototype();
        let spec = parse(r#"{"mode": "deflection", "duration": 2}"#).unwrap();
        let sc = spec.scenario(&cfg).unwrap();
        assert_eq!(sc, Scenario::new(&cfg, Mode::Deflection, 2.0));
        assert_eq!(sc.controller.pid.gains, DEFLECTION_GAINS);
        assert!(spec.needs_map());
    }

    #[test]
    fn every_field_reaches_the_scenario() {
        let cfg = ActuatorConfig::paper_prototype();
        let text = r#"{
            "mode": "link_position", "duration": 0.5, "dt": 0.002, "substeps": 4,
            "gains": {"kp": 1, "ki": 2, "kd": 3}, "output_limit": 50, "derivative": "on_measurement",
            "motor2_mode": "roller", "motor2_gains": {"kp": 0.5, "ki": 0, "kd": 0.01},
            "motor2_output_limit": "inf", "motor2_integral_limit": 0.2,
            "reference": {"kind": "one_minus_cos", "amplitude": 0.3, "frequency": 1, "start": 0.05},
            "stiffness": {"kind": "samples", "values": [0.05, 0.06, "inf"]},
            "load": {"kind": "sine", "offset": 1, "amplitude": 2, "frequency": 3, "phase": 0.5},
            "wall": {"angle": 0.1, "stiffness": 1e4, "damping": 20, "side": "below"},
            "initial": {"link": 0.2, "roller": 0.05},
            "spring": {"linear": 300},
            "sensors": {"velocity_cutoff": "inf", "seed": 18446744073709551615},
            "motor1_disturbance": {"kind": "step", "time": 0.1, "after": 0.01},
            "motor2_disturbance": {"kind": "constant", "value": -0.002},
            "plant": {"current_limit": "none", "friction_speed": 0.02, "speed_limit": true,
                      "link_friction_speed": 0.3, "motor_model": "current_source"}
        }"#;
        let spec = parse(text).unwrap();
        assert!(!spec.needs_map());
        let sc = spec.scenario(&cfg).unwrap();
        assert_eq!((sc.dt, sc.substeps, sc.ticks()), (0.002, 4, 250));
        let c = &sc.controller;
        assert_eq!(c.mode, Mode::LinkPosition);
        assert_eq!(
            c.pid.gains,
            PidGains {
                kp: 1.0,
                ki: 2.0,
                kd: 3.0
            }
        );
        assert_eq!((c.pid.output_limit, c.pid.integral_limit), (50.0, 50.0));
        assert_eq!(c.pid.derivative, Derivative::OnMeasurement);
        assert_eq!(c.motor2_mode, Motor2Mode::Roller);
        assert_eq!(c.motor2_pid.gains.kp, 0.5);
        assert_eq!(c.motor2_pid.output_limit, f64::INFINITY);
        assert_eq!(c.motor2_pid.integral_limit, 0.2);
        assert_eq!(c.motor2_pid.derivative, Derivative::OnError);
        assert_eq!(
            sc.reference,
            Profile::OneMinusCos {
                offset: 0.0,
                amplitude: 0.3,
                frequency: 1.0,
                start: 0.05,
                cycles: f64::INFINITY
            }
        );
        assert_eq!(sc.stiffness, Profile::Samples(&[0.05, 0.06, f64::INFINITY]));
        assert_eq!(
            sc.load,
            Profile::Sine {
                offset: 1.0,
                amplitude: 2.0,
                frequency: 3.0,
                phase: 0.5,
                start: 0.0,
                cycles: f64::INFINITY
            }
        );
        assert_eq!(
            sc.wall,
            Some(Wall {
                angle: 0.1,
                stiffness: 1e4,
                damping: 20.0,
                side: WallSide::Below
            })
        );
        assert_eq!(
            sc.initial,
            Initial {
                gear: 0.0,
                link: 0.2,
                roller: Some(0.05)
            }
        );
        assert_eq!(sc.plant.spring, SpringModel::Linear { stiffness: 300.0 });
        assert_eq!(sc.plant.current_limit, CurrentLimit::None);
        assert_eq!(sc.plant.friction_speed, 0.02);
        assert_eq!(sc.plant.link_friction_speed, 0.3);
        assert_eq!(sc.plant.motor_model, MotorModel::CurrentSource);
        assert_eq!(
            sc.motor1_disturbance,
            Profile::Step {
                time: 0.1,
                before: 0.0,
                after: 0.01
            }
        );
        assert_eq!(sc.motor2_disturbance, Profile::Constant(-0.002));
        assert!(sc.plant.speed_limit);
        assert_eq!(sc.plant.thermal_time_constant, 170.0);
        assert_eq!(sc.sensors.velocity_cutoff, f64::INFINITY);
        assert_eq!(sc.sensors.seed, u64::MAX);
        assert_eq!(sc.sensors.angle_noise, 0.0);
    }

    #[test]
    fn defaults_follow_the_paper_gains_and_limits() {
        let cfg = ActuatorConfig::paper_prototype();
        let spec = parse(r#"{"mode": "torque", "duration": 1, "output_limit": 80}"#).unwrap();
        let sc = spec.scenario(&cfg).unwrap();
        let paper = ControllerConfig::paper(&cfg, Mode::Torque);
        assert_eq!(sc.controller.pid.gains, paper.pid.gains);
        assert_eq!(sc.controller.pid.integral_limit, 80.0);
        assert_eq!(sc.controller.motor2_pid, paper.motor2_pid);
        assert_eq!(sc.controller.motor2_pid.gains, ROLLER_GAINS);
    }

    #[test]
    fn malformed_specs_are_refused_with_the_field_named() {
        let msg = |t: &str| parse(t).unwrap_err().to_string();
        assert!(
            msg(r#"{"mode": "gear_position", "duration": 1, "gain": {}}"#)
                .contains("unknown field `gain`")
        );
        assert!(msg(r#"{"mode": "gear_position"}"#).contains("missing field `duration`"));
        assert!(msg(r#"{"mode": "position", "duration": 1}"#).contains("unknown variant"));
        // The field's path, never a position in the JSON text.
        let m = msg(r#"{"mode": "link_positon", "duration": 1}"#);
        assert!(
            m.starts_with("mode: unknown variant `link_positon`, expected one of"),
            "{m}"
        );
        assert!(!m.contains("line") && !m.contains("column"), "{m}");
        let m = msg(r#"{"mode": "off", "duration": 1, "gains": {"kp": 1, "ki": "x", "kd": 0}}"#);
        assert!(m.starts_with("gains.ki: "), "{m}");
        let m = msg(
            r#"{"mode": "off", "duration": 1, "stiffness": {"kind": "samples", "values": [1, "a"]}}"#,
        );
        assert!(m.starts_with("stiffness: "), "{m}");
        assert!(msg(
            r#"{"mode": "off", "duration": 1, "load": {"kind": "step", "time": 1, "afterr": 2}}"#
        )
        .contains("afterr"));
        assert!(
            msg(r#"{"mode": "off", "duration": 1, "load": {"kind": "square"}}"#).contains("square")
        );
        assert!(msg(r#"{"mode": "off", "duration": "long"}"#).contains("a number"));
        assert!(msg(r#"{"mode": "off", "duration": 1, "spring": "lin"}"#).contains("lin"));
        assert!(msg(r#"{"mode": "off", "duration": 1, "sensors": {"seed": -1}}"#).contains("-1"));
    }

    #[test]
    fn bad_values_fail_at_setup_naming_the_field() {
        let cfg = ActuatorConfig::paper_prototype();
        let setup = |t: &str| {
            let spec = parse(t).unwrap();
            let sc = spec.scenario(&cfg)?;
            run(&cfg, None, &sc).map(|_| ())
        };
        let name = |t: &str| match setup(t) {
            Err(SetupError::OutOfRange { name, .. }) => name,
            other => panic!("{t}: {other:?}"),
        };
        let base = r#""spring": "sdm", "mode": "gear_position""#;
        assert_eq!(
            name(&format!(r#"{{{base}, "duration": "nan"}}"#)),
            "scenario.duration"
        );
        assert_eq!(
            name(&format!(
                r#"{{{base}, "duration": 1, "gains": {{"kp": "inf", "ki": 0, "kd": 0}}}}"#
            )),
            "pid.kp"
        );
        assert_eq!(
            name(&format!(
                r#"{{{base}, "duration": 1, "load": {{"kind": "ramp", "start": 1, "end": 1, "to": 2}}}}"#
            )),
            "scenario.load"
        );
        assert_eq!(
            name(&format!(r#"{{{base}, "duration": 1, "substeps": 0}}"#)),
            "plant.substeps"
        );
        assert_eq!(
            name(&format!(
                r#"{{{base}, "duration": 1, "wall": {{"angle": 0, "stiffness": -1, "damping": 0}}}}"#
            )),
            "wall.stiffness"
        );
        assert_eq!(
            name(&format!(r#"{{{base}, "duration": 1e6}}"#)),
            "scenario.ticks (duration / dt)"
        );
        assert_eq!(
            setup(r#"{"mode": "off", "duration": 1}"#),
            Err(SetupError::MissingMap)
        );
    }

    #[test]
    fn spec_runs_the_same_bits_as_the_rust_api() {
        let cfg = ActuatorConfig::paper_prototype();
        let text = r#"{"mode": "link_position", "duration": 0.2, "spring": "sdm",
            "reference": {"kind": "one_minus_cos", "amplitude": 0.3, "frequency": 1, "start": 0.05},
            "stiffness": {"kind": "ramp", "start": 0, "end": 0.4, "from": 985, "to": 400},
            "sensors": {"angle_noise": 0.4, "current_noise": 0.02, "seed": 42}}"#;
        let spec = parse(text).unwrap();
        let mut sc = Scenario::new(&cfg, Mode::LinkPosition, 0.2);
        sc.plant.spring = SpringModel::SmallDeflection;
        sc.reference = Profile::OneMinusCos {
            offset: 0.0,
            amplitude: 0.3,
            frequency: 1.0,
            start: 0.05,
            cycles: f64::INFINITY,
        };
        sc.stiffness = Profile::Ramp {
            start: 0.0,
            end: 0.4,
            from: 985.0,
            to: 400.0,
        };
        sc.sensors.angle_noise = 0.4;
        sc.sensors.current_noise = 0.02;
        sc.sensors.seed = 42;
        assert_eq!(spec.scenario(&cfg).unwrap(), sc);
        let a = run(&cfg, None, &spec.scenario(&cfg).unwrap()).unwrap();
        let b = run(&cfg, None, &sc).unwrap();
        assert!(a
            .data
            .iter()
            .zip(&b.data)
            .all(|(x, y)| x.to_bits() == y.to_bits()));
    }

    #[test]
    fn fault_names_cover_distinct_bits() {
        let mut all = 0u16;
        for (name, f) in FAULT_NAMES {
            assert_eq!(f.0.count_ones(), 1, "{name}");
            assert_eq!(all & f.0, 0, "{name}");
            all |= f.0;
        }
        let names: Vec<_> = fault_names(Faults::WALL_CONTACT | Faults::CURRENT_LIMIT_M1).collect();
        assert_eq!(names, ["current_limit_m1", "wall_contact"]);
    }
}
