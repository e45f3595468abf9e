//! Scenarios: a whole experiment as plain data, run by the same `read -> update -> write`
//! loop as the firmware, recording every channel at the control rate.
//!
//! [`run_into`] writes into one caller-provided buffer (channel-major: channel `c` is
//! `out[c * ticks .. (c + 1) * ticks]`), so it needs no allocation and the bindings can pass a
//! numpy array and release the GIL. [`run`] (feature `alloc`) returns an owned [`Recording`].
//! [`CHANNELS`] names every channel with its unit, in buffer order.
//!
//! Row `k` is the tick at `t = k dt`: the plant state and the sensors at `t_k`, the
//! references and commands computed from them, the driver currents applied over
//! `[t_k, t_k+1]`, and the energies accumulated over `[0, t_k]`.

#[cfg(feature = "std")]
pub mod batch;
#[cfg(feature = "std")]
pub mod experiments;
pub mod record;
#[cfg(feature = "std")]
pub mod spec;

use crate::config::ActuatorConfig;
use crate::control::profile::Profile;
use crate::control::{
    ActuatorController, Commands, ControlLog, ControlReport, ControlStep, ControllerConfig,
    LoopController, Mode, Motor2Mode, References,
};
use crate::fault::{check, Faults, SetupError};
use crate::map::MapView;
use crate::plant::dynamics::{EnergyAccount, Plant, PlantOptions, Snapshot, State, Wall};
use crate::plant::hardware::{Hardware, Reading, SimulatedHardware};
use crate::plant::sensors::{SensorModel, SensorOptions, Sensors};
use record::Recorder;
pub use record::{Metric, Record, Statistic};

/// Initial condition: at rest.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Initial {
    /// Gear angle `q_g`, rad.
    pub gear: f64,
    /// Link angle `q_l`, rad.
    pub link: f64,
    /// Roller position `x_r`, m; `None`: where the motor-2 reference at `t = 0` puts it (the
    /// soft end when motor 2 is off).
    pub roller: Option<f64>,
}

/// One experiment, as plain data. Build one with [`Scenario::new`] and change fields.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scenario<'a> {
    /// Duration, s; the recording has `round(duration / dt)` rows.
    pub duration: f64,
    /// Control period, s.
    pub dt: f64,
    /// RK4 steps per control period.
    pub substeps: u32,
    /// Plant model options (spring model, stops, current limits).
    pub plant: PlantOptions,
    /// Sensor options (velocity filter, noise, seed).
    pub sensors: SensorOptions,
    /// Controller modes and gains.
    pub controller: ControllerConfig,
    /// Motor-1 reference: rad (position, deflection), Nm (torque mode) or A (current mode).
    pub reference: Profile<'a>,
    /// Motor-2 reference: stiffness schedule (Nm/rad), roller position (m) or current (A).
    pub stiffness: Profile<'a>,
    /// External load torque `tau_l` on the link (Eq. 1), Nm.
    pub load: Profile<'a>,
    /// Eq. 1's disturbance `tau_m1^dis` on motor 1, Nm at the motor shaft (enters as
    /// `-tau_m1^dis`; `N` times it at the gear output).
    pub motor1_disturbance: Profile<'a>,
    /// Eq. 1's disturbance `tau_m2^dis` on motor 2, Nm (enters as `-tau_m2^dis`).
    pub motor2_disturbance: Profile<'a>,
    /// Optional wall environment for force control.
    pub wall: Option<Wall>,
    /// Initial condition.
    pub initial: Initial,
}

impl Scenario<'_> {
    /// A scenario with the paper's gains for `mode` (see [`ControllerConfig::paper`]), 1 ms
    /// control with 10 RK4 substeps, default plant and sensor options, zero references, the
    /// stiffest setting, no load, no disturbances and no wall.
    pub fn new(config: &ActuatorConfig, mode: Mode, duration: f64) -> Self {
        Scenario {
            duration,
            dt: 1e-3,
            substeps: 10,
            plant: PlantOptions::default(),
            sensors: SensorOptions::default(),
            controller: ControllerConfig::paper(config, mode),
            reference: Profile::Constant(0.0),
            stiffness: Profile::Constant(
                crate::mechanism::vsam::Vsam::new(config)
                    .map(|v| v.stiffness_range().1)
                    .unwrap_or(1.0),
            ),
            load: Profile::Constant(0.0),
            motor1_disturbance: Profile::Constant(0.0),
            motor2_disturbance: Profile::Constant(0.0),
            wall: None,
            initial: Initial::default(),
        }
    }

    /// Number of recorded ticks, `round(duration / dt)`.
    pub fn ticks(&self) -> usize {
        let n = self.duration / self.dt;
        if n.is_finite() && n > 0.0 {
            (n + 0.5) as usize
        } else {
            0
        }
    }

    /// Length of the buffer [`run_into`] needs, `CHANNELS.len() * ticks()`.
    pub fn buffer_len(&self) -> usize {
        CHANNELS.len() * self.ticks()
    }
}

macro_rules! channels {
    ($( $variant:ident = $name:literal, $unit:literal, $doc:literal; )*) => {
        /// Index of a recorded channel in the buffer (see [`CHANNELS`]).
        #[derive(Clone, Copy, Debug, PartialEq, Eq)]
        #[repr(usize)]
        pub enum Channel {
            $( #[doc = $doc] $variant, )*
        }

        /// Every recorded channel, in buffer order: `(name, unit, description)`.
        pub const CHANNELS: &[(&str, &str, &str)] = &[ $( ($name, $unit, $doc), )* ];

        impl Channel {
            /// Every channel, in buffer order.
            pub const ALL: &'static [Channel] = &[ $( Channel::$variant, )* ];
        }
    };
}

channels! {
    Time = "t", "s", "Scheduled time `tick * dt`.";
    GearAngle = "q_g", "rad", "Gear angle `q_m1 / N` (truth).";
    GearSpeed = "w_g", "rad/s", "Gear speed (truth).";
    LinkAngle = "q_l", "rad", "Link angle (truth, never wrapped).";
    LinkSpeed = "w_l", "rad/s", "Link speed (truth).";
    Motor2Angle = "q_m2", "rad", "Motor-2 angle (truth).";
    Motor2Speed = "w_m2", "rad/s", "Motor-2 speed (truth).";
    Roller = "x_r", "m", "Roller position `eta q_m2` from the clamp (truth).";
    Deflection = "deflection", "rad", "Deflection `q_l - q_g` (truth).";
    DeflectionRate = "deflection_rate", "rad/s", "Deflection rate (truth).";
    MeasGear = "meas_q_g", "rad", "Gear angle from the motor-1 encoder (`q_m1 / N`).";
    MeasLink = "meas_q_l", "rad", "Link angle from the link encoder.";
    MeasMotor2 = "meas_q_m2", "rad", "Motor-2 angle from its encoder.";
    MeasDeflection = "meas_deflection", "rad", "Measured deflection `q_l - q_g`.";
    EstGearSpeed = "est_w_g", "rad/s", "Estimated gear speed.";
    EstLinkSpeed = "est_w_l", "rad/s", "Estimated link speed.";
    EstMotor2Speed = "est_w_m2", "rad/s", "Estimated motor-2 speed.";
    EstDeflectionRate = "est_deflection_rate", "rad/s", "Estimated deflection rate.";
    Reference = "ref", "rad|Nm|A", "Motor-1 reference (rad; Nm in torque mode, A in current mode; a deflection in the paper's sign).";
    ReferenceRate = "ref_rate", "rad/s|Nm/s", "Rate of the motor-1 reference.";
    Motor2Reference = "ref_stiffness", "Nm/rad|m|A", "Motor-2 reference (stiffness; roller position in roller mode, current in current mode).";
    RollerReference = "ref_x_r", "m", "Roller position reference (NaN when motor 2 is off).";
    Error = "error", "rad", "Motor-1 loop error `ref - measured` (paper's sign).";
    TauM = "tau_m", "Nm", "Motor-1 command referred to the gear output, after saturation.";
    PidP = "pid_p", "Nm", "Motor-1 PID proportional term.";
    PidI = "pid_i", "Nm", "Motor-1 PID integral term.";
    PidD = "pid_d", "Nm", "Motor-1 PID derivative term.";
    TauM2 = "tau_m2", "Nm", "Motor-2 torque command.";
    Pid2P = "pid2_p", "Nm", "Motor-2 PID proportional term.";
    Pid2I = "pid2_i", "Nm", "Motor-2 PID integral term.";
    Pid2D = "pid2_d", "Nm", "Motor-2 PID derivative term.";
    CurrentCmd1 = "i_m1_cmd", "A", "Motor-1 current set-point of the controller (a device run: the set-point sent, 0 with a safe stop, NaN when nothing was sent).";
    CurrentRef1 = "i_m1_ref", "A", "Motor-1 current-loop reference: the set-point after the driver's current limits, held over the tick.";
    Current1 = "i_m1", "A", "Motor-1 current the driver pushed, averaged over the tick (charge / dt).";
    CurrentCmd2 = "i_m2_cmd", "A", "Motor-2 current set-point of the controller (a device run: the set-point sent, 0 with a safe stop, NaN when nothing was sent).";
    CurrentRef2 = "i_m2_ref", "A", "Motor-2 current-loop reference after the driver's limits.";
    Current2 = "i_m2", "A", "Motor-2 current averaged over the tick.";
    BackEmf1 = "emf_m1", "V", "Motor-1 back-EMF `w_m1 / k_n` at `t_k`.";
    BackEmf2 = "emf_m2", "V", "Motor-2 back-EMF `w_m2 / k_n` at `t_k`.";
    MeasCurrent1 = "meas_i_m1", "A", "Measured motor-1 current (the driver's current at the sample instant, with the sensor's noise).";
    MeasCurrent2 = "meas_i_m2", "A", "Measured motor-2 current (the driver's current at the sample instant, with the sensor's noise).";
    SpringTorque = "tau_s", "Nm", "Spring torque `tau_s(q)` (on the link as `-tau_s`).";
    Stiffness = "stiffness", "Nm/rad", "Local stiffness `d tau_s / dq`.";
    StiffnessZero = "stiffness_zero", "Nm/rad", "Zero-deflection stiffness at the roller position.";
    AxialForce = "axial_force", "N", "Axial force of the leaves on the rollers (toward the free end).";
    HoldTorque = "tau_s_dis", "Nm", "Torque motor 2 needs to hold the rollers, `-eta F_ax` (Eq. 1's `tau_s^dis`).";
    Load = "tau_l", "Nm", "External load torque on the link.";
    Disturbance1 = "tau_m1_dis", "Nm", "Eq. 1's disturbance `tau_m1^dis` on motor 1 (motor shaft).";
    Disturbance2 = "tau_m2_dis", "Nm", "Eq. 1's disturbance `tau_m2^dis` on motor 2.";
    WallTorque = "tau_wall", "Nm", "Torque of the wall on the link.";
    StopTorque = "tau_stop", "Nm", "Torque of the deflection hard stop (acts like `tau_s`).";
    KineticEnergy = "kinetic_energy", "J", "Kinetic energy of motor 1 (with the gear), link and motor 2.";
    SpringEnergy = "spring_energy", "J", "Elastic energy stored in the leaves.";
    ContactEnergy = "contact_energy", "J", "Potential energy of the hard stops and the wall.";
    Motor1Mechanical = "m1_mech_energy", "J", "Work of motor 1's torque since t = 0.";
    Motor1Electrical = "m1_elec_energy", "J", "Electrical energy into motor 1 since t = 0 (work + copper loss).";
    Motor2Mechanical = "m2_mech_energy", "J", "Work of motor 2's torque since t = 0.";
    Motor2Electrical = "m2_elec_energy", "J", "Electrical energy into motor 2 since t = 0 (regeneration negative).";
    LoadWork = "load_work", "J", "Work done on the link by the load torque since t = 0.";
    FaultBits = "faults", "bits", "Fault bits of the tick (`fault::Faults` as an integer: the controller's; a simulation adds the plant's).";
}

/// The unit and description of a recorded channel, by name, at compile time (the run log takes
/// the channels it shares with the simulation from here: one description per name). Panics
/// (a compile error in a constant) for a name that is not in [`CHANNELS`].
pub const fn channel_info(name: &str) -> (&'static str, &'static str) {
    let mut i = 0;
    while i < CHANNELS.len() {
        let (n, unit, doc) = CHANNELS[i];
        if const_str_eq(n, name) {
            return (unit, doc);
        }
        i += 1;
    }
    panic!("not a channel of sim::CHANNELS")
}

const fn const_str_eq(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    if a.len() != b.len() {
        return false;
    }
    let mut i = 0;
    while i < a.len() {
        if a[i] != b[i] {
            return false;
        }
        i += 1;
    }
    true
}

/// What a run returns besides the recording.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Summary {
    /// Ticks run (= rows written).
    pub ticks: usize,
    /// Union of the faults of every tick.
    pub faults: Faults,
    /// The plant state after the last tick.
    pub final_state: State,
}

/// Validate a scenario against `config` and set up the loop parts: the simulated actuator
/// (plant options, wall, sensors, load, initial state) and the controller. The one set-up of
/// [`run_into`] and [`manager::simulated_backend`](crate::realtime::manager::simulated_backend).
pub(crate) fn setup<'a>(
    config: &ActuatorConfig,
    map: Option<MapView<'a>>,
    sc: &Scenario<'a>,
) -> Result<(SimulatedHardware<'a>, ActuatorController<'a>), SetupError> {
    check("scenario.duration", sc.duration, 0.0, 1e7)?;
    check("scenario.dt", sc.dt, 1e-6, 1.0)?;
    sc.reference.validate("scenario.reference")?;
    sc.stiffness.validate("scenario.stiffness")?;
    sc.load.validate("scenario.load")?;
    sc.motor1_disturbance
        .validate("scenario.motor1_disturbance")?;
    sc.motor2_disturbance
        .validate("scenario.motor2_disturbance")?;
    check("scenario.initial.gear", sc.initial.gear, -1e9, 1e9)?;
    check("scenario.initial.link", sc.initial.link, -1e9, 1e9)?;
    let ticks = sc.ticks();
    for (name, p) in [
        ("scenario.reference (number of samples)", &sc.reference),
        ("scenario.stiffness (number of samples)", &sc.stiffness),
        ("scenario.load (number of samples)", &sc.load),
    ] {
        // One sample per tick: samples past the run would be read by nobody.
        if let Profile::Samples(v) = p {
            if v.len() > ticks.max(1) {
                return Err(SetupError::OutOfRange {
                    name,
                    value: v.len() as f64,
                    min: 0.0,
                    max: ticks.max(1) as f64,
                });
            }
        }
    }
    let mut plant = Plant::new(config, map, &sc.plant, sc.wall, sc.dt, sc.substeps)?;
    let sensors = SensorModel::new(config, &sc.sensors, sc.dt)?;
    let mut ctl = ActuatorController::new(config, &sc.controller, sc.dt)?;
    if let Some(m) = map {
        // The stiffness-at-deflection loop inverts the plant's own map.
        ctl = ctl.with_map(m);
    }
    // A motor-2 reference the rollers cannot reach is refused, not silently clamped. At a
    // deflection the reachable local stiffness lies inside the zero-deflection range (the
    // springs soften), so that range is the bound both stiffness modes are checked against.
    let (lo, hi) = sc.stiffness.range(ticks as u64, sc.dt);
    let reach = match sc.controller.motor2_mode {
        Motor2Mode::Off | Motor2Mode::Current => None,
        Motor2Mode::Stiffness | Motor2Mode::StiffnessAtDeflection => Some(ctl.stiffness_reach()),
        Motor2Mode::Roller => Some(ctl.roller_reach()),
    };
    if let Some((min, max)) = reach {
        for value in [lo, hi] {
            check("scenario.stiffness", value, min, max)?;
        }
    }
    let x0 = match sc.initial.roller {
        Some(x) => check(
            "scenario.initial.roller",
            x,
            config.rollers.min,
            config.rollers.max,
        )?,
        None => match sc.controller.motor2_mode {
            Motor2Mode::Off | Motor2Mode::Current => config.rollers.max,
            Motor2Mode::Stiffness => ctl.roller_for_stiffness(sc.stiffness.at(0, sc.dt)).value,
            Motor2Mode::StiffnessAtDeflection => {
                let q0 = sc.initial.link - sc.initial.gear;
                ctl.roller_for_stiffness_at(sc.stiffness.at(0, sc.dt), q0, None)
                    .value
            }
            Motor2Mode::Roller => sc.stiffness.at(0, sc.dt).value.clamp(
                config.rollers.min + crate::control::ROLLER_MARGIN,
                config.rollers.max - crate::control::ROLLER_MARGIN,
            ),
        },
    };
    plant.set_state(State::at_rest(config, sc.initial.gear, sc.initial.link, x0));
    let hw = SimulatedHardware::new(plant, sensors, sc.load)
        .with_disturbances([sc.motor1_disturbance, sc.motor2_disturbance]);
    Ok((hw, ctl))
}

/// Run `scenario` on the actuator `config` and write every channel into `out`
/// (channel-major, `CHANNELS.len() * scenario.ticks()` values at least). `map` is required
/// for the map spring model and must come from `config` (see [`run`] for a checked variant).
/// Allocation-free; deterministic. [`run_record`] with [`Record::ALL`].
pub fn run_into(
    config: &ActuatorConfig,
    map: Option<MapView<'_>>,
    scenario: &Scenario<'_>,
    out: &mut [f64],
) -> Result<Summary, SetupError> {
    run_record(config, map, scenario, &Record::ALL, out, &mut [])
}

/// Run `scenario` and keep what `record` asks for: its channels every `record.decimate` ticks
/// into `out` (channel-major, [`Record::buffer_len`] values at least) and its metrics into
/// `metrics` (`record.metrics.len()` values at least). The run is the same whatever is kept:
/// every kept value has the bits [`run_into`] gives it. Allocation-free; deterministic.
pub fn run_record(
    config: &ActuatorConfig,
    map: Option<MapView<'_>>,
    scenario: &Scenario<'_>,
    record: &Record<'_>,
    out: &mut [f64],
    metrics: &mut [f64],
) -> Result<Summary, SetupError> {
    let n = scenario.ticks();
    check_buffers(scenario, record, out.len(), metrics.len())?;
    let (mut hw, mut ctl) = setup(config, map, scenario)?;
    let mut rec = Recorder::new(*record, out, n, scenario.dt);
    let ke = back_emf_constants(config);
    let mut all = Faults::NONE;
    for k in 0..n {
        let t = pre_tick(&mut hw, &mut ctl, scenario, k);
        hw.write(&t.cmd);
        let row = tick_row(&t, &hw, k, scenario.dt, ke, &mut all);
        rec.push(k, &row);
    }
    rec.finish(metrics);
    Ok(Summary {
        ticks: n,
        faults: all,
        final_state: *hw.plant().state(),
    })
}

/// The record's validation and the buffers' lengths (before any set-up).
pub(crate) fn check_buffers(
    scenario: &Scenario<'_>,
    record: &Record<'_>,
    out: usize,
    metrics: usize,
) -> Result<(), SetupError> {
    let n = scenario.ticks();
    record.validate(n, scenario.dt)?;
    for (len, needed) in [(out, record.buffer_len(n)), (metrics, record.metrics.len())] {
        if len < needed {
            return Err(SetupError::BufferTooShort { len, needed });
        }
    }
    Ok(())
}

pub(crate) fn back_emf_constants(config: &ActuatorConfig) -> [f64; 2] {
    [
        config.motor1.back_emf_constant(),
        config.motor2.back_emf_constant(),
    ]
}

/// What a tick knows before the plant moves: the state and its snapshot at `t_k`, the sensors,
/// the references and the controller's commands.
pub(crate) struct PreTick {
    snap: Snapshot,
    energy: EnergyAccount,
    st: State,
    s: Sensors,
    refs: References,
    pub(crate) cmd: Commands,
    rep: ControlReport,
}

/// Tick `k` up to the commands: snapshot, read, references, the controller's update.
#[inline]
pub(crate) fn pre_tick(
    hw: &mut SimulatedHardware<'_>,
    ctl: &mut ActuatorController<'_>,
    scenario: &Scenario<'_>,
    k: usize,
) -> PreTick {
    let snap = hw.plant().snapshot();
    let energy = *hw.plant().energy();
    let st = *hw.plant().state();
    let s = hw.read();
    let dt = scenario.dt;
    let refs = References {
        motor1: scenario.reference.at(k as u64, dt),
        motor2: scenario.stiffness.at(k as u64, dt),
    };
    let (cmd, rep) = ctl.update(&s, &refs);
    PreTick {
        snap,
        energy,
        st,
        s,
        refs,
        cmd,
        rep,
    }
}

/// Every channel of tick `k` after the plant's step (in [`CHANNELS`] order); adds the tick's
/// faults to `all`.
#[inline]
pub(crate) fn tick_row(
    t: &PreTick,
    hw: &SimulatedHardware<'_>,
    k: usize,
    dt: f64,
    ke: [f64; 2],
    all: &mut Faults,
) -> [f64; CHANNELS.len()] {
    let PreTick {
        snap,
        energy,
        st,
        s,
        refs,
        cmd,
        rep,
    } = t;
    let step = *hw.last_step();
    let faults = snap.faults | step.faults | rep.faults;
    *all |= faults;
    [
        k as f64 * dt,
        snap.q_g,
        snap.w_g,
        st.q_l,
        st.w_l,
        st.q_m2,
        st.w_m2,
        snap.x_r,
        snap.deflection,
        snap.deflection_rate,
        s.q_g,
        s.q_l,
        s.q_m2,
        s.deflection,
        s.w_g,
        s.w_l,
        s.w_m2,
        s.deflection_rate,
        refs.motor1.value,
        refs.motor1.rate,
        refs.motor2.value,
        rep.roller_ref,
        rep.error,
        rep.tau_m,
        rep.motor1.p,
        rep.motor1.i,
        rep.motor1.d,
        rep.tau_m2,
        rep.motor2.p,
        rep.motor2.i,
        rep.motor2.d,
        cmd.i_m1,
        step.currents[0],
        step.mean_currents[0],
        cmd.i_m2,
        step.currents[1],
        step.mean_currents[1],
        st.w_m1 * ke[0],
        st.w_m2 * ke[1],
        s.i_m1,
        s.i_m2,
        snap.spring.torque,
        snap.spring.stiffness,
        snap.stiffness_zero,
        snap.spring.axial_force,
        snap.motor2_hold_torque,
        hw.last_load(),
        hw.last_disturbances()[0],
        hw.last_disturbances()[1],
        snap.wall_torque,
        snap.stop_torque,
        snap.kinetic_energy,
        snap.spring.energy,
        snap.contact_energy,
        energy.motor1_mechanical,
        energy.motor1_electrical,
        energy.motor2_mechanical,
        energy.motor2_electrical,
        energy.load,
        faults.0 as f64,
    ]
}

// The row above must list every channel once, in order.
const _: () = assert!(CHANNELS.len() == Channel::FaultBits as usize + 1);

impl Channel {
    /// The channel called `name` (see [`CHANNELS`]).
    pub fn from_name(name: &str) -> Option<Channel> {
        let i = CHANNELS.iter().position(|c| c.0 == name)?;
        Some(Channel::ALL[i])
    }

    /// Its name in [`CHANNELS`].
    pub fn name(self) -> &'static str {
        CHANNELS[self as usize].0
    }
}

/// A scenario's controller and references as a [`LoopController`]: what the run manager
/// hosts to run a scenario on a backend (the plant, load, wall and initial state are the
/// backend's world). A stale reading sends nothing (the device holds its last command under
/// its watchdog); the controller is not updated on it.
#[derive(Clone, Copy, Debug)]
pub struct ScenarioController<'a> {
    ctl: ActuatorController<'a>,
    reference: Profile<'a>,
    stiffness: Profile<'a>,
    dt: f64,
    ticks: u64,
}

impl<'a> ScenarioController<'a> {
    /// The controller of `sc` for `config` (validated as [`run_into`] validates it); `map`
    /// (of `config`) is what the stiffness-at-deflection loop inverts, as in [`run_into`].
    pub fn new(
        config: &ActuatorConfig,
        map: Option<MapView<'a>>,
        sc: &Scenario<'a>,
    ) -> Result<Self, SetupError> {
        check("scenario.duration", sc.duration, 0.0, 1e7)?;
        check("scenario.dt", sc.dt, 1e-6, 1.0)?;
        sc.reference.validate("scenario.reference")?;
        sc.stiffness.validate("scenario.stiffness")?;
        let mut ctl = ActuatorController::new(config, &sc.controller, sc.dt)?;
        if let Some(m) = map {
            ctl = ctl.with_map(m);
        }
        Ok(ScenarioController {
            ctl,
            reference: sc.reference,
            stiffness: sc.stiffness,
            dt: sc.dt,
            ticks: sc.ticks() as u64,
        })
    }
}

impl LoopController for ScenarioController<'_> {
    fn dt(&self) -> f64 {
        self.dt
    }

    fn max_ticks(&self) -> u64 {
        self.ticks
    }

    fn update(&mut self, tick: u64, reading: &Reading, log: &mut ControlLog) -> ControlStep {
        let refs = References {
            motor1: self.reference.at(tick, self.dt),
            motor2: self.stiffness.at(tick, self.dt),
        };
        log.reference = refs.motor1.value;
        log.reference_rate = refs.motor1.rate;
        log.ref_stiffness = refs.motor2.value;
        if !reading.fresh {
            return ControlStep::Hold;
        }
        let (commands, rep) = self.ctl.update(&reading.sensors, &refs);
        log.ref_x_r = rep.roller_ref;
        log.error = rep.error;
        log.tau_m = rep.tau_m;
        log.tau_m2 = rep.tau_m2;
        log.faults = u32::from(rep.faults.0);
        ControlStep::Send {
            commands,
            enable: true,
        }
    }
}

/// An owned recording: `CHANNELS.len()` channels of `ticks` values each.
#[cfg(feature = "alloc")]
#[derive(Clone, Debug, PartialEq)]
pub struct Recording {
    /// Rows per channel.
    pub ticks: usize,
    /// Channel-major data, `CHANNELS.len() * ticks`.
    pub data: alloc::vec::Vec<f64>,
    /// Run summary.
    pub summary: Summary,
}

#[cfg(feature = "alloc")]
impl Recording {
    /// One channel by index.
    pub fn get(&self, c: Channel) -> &[f64] {
        let i = c as usize;
        &self.data[i * self.ticks..(i + 1) * self.ticks]
    }

    /// One channel by name (see [`CHANNELS`]).
    pub fn channel(&self, name: &str) -> Option<&[f64]> {
        let i = CHANNELS.iter().position(|c| c.0 == name)?;
        Some(&self.data[i * self.ticks..(i + 1) * self.ticks])
    }
}

/// Run `scenario` and return the recording. `map` must have been built from `config`, or from
/// a configuration with the same spring ([`ActuatorConfig::same_spring`]).
#[cfg(feature = "alloc")]
pub fn run(
    config: &ActuatorConfig,
    map: Option<&crate::map::TorqueMap>,
    scenario: &Scenario<'_>,
) -> Result<Recording, SetupError> {
    if let Some(m) = map {
        if !m.config().same_spring(config) {
            return Err(SetupError::MapConfigMismatch);
        }
    }
    let mut data = alloc::vec![0.0; scenario.buffer_len()];
    let summary = run_into(config, map.map(|m| m.view()), scenario, &mut data)?;
    Ok(Recording {
        ticks: summary.ticks,
        data,
        summary,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::dynamics::SpringModel;

    #[test]
    fn channel_names_are_unique() {
        for (i, a) in CHANNELS.iter().enumerate() {
            for b in &CHANNELS[i + 1..] {
                assert_ne!(a.0, b.0);
            }
        }
        assert_eq!(CHANNELS[Channel::TauM as usize].0, "tau_m");
    }

    #[test]
    fn buffer_too_short_is_an_error() {
        let cfg = ActuatorConfig::paper_prototype();
        let mut sc = Scenario::new(&cfg, Mode::GearPosition, 0.01);
        sc.plant.spring = SpringModel::SmallDeflection;
        let mut buf = [0.0; 10];
        assert!(matches!(
            run_into(&cfg, None, &sc, &mut buf),
            Err(SetupError::BufferTooShort { .. })
        ));
    }

    #[test]
    fn rows_are_at_integer_ticks() {
        let cfg = ActuatorConfig::paper_prototype();
        let mut sc = Scenario::new(&cfg, Mode::GearPosition, 0.05);
        sc.plant.spring = SpringModel::SmallDeflection;
        sc.reference = Profile::Constant(0.1);
        let rec = run(&cfg, None, &sc).unwrap();
        assert_eq!(rec.ticks, 50);
        assert_eq!(rec.get(Channel::Time)[49], 49.0 * 1e-3);
        assert!(rec.get(Channel::GearAngle)[49] > 0.0);
        assert_eq!(rec.channel("tau_m").unwrap(), rec.get(Channel::TauM));
    }
}
