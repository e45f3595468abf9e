//! The plant: the three bodies of the paper's Eq. 1 with the VSAM spring between gear and link,
//! friction and the gear's and screw's load-dependent losses, hard stops, the motors as
//! electrical machines behind their drivers (current limits, current loop, supply voltage), a
//! load torque, Eq. 1's disturbance torques and a wall; fixed-step RK4.
//!
//! Conventions (the equations as implemented are in `docs/dynamics.md`):
//! - State `[q_m1, w_m1, q_l, w_l, q_m2, w_m2]` in f64: motor-1 angle and speed (motor side of
//!   the gear, as Eq. 1 writes it), link, motor 2. Angles are never wrapped. `q_g = q_m1 / N`.
//! - Deflection `q = q_l - q_g`. The spring torque `tau_s(q)` is odd and positive for `q > 0`;
//!   it acts on the link as `-tau_s` and on the gear as `+tau_s` (on motor 1 as `+tau_s / N`).
//!   So Eq. 1's `tau_s` is our `-tau_s(q_l - q_g)`; the paper's external load `tau_l` enters
//!   the link equation as `-tau_l` exactly as in Eq. 1.
//! - The leaves push the rollers toward the free end (`+x_r`, softer) with the axial force
//!   `F_ax >= 0`; through the ball screw that is a torque `+eta F_ax` on motor 2, minus the
//!   screw friction. `tau_s^dis` of Eq. 1 is `-eta F_ax` (the torque needed to hold).
//! - Motor torques are `kt * i` with `i` the current the driver pushes: its current loop
//!   follows the set-point (after the driver's current limits) as a first-order lag of the
//!   driver's bandwidth, solved exactly over the tick, and never beyond what its output voltage
//!   can drive against the back-EMF, `|R i + w / k_n| <= V_max` ([`MotorModel::Electrical`],
//!   the default; [`MotorModel::CurrentSource`] is the ideal driver).
//! - The gear loses `1/eff - 1` of the transmitted torque when motor 1 drives the output and
//!   `1 - eff_b` when the output back-drives it; the ball screw likewise on motor 2.
//! - Coulomb-like terms (the gear's and screw's losses, motor, link and relative friction) use
//!   the regularised sign `v / sqrt(v^2 + v_eps^2)` (smooth, odd, below 1 in magnitude), with
//!   `v_eps` = [`PlantOptions::friction_speed`] on the motor shafts and
//!   [`PlantOptions::link_friction_speed`] on the link and the deflection rate, wide enough for
//!   RK4 at the default step to resolve every reversal (`docs/dynamics.md`, the error table).
//!
//! The current set-points, the load and disturbance torques are held constant over a control
//! tick (zero-order hold) and the state is advanced by `substeps` classical RK4 steps of
//! `h = dt / substeps` (fourth order, `tests/integrator_order.rs`). Nothing here allocates, and
//! the same inputs give the same bits (`tests/golden_hash.rs`).

use crate::config::ActuatorConfig;
use crate::fault::{check, Faults, SetupError};
use crate::map::{Cursor, MapView};
use libm::{cos, exp, sin, sqrt, tan};

/// Which spring model gives `tau_s` and the axial roller force.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum SpringModel {
    /// The torque map of the large deflection model (the default; needs a [`MapView`]).
    #[default]
    Map,
    /// The paper's small deflection model, Eq. 8, with the axial force that makes it
    /// conservative: `U = 12 n E I r^2 (1 - cos(q/2)) / x_r^3`, `tau = dU/dq` (Eq. 8),
    /// `F_ax = -dU/dx_r = 3 U / x_r`. To leading order in `q` this equals Eq. 11's
    /// `tau tan(phi) / r`; unlike it, it conserves energy exactly (`tests/energy.rs`).
    SmallDeflection,
    /// Eq. 8 with the axial force of Eq. 11 as written (`tau tan(phi) / r`): the paper's
    /// model, not exactly conservative when the rollers move.
    SmallDeflectionEq11,
    /// A linear torsion spring of `stiffness` Nm/rad with no axial force (cross-checks).
    Linear {
        /// Stiffness, Nm/rad.
        stiffness: f64,
    },
}

/// How the drivers limit the current (ESCON 50/5: 5 A continuous, 15 A for < 20 s).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum CurrentLimit {
    /// No limit at all (for analysis only).
    None,
    /// Clamp to `current_peak` at all times.
    Peak,
    /// Clamp to `current_peak` while a first-order estimate of `i^2` (time constant
    /// [`PlantOptions::thermal_time_constant`]) is below `current_continuous^2`, and to
    /// `current_continuous` after: an I^2t limiter.
    #[default]
    PeakThenContinuous,
}

/// How a driver turns its current set-point into the motor's current.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum MotorModel {
    /// An ideal current source: the set-point (after the current limits) flows at once, at any
    /// speed (for analysis and cross-checks).
    CurrentSource,
    /// The motor as an electrical machine behind its driver (the default): the current follows
    /// the set-point as a first-order lag of `config.motorX.current_bandwidth`, and the
    /// terminal voltage `R i + w / k_n` stays within `+-output_voltage_ratio * supply_voltage`,
    /// so the current the driver can push falls with speed along the catalogue's speed-torque
    /// line.
    #[default]
    Electrical,
}

/// Model options that are not physical parameters of the actuator (those are in
/// [`ActuatorConfig`]). [`PlantOptions::default`] documents each choice.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct PlantOptions {
    /// Spring model.
    pub spring: SpringModel,
    /// Regularisation speed `v_eps` of the Coulomb-like terms on the motor shafts (the gear's
    /// and the ball screw's losses, motor Coulomb friction), rad/s at the motor. Default 1: at
    /// the default step RK4 resolves a reversal of either motor (`docs/dynamics.md`).
    pub friction_speed: f64,
    /// Regularisation speed of the link's Coulomb friction and of the relative (VSAM)
    /// friction, rad/s of the link and of the deflection rate. Default 0.1.
    pub link_friction_speed: f64,
    /// Width of the transmitted torque's magnitude in the gear's loss, Nm at the output: the
    /// loss takes `sqrt(T^2 + delta^2)` for `|T|`, smooth where `T` reverses (the teeth change
    /// flanks). Default 1: at the default step RK4 resolves a reversal of the transmitted torque;
    /// the gear then loses `c delta s = 0.36` Nm at zero load (a no-load running torque, below
    /// the harmonic drive's). `docs/dynamics.md`.
    pub gear_load_smoothing: f64,
    /// The drivers and motors (default [`MotorModel::Electrical`]).
    pub motor_model: MotorModel,
    /// Stiffness of the deflection hard stop at `+-vsam.deflection_limit`, Nm/rad.
    /// Default 2e4 (20x the stiffest spring; resolved by RK4 at h = 0.1 ms).
    pub deflection_stop_stiffness: f64,
    /// Damping of the deflection hard stop while in contact, Nm s/rad. Default 250: damping
    /// ratio ~0.5 against the gear inertia when the link is held, overdamped against the
    /// link alone.
    pub deflection_stop_damping: f64,
    /// Stiffness of the roller end stops, N/m (axial). Default 1e8.
    pub roller_stop_stiffness: f64,
    /// Damping of the roller end stops while in contact, N s/m. Default 2e5 (damping ratio
    /// ~0.6 against motor 2's inertia seen through the screw).
    pub roller_stop_damping: f64,
    /// Driver current limit model.
    pub current_limit: CurrentLimit,
    /// Time constant of the I^2t estimate, s. Default 170: from cold, 15 A reaches the 5 A
    /// continuous rating after 20 s, the ESCON 50/5's short-time limit.
    pub thermal_time_constant: f64,
    /// Whether the drivers lose the current that accelerates a motor beyond
    /// `config.motorX.max_speed` (linear fade over the last 10 %). Default false: the ESCON
    /// in current mode holds the current while the supply voltage allows, and the paper's
    /// Fig. 11 needs ~4 rad/s at the output, above `motor1.max_speed / N`.
    pub speed_limit: bool,
}

impl Default for PlantOptions {
    fn default() -> Self {
        PlantOptions {
            spring: SpringModel::Map,
            friction_speed: 1.0,
            link_friction_speed: 0.1,
            gear_load_smoothing: 1.0,
            motor_model: MotorModel::Electrical,
            deflection_stop_stiffness: 2e4,
            deflection_stop_damping: 250.0,
            roller_stop_stiffness: 1e8,
            roller_stop_damping: 2e5,
            current_limit: CurrentLimit::PeakThenContinuous,
            thermal_time_constant: 170.0,
            speed_limit: false,
        }
    }
}

/// Which side of the wall the link is on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum WallSide {
    /// The wall blocks `q_l > angle` (the link presses it moving in +q).
    Above,
    /// The wall blocks `q_l < angle`.
    Below,
}

/// An environment for force control: a spring-damper wall at `angle` that pushes the link
/// back only while in contact (never pulls).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Wall {
    /// Contact angle of the link, rad.
    pub angle: f64,
    /// Contact stiffness, Nm/rad.
    pub stiffness: f64,
    /// Contact damping, Nm s/rad.
    pub damping: f64,
    /// Which side is blocked.
    pub side: WallSide,
}

/// The plant state. Angles in rad (never wrapped), speeds in rad/s; motor 1 on the motor
/// side of the gear, as in Eq. 1.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct State {
    /// Motor-1 angle `q_m1` (`q_g = q_m1 / N`), rad.
    pub q_m1: f64,
    /// Motor-1 speed, rad/s.
    pub w_m1: f64,
    /// Link angle `q_l`, rad.
    pub q_l: f64,
    /// Link speed, rad/s.
    pub w_l: f64,
    /// Motor-2 angle `q_m2` (`x_r = eta q_m2`), rad.
    pub q_m2: f64,
    /// Motor-2 speed, rad/s.
    pub w_m2: f64,
}

impl State {
    /// At rest with the gear at `q_g`, the link at `q_l` (rad) and the rollers at `x_r` (m).
    pub fn at_rest(config: &ActuatorConfig, q_g: f64, q_l: f64, x_r: f64) -> State {
        State {
            q_m1: q_g * config.gear.ratio,
            w_m1: 0.0,
            q_l,
            w_l: 0.0,
            q_m2: x_r / config.eta(),
            w_m2: 0.0,
        }
    }

    /// Positions and speeds as the integrator holds them (see [`Coords`]).
    #[inline(always)]
    fn split(self) -> (Coords, Coords) {
        (
            Coords {
                ml: [self.q_m1, self.q_l],
                m2: self.q_m2,
            },
            Coords {
                ml: [self.w_m1, self.w_l],
                m2: self.w_m2,
            },
        )
    }

    #[inline(always)]
    fn join(r: Coords, v: Coords) -> State {
        State {
            q_m1: r.ml[0],
            w_m1: v.ml[0],
            q_l: r.ml[1],
            w_l: v.ml[1],
            q_m2: r.m2,
            w_m2: v.m2,
        }
    }
}

/// One value per body as the integrator holds them: motor 1's and the link's in the two lanes
/// of a pair (one SSE2 register: their equations run side by side), motor 2's alone. Used
/// for positions `[q_m1, q_l], q_m2`, speeds and accelerations.
#[derive(Clone, Copy, Debug)]
struct Coords {
    ml: [f64; 2],
    m2: f64,
}

impl Coords {
    /// `self + c b`.
    #[inline(always)]
    fn axpy(self, c: f64, b: Coords) -> Coords {
        Coords {
            ml: [self.ml[0] + c * b.ml[0], self.ml[1] + c * b.ml[1]],
            m2: self.m2 + c * b.m2,
        }
    }

    /// `self + b`.
    #[inline(always)]
    fn add(self, b: Coords) -> Coords {
        self.axpy(1.0, b)
    }

    /// `self` with `d = [motor 1, motor 2]` added to the motor coordinates.
    #[inline(always)]
    fn shift(self, d: [f64; 2]) -> Coords {
        Coords {
            ml: [self.ml[0] + d[0], self.ml[1]],
            m2: self.m2 + d[1],
        }
    }
}

/// The current loops' transient at one stage time, per motor, over the inertias: the torque
/// `g`, its integral `gv` (a speed) and double integral `gp` (an angle) since the tick began.
#[derive(Clone, Copy, Debug)]
struct Transient {
    g: [f64; 2],
    gv: [f64; 2],
    gp: [f64; 2],
}

/// Per-tick constants of the right-hand side, over the inertias: the held disturbance and
/// load torques, and the motor torques' set-point and transient.
#[derive(Clone, Copy, Debug)]
struct Held {
    /// `[-tau_m1^dis / J~_m1, -tau_l / J_l]`.
    ml: [f64; 2],
    /// `-tau_m2^dis / J_m2`.
    m2: f64,
    /// Motor torques `kt i / J` of the current set-points `[motor 1, motor 2]`.
    set: [f64; 2],
    /// Their transient at the start of the tick, `kt (i_0 - i_set) / J`; the current loop
    /// decays it by `exp(-t / tau)` over the tick.
    transient: [f64; 2],
}

/// What [`Plant::integrate`] returns for one tick.
#[derive(Clone, Copy, Debug)]
struct Integrated {
    r: Coords,
    v: Coords,
    /// Whether the spring stayed inside the map at every stage.
    in_range: bool,
    /// Whether each driver's voltage limit acted at some stage.
    clipped: [bool; 2],
    /// Per motor, `[integral of a, of a^2, of a w]` over the tick (`a` the motor torque over J).
    sums: [[f64; 3]; 2],
    /// The current loops' decay `exp(-dt / tau)` over the whole tick.
    decay_end: [f64; 2],
}

/// The inputs held over one tick besides the current set-points (Eq. 1), Nm.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Inputs {
    /// External load torque `tau_l` on the link (enters as `-tau_l`).
    pub load: f64,
    /// Eq. 1's disturbance `tau_m1^dis` on motor 1, at the motor shaft (enters as `-tau_m1^dis`).
    pub motor1_disturbance: f64,
    /// Eq. 1's disturbance `tau_m2^dis` on motor 2 (enters as `-tau_m2^dis`).
    pub motor2_disturbance: f64,
}

/// The spring at one point: what a recording needs (not used in the integrator's hot path).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct SpringPoint {
    /// Spring torque `tau_s`, Nm.
    pub torque: f64,
    /// Local stiffness `d tau_s / dq`, Nm/rad.
    pub stiffness: f64,
    /// Axial roller force, N (>= 0, toward the free end).
    pub axial_force: f64,
    /// Stored elastic energy, J.
    pub energy: f64,
    /// False if the point was outside the torque map (always true for the other models).
    pub in_range: bool,
}

/// Everything derived from the state at one instant, for recordings and supervisors.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Snapshot {
    /// Gear angle `q_g`, rad.
    pub q_g: f64,
    /// Gear speed, rad/s.
    pub w_g: f64,
    /// Deflection `q_l - q_g`, rad.
    pub deflection: f64,
    /// Deflection rate, rad/s.
    pub deflection_rate: f64,
    /// Roller position `x_r`, m.
    pub x_r: f64,
    /// The spring.
    pub spring: SpringPoint,
    /// Zero-deflection stiffness at the current roller position, Nm/rad.
    pub stiffness_zero: f64,
    /// Torque motor 2 must apply to hold the rollers, `-eta F_ax` (Eq. 1's `tau_s^dis`), Nm.
    pub motor2_hold_torque: f64,
    /// Torque of the deflection hard stop (acts like `tau_s`), Nm.
    pub stop_torque: f64,
    /// Torque of the wall on the link, Nm.
    pub wall_torque: f64,
    /// Kinetic energy of the three bodies, J.
    pub kinetic_energy: f64,
    /// Potential energy of the hard stops and the wall contact, J.
    pub contact_energy: f64,
    /// Faults visible in this state (stops, wall contact, map range, safe deflection).
    pub faults: Faults,
}

/// Energy that crossed the plant's boundary since the start, J. Exact for the held inputs:
/// a constant torque `tau` over a tick does work `tau * (q_end - q_start)`.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct EnergyAccount {
    /// Mechanical work of motor 1's torque on its rotor.
    pub motor1_mechanical: f64,
    /// Electrical energy into motor 1: mechanical work plus copper loss `R i^2 dt`.
    pub motor1_electrical: f64,
    /// Mechanical work of motor 2's torque on its rotor.
    pub motor2_mechanical: f64,
    /// Electrical energy into motor 2 (regeneration counts negative).
    pub motor2_electrical: f64,
    /// Work done on the link by the external load torque (`-tau_l` times the link travel).
    pub load: f64,
}

/// What one control tick of the plant did.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct StepReport {
    /// The drivers' current set-points `[motor 1, motor 2]` over the tick after their current
    /// limits (the current loops' references), A; with [`MotorModel::CurrentSource`] also the
    /// currents that flowed.
    pub currents: [f64; 2],
    /// The motor currents averaged over the tick (charge / dt), A.
    pub mean_currents: [f64; 2],
    /// The motor currents at the end of the tick (what flows when the next sample is taken), A.
    pub end_currents: [f64; 2],
    /// Faults met during the tick.
    pub faults: Faults,
}

/// The spring evaluators (the map's lookup is bounded-time and allocation-free).
#[derive(Clone, Copy, Debug)]
enum Spring<'a> {
    Map(MapView<'a>),
    Sdm {
        a: f64,
        eq11: Option<(f64, f64, f64)>,
    },
    Linear {
        k: f64,
    },
}

impl<'a> Spring<'a> {
    #[inline(always)]
    fn eval(&self, x: f64, q: f64) -> (f64, f64, bool) {
        match *self {
            Spring::Map(ref m) => m.torque_axial(x, q),
            Spring::Sdm { a, eq11 } => {
                let ix = 1.0 / x;
                let ix3 = ix * ix * ix;
                let tau = 6.0 * a * sin(0.5 * q) * ix3;
                let f = match eq11 {
                    None => 36.0 * a * (1.0 - cos(0.5 * q)) * ix3 * ix,
                    Some((nr, two_ei, r)) => {
                        let t = tau.abs();
                        t * tan(t / nr * x * x / two_ei) / r
                    }
                };
                (tau, f, true)
            }
            Spring::Linear { k } => (k * q, 0.0, true),
        }
    }

    fn point(&self, x: f64, q: f64) -> SpringPoint {
        match *self {
            Spring::Map(ref m) => {
                let l = m.lookup(x, q);
                SpringPoint {
                    torque: l.torque,
                    stiffness: l.stiffness,
                    axial_force: l.axial_force,
                    energy: m.energy(x, q),
                    in_range: l.in_range,
                }
            }
            Spring::Sdm { a, .. } => {
                let (torque, axial_force, _) = self.eval(x, q);
                let ix3 = 1.0 / (x * x * x);
                SpringPoint {
                    torque,
                    stiffness: 3.0 * a * cos(0.5 * q) * ix3,
                    axial_force,
                    energy: 12.0 * a * (1.0 - cos(0.5 * q)) * ix3,
                    in_range: true,
                }
            }
            Spring::Linear { k } => SpringPoint {
                torque: k * q,
                stiffness: k,
                axial_force: 0.0,
                energy: 0.5 * k * q * q,
                in_range: true,
            },
        }
    }

    fn zero_stiffness(&self, x: f64) -> f64 {
        match *self {
            Spring::Map(ref m) => m.zero_deflection_stiffness(x),
            Spring::Sdm { a, .. } => 3.0 * a / (x * x * x),
            Spring::Linear { k } => k,
        }
    }
}

/// What the right-hand side needs from a spring: `(tau_s, F_ax, in_range)` at `(x_r, q)`
/// (a trait rather than a closure, so that the evaluation is inlined into the RK4 loop). The
/// map keeps the cell of its last lookup in `cur` (a cache: no result depends on it).
trait SpringFn {
    fn at(&self, cur: &mut Cursor, x: f64, q: f64) -> (f64, f64, bool);
}

impl SpringFn for MapView<'_> {
    #[inline(always)]
    fn at(&self, cur: &mut Cursor, x: f64, q: f64) -> (f64, f64, bool) {
        self.torque_axial_near(cur, x, q)
    }
}

impl SpringFn for Spring<'_> {
    #[inline(always)]
    fn at(&self, _: &mut Cursor, x: f64, q: f64) -> (f64, f64, bool) {
        self.eval(x, q)
    }
}

/// Constants of Eq. 1, derived once from the configuration.
#[derive(Clone, Copy, Debug)]
struct Params {
    n: f64,
    inv_n: f64,
    /// `J~_m1 = J_m1 + J_g / N^2` (motor side).
    j1: f64,
    jl: f64,
    j2: f64,
    /// `[1 / J~_m1, 1 / J_l]`, and `1 / J_m2`.
    ij: [f64; 2],
    ij2: f64,
    /// Viscous and Coulomb coefficients over the inertias: `[b1 / J~_m1, b_l / J_l]`,
    /// `[c1 / J~_m1, c_l / J_l]`, `b2 / J_m2`, `c2 / J_m2`.
    bij: [f64; 2],
    cij: [f64; 2],
    b2ij: f64,
    c2ij: f64,
    /// How the coupling torque `tau_c` (spring, relative damping and friction, stop) enters
    /// the accelerations: `[1 / (N J~_m1), -1 / J_l]`.
    gij: [f64; 2],
    /// `eta / J_m2`: the axial force and roller stop force into motor 2's acceleration.
    etaij2: f64,
    b_rel: f64,
    c_rel: f64,
    q_lim: f64,
    k_stop: f64,
    d_stop: f64,
    eta: f64,
    /// Screw friction per unit `eta F_ax`, `c_b (1 + s)/2 + c_f (1 - s)/2 = c_mid + c_half s`
    /// with `c_f = 1/eff - 1` (driving) and `c_b = 1 - eff_b` (back-driven).
    c_mid: f64,
    c_half: f64,
    /// The gear's loss per unit transmitted torque `T`, the same law: `c_mid |T| s + c_half T
    /// s^2` opposing motor 1 (`s` its regularised sign; back-driven when `T s > 0`).
    g_mid: f64,
    g_half: f64,
    /// `delta^2` of the transmitted torque's smoothed magnitude `sqrt(T^2 + delta^2)`, Nm^2.
    g_delta2: f64,
    /// The drivers' voltage limit in acceleration units: motor `m`'s torque over its inertia
    /// stays within `[-volt_a - volt_b w, volt_a - volt_b w]` (`volt_a = kt V_max / (R J)`,
    /// `volt_b = kt / (k_n R J)`); infinite and zero for the current-source model.
    volt_a: [f64; 2],
    volt_b: [f64; 2],
    /// Whether any of `c_rel`, `c1`, `cl` is nonzero (selects the integration loop).
    coulomb: bool,
    x_min: f64,
    x_max: f64,
    k_roll: f64,
    d_roll: f64,
    /// `v_eps^2` on the motor shafts and on the link / deflection rate.
    eps2: f64,
    eps2_l: f64,
    wall: Option<Wall>,
}

/// Regularised sign `v / sqrt(v^2 + eps^2)`.
#[inline(always)]
fn sgn(v: f64, eps2: f64) -> f64 {
    v / sqrt(v * v + eps2)
}

/// One-sided spring-damper: the force of a stop with penetration `pen` (> 0 in contact) and
/// penetration rate `pen_rate`, never pulling.
#[inline(always)]
fn stop_force(pen: f64, pen_rate: f64, k: f64, d: f64) -> f64 {
    if pen > 0.0 {
        (k * pen + d * pen_rate).max(0.0)
    } else {
        0.0
    }
}

impl Params {
    /// The accelerations of Eq. 1 at positions `r` and speeds `v` with the spring
    /// `spring(x_r, q) -> (tau_s, F_ax, in_range)`, the held inputs `held` and the motor torques
    /// `u` (over their inertias) the current loops give at this stage before the voltage limit,
    /// less the current loops' transients `g` (what the integrator's motor coordinates leave
    /// out, see [`Plant::integrate`]); also whether the spring stayed inside the map and the
    /// motor torques after the voltage limit (over the inertias).
    ///
    /// Evaluated for a short dependency chain (the RK4 stages form one chain, so its latency,
    /// not the operation count, sets the time): everything that does not depend on the spring
    /// is summed while the lookup runs, and `tau_s` and `F_ax` enter through few operations.
    /// The regularised signs `s = w / sqrt(w^2 + eps^2)` enter as `s^2 = w^2 / (w^2 + eps^2)` (no
    /// square root) and `(w X) / sqrt(..)`. `COULOMB` (`c_rel`, `c1` or `c_l` nonzero) and `WALL`
    /// (a wall is set) select the terms at compile time, so the loop tests neither per stage.
    #[inline(always)]
    fn accel<F: SpringFn, const COULOMB: bool, const WALL: bool>(
        &self,
        spring: &F,
        cur: &mut Cursor,
        r: &Coords,
        v: &Coords,
        held: &Held,
        (u, g): ([f64; 2], [f64; 2]),
    ) -> (Coords, bool, [f64; 2]) {
        let p = self;
        let w = v.ml;
        let w2 = v.m2;
        let q = r.ml[1] - r.ml[0] * p.inv_n;
        let qd = w[1] - w[0] * p.inv_n;
        let x = p.eta * r.m2;
        let (tau_s, f_ax, in_range) = spring.at(cur, x, q);
        // The coupling torque without the spring: relative damping, stop, relative friction.
        let mut tau_c = p.b_rel * qd + p.deflection_stop(q, qd);
        if COULOMB {
            tau_c += p.c_rel * sgn(qd, p.eps2_l);
        }
        // The motor torques within what the drivers' voltage can push against the back-EMF.
        let m1 = u[0]
            .max(-p.volt_a[0] - p.volt_b[0] * w[0])
            .min(p.volt_a[0] - p.volt_b[0] * w[0]);
        let m2 = u[1]
            .max(-p.volt_a[1] - p.volt_b[1] * w2)
            .min(p.volt_a[1] - p.volt_b[1] * w2);
        // Motor 1's regularised sign (gear loss, motor Coulomb friction); its square by a
        // division beside the square root, not after it.
        let w1sq = w[0] * w[0];
        let d1 = w1sq + p.eps2;
        let s1 = w[0] / sqrt(d1);
        let s1sq = w1sq / d1;
        // [a_m1, a_l] without the transmitted torque T = tau_c + tau_s:
        // ([-tau_m1^dis, -tau_l] + [kt1 i1, 0] - [b1, b_l] w - [c1 s1, 0] + [0, wall]) / J.
        let mut base: [f64; 2] = [
            held.ml[0] + (m1 - g[0]) - p.bij[0] * w[0],
            held.ml[1] - p.bij[1] * w[1],
        ];
        if WALL {
            base[1] += p.wall(r.ml[1], w[1]) * p.ij[1];
        }
        if COULOMB {
            base = [
                base[0] - p.cij[0] * s1,
                base[1] - p.cij[1] * sgn(w[1], p.eps2_l),
            ];
        }
        // Motor 1 receives T / N less the gear's loss (g_mid |T| s1 + g_half T s1^2) / N: over
        // J~_m1, `P T - M |T|` with P and M known before the lookup returns, and the magnitude
        // smoothed, `|T| = sqrt(T^2 + delta^2)`.
        let pm = p.gij[0] * (1.0 - p.g_half * s1sq);
        let mm = p.gij[0] * p.g_mid * s1;
        let t = tau_c + tau_s;
        let ml = [
            base[0] + pm * t - mm * sqrt(t * t + p.g_delta2),
            base[1] + p.gij[1] * t,
        ];
        // Motor 2: kt2 i2 - tau_m2^dis - b2 w2 + eta F_ax + eta F_stop - (c2 + eta F_ax
        // c_screw(s)) s, over J_m2, with the screw friction c_screw = c_mid + c_half s ((1/eff -
        // 1) eta F when the motor drives the rollers against the leaves, w2 < 0; (1 - eff_b)
        // eta F when the leaves back-drive it; blended by the same regularised sign).
        let w2sq = w2 * w2;
        let d = w2sq + p.eps2;
        let fe = f_ax * p.etaij2;
        let rest = held.m2 + (m2 - g[1]) - p.b2ij * w2 + p.etaij2 * p.roller_stop(x, p.eta * w2);
        let even = rest + fe - (fe * p.c_half) * (w2sq / d);
        let odd = w2 * (p.c2ij + fe * p.c_mid);
        let a2 = even - odd / sqrt(d);
        (Coords { ml, m2: a2 }, in_range, [m1, m2])
    }

    /// Torque of the deflection stop (signed like `tau_s`).
    #[inline(always)]
    fn deflection_stop(&self, q: f64, qd: f64) -> f64 {
        if q > self.q_lim {
            stop_force(q - self.q_lim, qd, self.k_stop, self.d_stop)
        } else if q < -self.q_lim {
            -stop_force(-self.q_lim - q, -qd, self.k_stop, self.d_stop)
        } else {
            0.0
        }
    }

    /// Axial force of the roller end stops on the rollers, N (positive toward `+x_r`).
    #[inline(always)]
    fn roller_stop(&self, x: f64, xd: f64) -> f64 {
        if x < self.x_min {
            stop_force(self.x_min - x, -xd, self.k_roll, self.d_roll)
        } else if x > self.x_max {
            -stop_force(x - self.x_max, xd, self.k_roll, self.d_roll)
        } else {
            0.0
        }
    }

    /// Torque of the wall on the link, Nm.
    #[inline(always)]
    fn wall(&self, q_l: f64, w_l: f64) -> f64 {
        match self.wall {
            None => 0.0,
            Some(w) => match w.side {
                WallSide::Above => -stop_force(q_l - w.angle, w_l, w.stiffness, w.damping),
                WallSide::Below => stop_force(w.angle - q_l, -w_l, w.stiffness, w.damping),
            },
        }
    }
}

/// Per-motor driver state: the I^2t estimate.
#[derive(Clone, Copy, Debug, Default)]
struct Driver {
    /// First-order estimate of `i^2`, A^2.
    heat: f64,
    /// The motor current at the end of the last tick, A.
    current: f64,
}

/// Per-motor constants of the driver and the energy bookkeeping.
#[derive(Clone, Copy, Debug)]
struct Drive {
    /// `kt / J` (J: `J~_m1` or `J_m2`), rad/s^2 per A.
    kt_j: f64,
    /// The inertia `J`, kg m^2.
    j: f64,
    /// Terminal resistance `R`, Ohm.
    r: f64,
    /// `k_e / kt` (back-EMF constant over torque constant, 1 for an ideal motor).
    ke_kt: f64,
    /// Back-EMF constant `1 / k_n`, V s/rad, and the largest terminal voltage, V.
    ke: f64,
    v_max: f64,
}

/// The simulated actuator. Set up with [`Plant::new`], then advance with [`Plant::step`].
#[derive(Clone, Copy, Debug)]
pub struct Plant<'a> {
    p: Params,
    spring: Spring<'a>,
    opts: PlantOptions,
    limits: [(f64, f64, f64); 2],
    /// The two drivers' and motors' constants.
    drive: [Drive; 2],
    /// The current loops' decay over one substep and over half of one: `exp(-h / tau)`,
    /// `exp(-h / (2 tau))` (0 and 0 for the current-source model: the set-point flows at once).
    decay: [[f64; 2]; 2],
    /// The current loops' time constants `1 / (2 pi f_c)`, s (0 for the current-source model).
    tau: [f64; 2],
    heat_gain: f64,
    state: State,
    /// The map cell of the last lookup (a cache for the next tick's first stage).
    cursor: Cursor,
    drivers: [Driver; 2],
    energy: EnergyAccount,
    dt: f64,
    h: f64,
    substeps: u32,
    tick: u64,
}

impl<'a> Plant<'a> {
    /// Validate and set up a plant at rest with the gear and link at 0 and the rollers at
    /// the soft end, for a control period `dt` (s) of `substeps` RK4 steps. `map` is needed
    /// for [`SpringModel::Map`] and must be built from `config` (not checked here: a
    /// [`MapView`] does not carry its configuration; [`crate::sim::run`] checks it).
    pub fn new(
        config: &ActuatorConfig,
        map: Option<MapView<'a>>,
        opts: &PlantOptions,
        wall: Option<Wall>,
        dt: f64,
        substeps: u32,
    ) -> Result<Self, SetupError> {
        config.validate()?;
        check("plant.dt", dt, 1e-6, 1.0)?;
        check("plant.substeps", substeps as f64, 1.0, 10_000.0)?;
        check("plant.friction_speed", opts.friction_speed, 1e-9, 1e3)?;
        check(
            "plant.link_friction_speed",
            opts.link_friction_speed,
            1e-9,
            1e3,
        )?;
        check(
            "plant.gear_load_smoothing",
            opts.gear_load_smoothing,
            0.0,
            1e6,
        )?;
        let electrical = opts.motor_model == MotorModel::Electrical;
        if electrical {
            // The voltage limit needs a winding resistance (the stall current V / R).
            check("motor1.resistance", config.motor1.resistance, 1e-6, 1e3)?;
            check("motor2.resistance", config.motor2.resistance, 1e-6, 1e3)?;
        }
        check(
            "plant.deflection_stop_stiffness",
            opts.deflection_stop_stiffness,
            0.0,
            1e9,
        )?;
        check(
            "plant.deflection_stop_damping",
            opts.deflection_stop_damping,
            0.0,
            1e9,
        )?;
        check(
            "plant.roller_stop_stiffness",
            opts.roller_stop_stiffness,
            0.0,
            1e13,
        )?;
        check(
            "plant.roller_stop_damping",
            opts.roller_stop_damping,
            0.0,
            1e13,
        )?;
        check(
            "plant.thermal_time_constant",
            opts.thermal_time_constant,
            1e-3,
            1e6,
        )?;
        if let Some(w) = wall {
            check("wall.angle", w.angle, -f64::MAX, f64::MAX)?;
            check("wall.stiffness", w.stiffness, 0.0, 1e9)?;
            check("wall.damping", w.damping, 0.0, 1e9)?;
        }
        let c = config;
        let n = c.gear.ratio;
        let a = c.leaf.count as f64 * c.leaf_rigidity() * c.vsam.lever_radius * c.vsam.lever_radius;
        // Eqs. 8, 9 are of uniform leaves; another profile's spring is its map.
        let uniform_only = |spring| {
            if c.leaf.profile.is_uniform() {
                Ok(())
            } else {
                Err(SetupError::UniformLeafOnly { spring })
            }
        };
        let spring = match opts.spring {
            SpringModel::Map => Spring::Map(map.ok_or(SetupError::MissingMap)?),
            SpringModel::SmallDeflection => {
                uniform_only("small deflection (Eq. 8)")?;
                Spring::Sdm { a, eq11: None }
            }
            SpringModel::SmallDeflectionEq11 => {
                uniform_only("small deflection (Eqs. 8, 11)")?;
                Spring::Sdm {
                    a,
                    eq11: Some((
                        c.leaf.count as f64 * c.vsam.lever_radius,
                        2.0 * c.leaf_rigidity(),
                        c.vsam.lever_radius,
                    )),
                }
            }
            SpringModel::Linear { stiffness } => Spring::Linear {
                k: check("plant.spring.stiffness", stiffness, 0.0, 1e9)?,
            },
        };
        let j1 = c.motor1.inertia + c.gear.inertia / (n * n);
        let b1 = c.motor1.viscous + c.gear.viscous / (n * n);
        let ij = [1.0 / j1, 1.0 / c.link.inertia];
        let ij2 = 1.0 / c.motor2.inertia;
        let c_fwd = 1.0 / c.ball_screw.efficiency - 1.0;
        let c_back = 1.0 - c.ball_screw.backdrive_efficiency;
        let (c_mid, c_half) = (0.5 * (c_back + c_fwd), 0.5 * (c_back - c_fwd));
        let g_fwd = 1.0 / c.gear.efficiency - 1.0;
        let g_back = 1.0 - c.gear.backdrive_efficiency;
        let drive = [(&c.motor1, j1), (&c.motor2, c.motor2.inertia)].map(|(m, j)| Drive {
            kt_j: m.torque_constant / j,
            j,
            r: m.resistance,
            ke_kt: m.back_emf_constant() / m.torque_constant,
            ke: m.back_emf_constant(),
            v_max: m.max_voltage(),
        });
        // The voltage limit in acceleration units (see `Params::volt_a`).
        let volt = |d: &Drive| {
            if electrical {
                (d.kt_j * d.v_max / d.r, d.kt_j * d.ke / d.r)
            } else {
                (f64::INFINITY, 0.0)
            }
        };
        let (va, vb) = (volt(&drive[0]), volt(&drive[1]));
        let h = dt / substeps as f64;
        let tau = [&c.motor1, &c.motor2].map(|m| {
            if electrical {
                1.0 / (2.0 * core::f64::consts::PI * m.current_bandwidth)
            } else {
                0.0
            }
        });
        let decay = tau.map(|t| {
            if t > 0.0 {
                [exp(-h / t), exp(-0.5 * h / t)]
            } else {
                [0.0, 0.0]
            }
        });
        let p = Params {
            n,
            inv_n: 1.0 / n,
            j1,
            jl: c.link.inertia,
            j2: c.motor2.inertia,
            ij,
            ij2,
            bij: [b1 * ij[0], c.link.viscous * ij[1]],
            cij: [c.motor1.coulomb * ij[0], c.link.coulomb * ij[1]],
            b2ij: c.motor2.viscous * ij2,
            c2ij: c.motor2.coulomb * ij2,
            gij: [ij[0] / n, -ij[1]],
            etaij2: c.eta() * ij2,
            b_rel: c.vsam.relative_damping,
            c_rel: c.vsam.relative_friction,
            q_lim: c.vsam.deflection_limit,
            k_stop: opts.deflection_stop_stiffness,
            d_stop: opts.deflection_stop_damping,
            eta: c.eta(),
            c_mid,
            c_half,
            g_mid: 0.5 * (g_back + g_fwd),
            g_half: 0.5 * (g_back - g_fwd),
            g_delta2: opts.gear_load_smoothing * opts.gear_load_smoothing,
            volt_a: [va.0, vb.0],
            volt_b: [va.1, vb.1],
            coulomb: c.vsam.relative_friction != 0.0
                || c.motor1.coulomb != 0.0
                || c.link.coulomb != 0.0,
            x_min: c.rollers.min,
            x_max: c.rollers.max,
            k_roll: opts.roller_stop_stiffness,
            d_roll: opts.roller_stop_damping,
            eps2: opts.friction_speed * opts.friction_speed,
            eps2_l: opts.link_friction_speed * opts.link_friction_speed,
            wall,
        };
        let m = |m: &crate::config::Motor| (m.current_peak, m.current_continuous, m.max_speed);
        Ok(Plant {
            p,
            spring,
            opts: *opts,
            limits: [m(&c.motor1), m(&c.motor2)],
            drive,
            decay,
            tau,
            heat_gain: 1.0 - exp(-dt / opts.thermal_time_constant),
            state: State::at_rest(config, 0.0, 0.0, c.rollers.max),
            cursor: Cursor::default(),
            drivers: [Driver::default(); 2],
            energy: EnergyAccount::default(),
            dt,
            h,
            substeps,
            tick: 0,
        })
    }

    /// The current state.
    #[inline]
    pub fn state(&self) -> &State {
        &self.state
    }

    /// Replace the state (set-up, or a test's initial condition).
    pub fn set_state(&mut self, state: State) {
        self.state = state;
    }

    /// Ticks done since set-up.
    #[inline]
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// Time `tick * dt`, s.
    #[inline]
    pub fn time(&self) -> f64 {
        self.tick as f64 * self.dt
    }

    /// Control period, s.
    #[inline]
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// RK4 steps per tick.
    #[inline]
    pub fn substeps(&self) -> u32 {
        self.substeps
    }

    /// The options this plant was built with.
    pub fn options(&self) -> &PlantOptions {
        &self.opts
    }

    /// Energy that crossed the boundary since set-up.
    #[inline]
    pub fn energy(&self) -> &EnergyAccount {
        &self.energy
    }

    /// Gear ratio `N`.
    #[inline]
    pub fn gear_ratio(&self) -> f64 {
        self.p.n
    }

    /// Ball-screw transmission `eta`, m/rad.
    #[inline]
    pub fn eta(&self) -> f64 {
        self.p.eta
    }

    /// The spring at roller position `x_r` (m) and deflection `q` (rad), with this plant's model.
    pub fn spring_at(&self, x_r: f64, q: f64) -> SpringPoint {
        self.spring.point(x_r, q)
    }

    /// Zero-deflection stiffness at roller position `x_r` with this plant's model, Nm/rad.
    pub fn zero_deflection_stiffness(&self, x_r: f64) -> f64 {
        self.spring.zero_stiffness(x_r)
    }

    /// The drivers' current limits: the set-points after the peak / continuous (I^2t) limit and
    /// the optional speed derate. The I^2t estimates are updated after the tick, from the
    /// currents that flowed.
    #[inline]
    fn limit(&self, cmd: [f64; 2], faults: &mut Faults) -> [f64; 2] {
        let speeds = [self.state.w_m1, self.state.w_m2];
        let mut out = [0.0; 2];
        for m in 0..2 {
            let (peak, cont, w_max) = self.limits[m];
            let i_cmd = if cmd[m].is_finite() { cmd[m] } else { 0.0 };
            let lim = match self.opts.current_limit {
                CurrentLimit::None => f64::INFINITY,
                CurrentLimit::Peak => peak,
                CurrentLimit::PeakThenContinuous => {
                    let hot = self.drivers[m].heat > cont * cont;
                    faults.set_if(Faults::THERMAL_LIMIT, hot);
                    if hot {
                        cont
                    } else {
                        peak
                    }
                }
            };
            let mut lo = -lim;
            let mut hi = lim;
            if self.opts.speed_limit {
                // Current that accelerates beyond the maximum speed fades over its last 10 %.
                let w = speeds[m];
                let fade = ((w_max - w.abs()) / (0.1 * w_max)).clamp(0.0, 1.0);
                if w > 0.0 {
                    hi *= fade;
                } else {
                    lo *= fade;
                }
            }
            let i = i_cmd.clamp(lo, hi);
            let flag = if m == 0 {
                Faults::CURRENT_LIMIT_M1
            } else {
                Faults::CURRENT_LIMIT_M2
            };
            faults.set_if(flag, i != i_cmd);
            out[m] = i;
        }
        out
    }

    /// Advance one control tick with the commanded currents `[motor 1, motor 2]` (A) and the
    /// paper's external load torque `tau_l` on the link (Nm), both held over the tick; no
    /// disturbance torques (see [`Plant::step_with`]).
    pub fn step(&mut self, current_cmd: [f64; 2], tau_l: f64) -> StepReport {
        self.step_with(
            current_cmd,
            &Inputs {
                load: tau_l,
                ..Inputs::default()
            },
        )
    }

    /// Advance one control tick with the commanded currents `[motor 1, motor 2]` (A) and the
    /// load and disturbance torques `inputs` (Nm), all held over the tick. A non-finite
    /// command or input counts as 0.
    pub fn step_with(&mut self, current_cmd: [f64; 2], inputs: &Inputs) -> StepReport {
        let mut faults = Faults::NONE;
        let set = self.limit(current_cmd, &mut faults);
        let finite = |v: f64| if v.is_finite() { v } else { 0.0 };
        let tau_l = finite(inputs.load);
        let (d1, d2) = (
            finite(inputs.motor1_disturbance),
            finite(inputs.motor2_disturbance),
        );
        let electrical = self.opts.motor_model == MotorModel::Electrical;
        // The current loops start from the currents at the end of the last tick (the ideal
        // driver has no transient).
        let start_current = [0, 1].map(|m| {
            if electrical {
                self.drivers[m].current
            } else {
                set[m]
            }
        });
        let start = self.state;
        let p = &self.p;
        let dr = &self.drive;
        let held = Held {
            ml: [-d1 * p.ij[0], -tau_l * p.ij[1]],
            m2: -d2 * p.ij2,
            set: [dr[0].kt_j * set[0], dr[1].kt_j * set[1]],
            transient: [
                dr[0].kt_j * (start_current[0] - set[0]),
                dr[1].kt_j * (start_current[1] - set[1]),
            ],
        };
        let (r, v) = start.split();
        // One integration loop per spring evaluator and set of terms: the map's loop holds no
        // other model's code, and none tests the options per stage.
        let flags = (p.coulomb, p.wall.is_some());
        let mut cur = self.cursor;
        let out = match self.spring {
            Spring::Map(ref m) => self.integrate_with(r, v, &held, m, &mut cur, flags),
            ref other => self.integrate_with(r, v, &held, other, &mut cur, flags),
        };
        self.cursor = cur;
        self.state = State::join(out.r, out.v);
        faults.set_if(Faults::MAP_OUT_OF_RANGE, !out.in_range);
        faults.set_if(Faults::VOLTAGE_LIMIT_M1, out.clipped[0]);
        faults.set_if(Faults::VOLTAGE_LIMIT_M2, out.clipped[1]);
        let speeds_end = [self.state.w_m1, self.state.w_m2];
        let mut mean = [0.0; 2];
        let mut end = [0.0; 2];
        let e = &mut self.energy;
        for m in 0..2 {
            let d = &self.drive[m];
            // The quadratures of the motor torque over J (charge), its square (copper loss,
            // I^2t) and its power: currents `J a / kt`, work `J a w`.
            let charge = out.sums[m][0] / d.kt_j;
            let square = out.sums[m][1] / (d.kt_j * d.kt_j);
            let work = d.j * out.sums[m][2];
            mean[m] = charge / self.dt;
            let copper = d.r * square;
            if m == 0 {
                e.motor1_mechanical += work;
                e.motor1_electrical += work * d.ke_kt + copper;
            } else {
                e.motor2_mechanical += work;
                e.motor2_electrical += work * d.ke_kt + copper;
            }
            let drv = &mut self.drivers[m];
            drv.heat += (square / self.dt - drv.heat) * self.heat_gain;
            end[m] = if electrical {
                // The loop's response at the end of the tick, within the voltage limit there.
                let i = set[m] + (start_current[m] - set[m]) * out.decay_end[m];
                let lim = d.v_max / d.r;
                let emf = d.ke * speeds_end[m] / d.r;
                i.clamp(-lim - emf, lim - emf)
            } else {
                set[m]
            };
            drv.current = end[m];
        }
        e.load -= tau_l * (self.state.q_l - start.q_l);
        self.tick += 1;
        StepReport {
            currents: set,
            mean_currents: mean,
            end_currents: end,
            faults,
        }
    }

    /// [`Plant::integrate`] with the Coulomb and wall terms `flags` fixed at compile time.
    #[inline(always)]
    fn integrate_with<F: SpringFn>(
        &self,
        r: Coords,
        v: Coords,
        held: &Held,
        spring: &F,
        cur: &mut Cursor,
        flags: (bool, bool),
    ) -> Integrated {
        match flags {
            (false, false) => self.integrate::<F, false, false>(r, v, held, spring, cur),
            (false, true) => self.integrate::<F, false, true>(r, v, held, spring, cur),
            (true, false) => self.integrate::<F, true, false>(r, v, held, spring, cur),
            (true, true) => self.integrate::<F, true, true>(r, v, held, spring, cur),
        }
    }

    /// `substeps` classical RK4 steps of `h` from positions `r` and speeds `v` with the held
    /// inputs; also whether the spring stayed inside the map at every stage, whether a
    /// driver's voltage limit acted, and the quadratures of the motor torques.
    ///
    /// Eq. 1 is second order (`r' = v`, `v' = a(r, v)`), so classical RK4 on `(r, v)` is
    /// written in its equivalent Nystrom form: with `hh = h / 2`, the stages are at
    /// `(r, v)`, `(r + hh v, v + hh a1)`, `(r + hh v + hh^2 a1, v + hh a2)`,
    /// `(r + h v + h hh a2, v + h a3)`, and the step is `r + h v + h^2/6 (a1 + a2 + a3)`,
    /// `v + h/6 (a1 + 2 a2 + 2 a3 + a4)`: the same method (the position stages substitute
    /// the speed stages), but each position stage is one multiply-add after the previous
    /// acceleration instead of two, on the chain that limits the loop.
    ///
    /// The current loops' responses are exact functions of time over the tick (the set-point
    /// is held): at each stage the motor torque is `set + transient exp(-t / tau)`, the
    /// exponential stepped by the substep's and half-substep's decays, then limited by the
    /// driver's voltage at the stage's speed. The motor torques' quadratures (charge, square,
    /// power) use the RK4 weights, off the dependency chain.
    #[inline(always)]
    fn integrate<F: SpringFn, const COULOMB: bool, const WALL: bool>(
        &self,
        mut r: Coords,
        mut v: Coords,
        held: &Held,
        spring: &F,
        cur: &mut Cursor,
    ) -> Integrated {
        let p = &self.p;
        let h = self.h;
        let hh = 0.5 * h;
        let h6 = h / 6.0;
        let (hh2, hhh, hh6) = (hh * hh, h * hh, h * h6);
        let mut in_range = true;
        let mut clipped = [false; 2];
        // Motor m's torque quadratures over the tick: [sum w a, sum w a^2, sum w a v] h / 6.
        let mut sums = [[0.0; 3]; 2];
        let mut decay = [1.0, 1.0];
        let tau = self.tau;
        let tr = held.transient;
        // The current loops' transients `g(t) = tr exp(-t / tau)` (over J) are known functions of
        // time over the tick, and far faster than the substep (tau ~ 50 us): RK4 integrates the
        // motor coordinates without them, `z = w - G(t)`, `rho = q - P(t)` with `G' = g`, `P' = G`
        // in closed form, and evaluates the right-hand side at the true state `rho + P`, `z + G`
        // (the same system, exactly; smooth in the new variables unless a voltage limit acts).
        let trt = [tr[0] * tau[0], tr[1] * tau[1]];
        let transient = |t: f64, e: [f64; 2]| -> Transient {
            let om = [1.0 - e[0], 1.0 - e[1]];
            Transient {
                g: [tr[0] * e[0], tr[1] * e[1]],
                gv: [trt[0] * om[0], trt[1] * om[1]],
                gp: [trt[0] * (t - tau[0] * om[0]), trt[1] * (t - tau[1] * om[1])],
            }
        };
        let [dec1, dec2] = self.decay;
        let mut t0 = 0.0;
        for _ in 0..self.substeps {
            let (x0, x1, x2) = (
                transient(t0, decay),
                transient(t0 + hh, [decay[0] * dec1[1], decay[1] * dec2[1]]),
                transient(t0 + h, [decay[0] * dec1[0], decay[1] * dec2[0]]),
            );
            // The motor torques before the voltage limit at the three stage times.
            let u = [x0, x1, x2].map(|x| [held.set[0] + x.g[0], held.set[1] + x.g[1]]);
            // The stages at the true state: the shifts are added where they do not lengthen the
            // chain (`(v + G) + hh a` rather than `(v + hh a) + G`).
            let (rs1, vs1) = (r.shift(x0.gp), v.shift(x0.gv));
            let (a1, r1, m1) =
                p.accel::<F, COULOMB, WALL>(spring, cur, &rs1, &vs1, held, (u[0], x0.g));
            let r2 = r.axpy(hh, v);
            let (rs2, vh) = (r2.shift(x1.gp), v.shift(x1.gv));
            let vs2 = vh.axpy(hh, a1);
            let (a2, r2_in, m2) =
                p.accel::<F, COULOMB, WALL>(spring, cur, &rs2, &vs2, held, (u[1], x1.g));
            let rs3 = rs2.axpy(hh2, a1);
            // The weighted sums as the stages come (the same additions in the same order).
            let (sum_r, sum_v) = (a1.add(a2), a1.axpy(2.0, a2));
            let vs3 = vh.axpy(hh, a2);
            let (a3, r3_in, m3) =
                p.accel::<F, COULOMB, WALL>(spring, cur, &rs3, &vs3, held, (u[1], x1.g));
            let r4 = r.axpy(h, v);
            let rs4 = r4.shift(x2.gp).axpy(hhh, a2);
            let (sum_r, sum_v) = (sum_r.add(a3), sum_v.axpy(2.0, a3));
            let vs4 = v.shift(x2.gv).axpy(h, a3);
            let (a4, r4_in, m4) =
                p.accel::<F, COULOMB, WALL>(spring, cur, &rs4, &vs4, held, (u[2], x2.g));
            // Quadratures of the motor torques (weights 1, 2, 2, 1), off the chain.
            let w = [
                [vs1.ml[0], vs2.ml[0], vs3.ml[0], vs4.ml[0]],
                [vs1.m2, vs2.m2, vs3.m2, vs4.m2],
            ];
            for m in 0..2 {
                let a = [m1[m], m2[m], m3[m], m4[m]];
                let w = w[m];
                clipped[m] |=
                    (a[0] != u[0][m]) | (a[1] != u[1][m]) | (a[2] != u[1][m]) | (a[3] != u[2][m]);
                let (mid, mid2) = (a[1] + a[2], a[1] * a[1] + a[2] * a[2]);
                let s = &mut sums[m];
                s[0] += h6 * (a[0] + 2.0 * mid + a[3]);
                s[1] += h6 * (a[0] * a[0] + 2.0 * mid2 + a[3] * a[3]);
                s[2] += h6 * (a[0] * w[0] + 2.0 * (a[1] * w[1] + a[2] * w[2]) + a[3] * w[3]);
            }
            r = r4.axpy(hh6, sum_r);
            v = v.axpy(h6, sum_v.add(a4));
            in_range &= r1 & r2_in & r3_in & r4_in;
            decay = [decay[0] * dec1[0], decay[1] * dec2[0]];
            t0 += h;
        }
        // Back to the true positions and speeds at the end of the tick.
        let end = transient(t0, decay);
        Integrated {
            r: r.shift(end.gp),
            v: v.shift(end.gv),
            in_range,
            clipped,
            sums,
            decay_end: decay,
        }
    }

    /// Everything derived from the current state (spring, stops, energies, faults).
    pub fn snapshot(&self) -> Snapshot {
        let p = &self.p;
        let s = &self.state;
        let q_g = s.q_m1 * p.inv_n;
        let w_g = s.w_m1 * p.inv_n;
        let q = s.q_l - q_g;
        let qd = s.w_l - w_g;
        let x_r = p.eta * s.q_m2;
        let spring = self.spring.point(x_r, q);
        let stop_torque = p.deflection_stop(q, qd);
        let wall_torque = p.wall(s.q_l, s.w_l);
        let kinetic_energy =
            0.5 * (p.j1 * s.w_m1 * s.w_m1 + p.jl * s.w_l * s.w_l + p.j2 * s.w_m2 * s.w_m2);
        let pen = |v: f64| if v > 0.0 { v * v } else { 0.0 };
        let mut contact_energy = 0.5 * p.k_stop * (pen(q - p.q_lim) + pen(-p.q_lim - q))
            + 0.5 * p.k_roll * (pen(p.x_min - x_r) + pen(x_r - p.x_max));
        if let Some(w) = p.wall {
            let d = match w.side {
                WallSide::Above => s.q_l - w.angle,
                WallSide::Below => w.angle - s.q_l,
            };
            contact_energy += 0.5 * w.stiffness * pen(d);
        }
        let mut faults = Faults::NONE;
        faults.set_if(Faults::DEFLECTION_STOP, q.abs() > p.q_lim);
        faults.set_if(Faults::ROLLER_STOP, x_r < p.x_min || x_r > p.x_max);
        faults.set_if(Faults::WALL_CONTACT, wall_torque != 0.0);
        faults.set_if(Faults::MAP_OUT_OF_RANGE, !spring.in_range);
        if let Spring::Map(ref m) = self.spring {
            faults.set_if(Faults::UNSAFE_DEFLECTION, q.abs() > m.safe_deflection(x_r));
        }
        Snapshot {
            q_g,
            w_g,
            deflection: q,
            deflection_rate: qd,
            x_r,
            spring,
            stiffness_zero: self.spring.zero_stiffness(x_r),
            motor2_hold_torque: -p.eta * spring.axial_force,
            stop_torque,
            wall_torque,
            kinetic_energy,
            contact_energy,
            faults,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lossless() -> ActuatorConfig {
        let mut c = ActuatorConfig::paper_prototype();
        c.vsam.relative_damping = 0.0;
        c.motor1.viscous = 0.0;
        c.gear.viscous = 0.0;
        c.link.viscous = 0.0;
        c.motor2.viscous = 0.0;
        c.ball_screw.efficiency = 1.0;
        c.ball_screw.backdrive_efficiency = 1.0;
        c.gear.efficiency = 1.0;
        c.gear.backdrive_efficiency = 1.0;
        c
    }

    #[test]
    fn equilibrium_is_at_rest() {
        let cfg = ActuatorConfig::paper_prototype();
        let opts = PlantOptions {
            spring: SpringModel::SmallDeflection,
            ..PlantOptions::default()
        };
        let mut p = Plant::new(&cfg, None, &opts, None, 1e-3, 10).unwrap();
        p.set_state(State::at_rest(&cfg, 0.3, 0.3, 0.05));
        for _ in 0..100 {
            p.step([0.0, 0.0], 0.0);
        }
        assert_eq!(*p.state(), State::at_rest(&cfg, 0.3, 0.3, 0.05));
    }

    #[test]
    fn spring_acts_on_link_and_gear_with_opposite_signs() {
        let cfg = lossless();
        let opts = PlantOptions {
            spring: SpringModel::Linear { stiffness: 100.0 },
            ..PlantOptions::default()
        };
        let mut p = Plant::new(&cfg, None, &opts, None, 1e-3, 10).unwrap();
        p.set_state(State::at_rest(&cfg, 0.0, 0.1, 0.05));
        p.step([0.0, 0.0], 0.0);
        // q = q_l - q_g > 0: the spring pulls the link back and the gear forward.
        assert!(p.state().w_l < 0.0 && p.state().w_m1 > 0.0);
        let snap = p.snapshot();
        assert!(snap.spring.torque > 0.0 && snap.stiffness_zero == 100.0);
    }

    #[test]
    fn leaves_push_rollers_toward_the_soft_end() {
        let cfg = lossless();
        let opts = PlantOptions {
            spring: SpringModel::SmallDeflection,
            ..PlantOptions::default()
        };
        let mut p = Plant::new(&cfg, None, &opts, None, 1e-3, 10).unwrap();
        p.set_state(State::at_rest(&cfg, 0.0, 0.1, 0.05));
        p.step([0.0, 0.0], 0.0);
        assert!(p.state().w_m2 > 0.0);
        assert!(p.snapshot().motor2_hold_torque < 0.0);
    }

    #[test]
    fn driver_clamps_to_peak_then_continuous() {
        let cfg = ActuatorConfig::paper_prototype();
        // The ideal driver: the I^2t logic on its own (an electrical motor's back-EMF would cut
        // the current as the motor speeds up).
        let opts = PlantOptions {
            spring: SpringModel::Linear { stiffness: 100.0 },
            thermal_time_constant: 1.0,
            motor_model: MotorModel::CurrentSource,
            ..PlantOptions::default()
        };
        let mut p = Plant::new(&cfg, None, &opts, None, 1e-3, 1).unwrap();
        let (peak, cont) = (cfg.motor1.current_peak, cfg.motor1.current_continuous);
        let r = p.step([100.0, -100.0], 0.0);
        assert_eq!(r.currents, [peak, -cfg.motor2.current_peak]);
        assert!(r
            .faults
            .contains(Faults::CURRENT_LIMIT_M1 | Faults::CURRENT_LIMIT_M2));
        // The peak current into a 1 s thermal model passes the continuous rating after
        // -ln(1 - (cont/peak)^2) s.
        let expected = -libm::log(1.0 - (cont / peak) * (cont / peak)) / 1e-3;
        let mut hot_at = None;
        for k in 1..1000 {
            let r = p.step([100.0, 0.0], 0.0);
            if r.currents[0] == cont {
                hot_at = Some(k);
                break;
            }
        }
        let k = hot_at.unwrap() as f64;
        assert!((k - expected).abs() <= 2.0, "{k} {expected}");
    }

    /// A free motor 1 at its peak current runs up its speed-torque line: the current the driver
    /// pushes stays at the peak until the back-EMF leaves too little voltage, then falls along
    /// `(V - w / k_n) / R` (catalogue line), and the motor settles where that current balances its
    /// drag; the voltage-limit fault is set.
    #[test]
    fn motor_runs_up_its_speed_torque_line() {
        let mut cfg = lossless();
        cfg.motor1.viscous = 1.3e-4;
        let opts = PlantOptions {
            spring: SpringModel::Linear { stiffness: 500.0 },
            ..PlantOptions::default()
        };
        let mut p = Plant::new(&cfg, None, &opts, None, 1e-3, 10).unwrap();
        let m = cfg.motor1;
        let (v, ke, r) = (m.max_voltage(), m.back_emf_constant(), m.resistance);
        let mut limited = false;
        for k in 0..600 {
            let w0 = p.state().w_m1;
            let rep = p.step([100.0, 0.0], 0.0);
            let w1 = p.state().w_m1;
            limited |= rep.faults.contains(Faults::VOLTAGE_LIMIT_M1);
            if k > 5 {
                // The tick's mean current against the line at the tick's mean speed.
                let w = 0.5 * (w0 + w1);
                let line = ((v - ke * w) / r).min(m.current_peak);
                assert!(
                    (rep.mean_currents[0] - line).abs() < 2e-3 * m.current_peak,
                    "tick {k}: {} A at {w} rad/s, line {line} A",
                    rep.mean_currents[0]
                );
            }
        }
        assert!(limited);
        // Steady state: kt i = b w with i = (V - ke w) / R.
        let w_end = p.state().w_m1;
        let b = cfg.motor1.viscous + cfg.gear.viscous / (cfg.gear.ratio * cfg.gear.ratio);
        let w_ss = m.torque_constant * v / (r * b + m.torque_constant * ke);
        assert!((w_end / w_ss - 1.0).abs() < 1e-3, "{w_end} vs {w_ss}");
    }

    /// The gear's loss: while motor 1 drives the output against a load, the torque it delivers
    /// is `N kt I eff`; a load just below that still accelerates the gear, just above it
    /// decelerates it (the ideal driver, so that the back-EMF plays no part).
    #[test]
    fn gear_delivers_its_efficiency_times_the_motor_torque_when_driving() {
        let cfg = ActuatorConfig::paper_prototype();
        let opts = PlantOptions {
            spring: SpringModel::Linear { stiffness: 2e4 },
            motor_model: MotorModel::CurrentSource,
            current_limit: CurrentLimit::None,
            ..PlantOptions::default()
        };
        let i = cfg.motor1.current_peak;
        let capability = cfg.gear.ratio * cfg.motor1.torque_constant * i * cfg.gear.efficiency;
        let accel = |load: f64| {
            let mut p = Plant::new(&cfg, None, &opts, None, 1e-3, 10).unwrap();
            // Moving forward at 0.5 rad/s, the spring wound up by the load.
            let mut s = State::at_rest(&cfg, 0.0, -load / 2e4, 0.05);
            s.w_m1 = 0.5 * cfg.gear.ratio;
            s.w_l = 0.5;
            p.set_state(s);
            for _ in 0..50 {
                p.step([i, 0.0], load);
            }
            let w0 = p.state().w_m1;
            for _ in 0..100 {
                p.step([i, 0.0], load);
            }
            p.state().w_m1 - w0
        };
        assert!(accel(0.99 * capability) > 0.0);
        assert!(accel(1.01 * capability) < 0.0);
        assert!((capability - 100.3).abs() < 0.1, "{capability}");
    }

    #[test]
    fn deflection_stop_holds_the_limit() {
        let cfg = ActuatorConfig::paper_prototype();
        let opts = PlantOptions {
            spring: SpringModel::Linear { stiffness: 21.0 },
            ..PlantOptions::default()
        };
        // The link rests on a wall below it; motor 1 winds the gear back with 30 Nm until the
        // deflection q_l - q_g reaches the stop (the spring alone gives 9.2 Nm there).
        let wall = Wall {
            angle: 0.0,
            stiffness: 1e5,
            damping: 100.0,
            side: WallSide::Below,
        };
        let mut p = Plant::new(&cfg, None, &opts, Some(wall), 1e-3, 10).unwrap();
        let i = 30.0 / (cfg.gear.ratio * cfg.motor1.torque_constant);
        for _ in 0..3000 {
            p.step([-i, 0.0], 0.0);
        }
        let s = p.snapshot();
        let lim = cfg.vsam.deflection_limit;
        assert!(
            s.deflection > lim && s.deflection < lim + 0.002,
            "{}",
            s.deflection
        );
        assert!(
            (s.stop_torque - (30.0 - 21.0 * s.deflection)).abs() < 0.5,
            "{}",
            s.stop_torque
        );
        assert!(s
            .faults
            .contains(Faults::DEFLECTION_STOP | Faults::WALL_CONTACT));
    }

    #[test]
    fn setup_errors_name_the_argument() {
        let cfg = ActuatorConfig::paper_prototype();
        let e = Plant::new(&cfg, None, &PlantOptions::default(), None, 1e-3, 10).unwrap_err();
        assert_eq!(e, SetupError::MissingMap);
        let opts = PlantOptions {
            spring: SpringModel::SmallDeflection,
            ..PlantOptions::default()
        };
        let e = Plant::new(&cfg, None, &opts, None, 1e-3, 0).unwrap_err();
        assert!(matches!(
            e,
            SetupError::OutOfRange {
                name: "plant.substeps",
                ..
            }
        ));
        let mut bad = cfg;
        bad.link.inertia = -1.0;
        assert!(matches!(
            Plant::new(&bad, None, &opts, None, 1e-3, 10),
            Err(SetupError::Config(_))
        ));
    }
}
