//! Controllers: the PIDs of Eqs. 12-14 on motor 1, the stiffness (roller position) loop on
//! motor 2. They see [`Sensors`] and references and return motor currents.
//!
//! Units. The PID output of the motor-1 loops is `tau_m`, the torque **referred to the gearbox
//! output** (Nm): the paper's gains only make sense that way (`docs/dynamics.md`, "PID
//! units"). Motor 1 is then commanded `i_m1 = tau_m / (N kt1)`: an ideal gear, no efficiency
//! compensation. So for Eqs. 12-14, `Kp` is in Nm/rad, `Ki` in Nm/(rad s), `Kd` in Nm s/rad.
//! The motor-2 loop acts on the motor-2 angle (rad) and outputs motor-2 torque (Nm);
//! `i_m2 = tau_m2 / kt2`.
//!
//! Eq. 14's sign. With `Delta_q = q_l - q_g`, `+tau_m` raises `q_g` and so lowers `Delta_q`:
//! Eq. 14 as printed, with positive gains, is positive feedback. We keep the paper's gains and
//! reference (`Delta_q_ref`, rad, in the paper's sign) and feed the PID the spring wind-up
//! `q_g - q_l = -Delta_q` against `-Delta_q_ref`; equivalently `tau_m = -PID(Delta_q_ref -
//! Delta_q)`. The torque the spring then applies to the link is `-tau_s(Delta_q)`, positive for
//! a negative `Delta_q_ref`. `tests/paper_experiments.rs` checks the loop's direction.

pub mod calibrate;
pub mod loop_controller;
pub mod profile;

pub use loop_controller::{ControlLog, ControlStep, LoopController, SafetyScope};

use crate::config::ActuatorConfig;
use crate::control::profile::Sample;
use crate::fault::{check, Faults, SetupError};
use crate::map::MapView;
use crate::mechanism::vsam::{StiffnessInverse, Vsam};
use crate::plant::sensors::Sensors;
use libm::{cbrt, cos};

/// PID gains. Units are those of the loop: for the motor-1 loops (output torque at the gear
/// output, error in rad) `kp` Nm/rad, `ki` Nm/(rad s), `kd` Nm s/rad.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct PidGains {
    /// Proportional gain.
    pub kp: f64,
    /// Integral gain.
    pub ki: f64,
    /// Derivative gain.
    pub kd: f64,
}

/// Eq. 12, gear position (Fig. 9): `Kp 15000 Nm/rad, Ki 75 Nm/(rad s), Kd 500 Nm s/rad`.
pub const GEAR_POSITION_GAINS: PidGains = PidGains {
    kp: 15000.0,
    ki: 75.0,
    kd: 500.0,
};
/// Eq. 13, link position (Figs. 10, 11): `Kp 5000, Ki 35, Kd 95` (same units).
pub const LINK_POSITION_GAINS: PidGains = PidGains {
    kp: 5000.0,
    ki: 35.0,
    kd: 95.0,
};
/// Eq. 14, deflection / force (Fig. 12): `Kp 2500, Ki 15, Kd 85` (same units).
pub const DEFLECTION_GAINS: PidGains = PidGains {
    kp: 2500.0,
    ki: 15.0,
    kd: 85.0,
};
/// Motor-2 angle loop (ours; the paper gives none): `Kp 1.2 Nm/rad, Ki 10 Nm/(rad s),
/// Kd 0.016 Nm s/rad`, i.e. `w_n = sqrt(Kp / J_m2) ~ 120 rad/s`, damping ratio ~0.8 on the
/// prototype's `J_m2 = 8.35e-5 kg m^2`.
pub const ROLLER_GAINS: PidGains = PidGains {
    kp: 1.2,
    ki: 10.0,
    kd: 0.016,
};

/// Roller references stay this far inside the roller travel, m (10 motor-2 encoder counts
/// on the prototype): a position loop whose reference sits on an end stop would press the
/// stop with its integrator, since the quantized reading never quite reaches the reference.
pub const ROLLER_MARGIN: f64 = 1e-5;

/// Where the derivative term takes its rate from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum Derivative {
    /// `Kd (r_dot - y_dot)`, as Eqs. 12-14 write it: the reference rate is the profile's
    /// analytic derivative (0 across a step, so there is no derivative kick) and `y_dot` the
    /// sensor's velocity estimate.
    #[default]
    OnError,
    /// `-Kd y_dot`: ignores the reference rate.
    OnMeasurement,
}

/// A PID's gains and limits.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct PidConfig {
    /// Gains.
    pub gains: PidGains,
    /// Output saturation `|u| <= output_limit` (output units).
    pub output_limit: f64,
    /// Clamp of the integral term `|I| <= integral_limit` (output units).
    pub integral_limit: f64,
    /// Derivative source.
    pub derivative: Derivative,
}

/// One PID update, term by term (output units).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct PidTerms {
    /// Proportional term.
    pub p: f64,
    /// Integral term (after the update).
    pub i: f64,
    /// Derivative term.
    pub d: f64,
    /// The saturated output.
    pub output: f64,
    /// Whether `p + i + d` exceeded the output limit.
    pub saturated: bool,
}

/// A PID with an explicit `dt`, a clamped integrator with conditional integration
/// (anti-windup), output saturation, and bumpless reset.
///
/// The integrator stores the integral *term* (`sum Ki e dt`), so changing `Ki` does not bump
/// the output. It does not integrate on a tick where the output is saturated and the
/// integration would push it further into saturation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pid {
    cfg: PidConfig,
    integral: f64,
}

impl Pid {
    /// Validate the configuration (finite gains, positive limits).
    pub fn new(cfg: PidConfig) -> Result<Self, SetupError> {
        let big = f64::MAX;
        check("pid.kp", cfg.gains.kp, -big, big)?;
        check("pid.ki", cfg.gains.ki, -big, big)?;
        check("pid.kd", cfg.gains.kd, -big, big)?;
        // Limits may be infinite (no saturation), not NaN or negative.
        let positive = |name, value: f64| {
            if value >= 0.0 {
                Ok(())
            } else {
                Err(SetupError::OutOfRange {
                    name,
                    value,
                    min: 0.0,
                    max: f64::INFINITY,
                })
            }
        };
        positive("pid.output_limit", cfg.output_limit)?;
        positive("pid.integral_limit", cfg.integral_limit)?;
        Ok(Pid { cfg, integral: 0.0 })
    }

    /// The configuration.
    pub fn config(&self) -> &PidConfig {
        &self.cfg
    }

    /// The integral term, output units.
    pub fn integral(&self) -> f64 {
        self.integral
    }

    /// Clear the integrator.
    pub fn reset(&mut self) {
        self.integral = 0.0;
    }

    /// Bumpless start: preset the integrator so that this tick's `p + i + d` equals `output`
    /// (clamped to the integral limit).
    pub fn reset_bumpless(&mut self, output: f64, reference: Sample, y: f64, y_rate: f64) {
        let (p, d) = self.pd(reference, y, y_rate);
        let lim = self.cfg.integral_limit;
        self.integral = (output - p - d).clamp(-lim, lim);
    }

    #[inline(always)]
    fn pd(&self, r: Sample, y: f64, y_rate: f64) -> (f64, f64) {
        let g = &self.cfg.gains;
        let p = g.kp * (r.value - y);
        let d = match self.cfg.derivative {
            Derivative::OnError => g.kd * (r.rate - y_rate),
            Derivative::OnMeasurement => -g.kd * y_rate,
        };
        (p, d)
    }

    /// One update over `dt` (s) with the reference (value and rate), the measurement `y` and
    /// its rate.
    #[inline]
    pub fn update(&mut self, r: Sample, y: f64, y_rate: f64, dt: f64) -> PidTerms {
        let (p, d) = self.pd(r, y, y_rate);
        let lim = self.cfg.integral_limit;
        let candidate = (self.integral + self.cfg.gains.ki * (r.value - y) * dt).clamp(-lim, lim);
        let u_lim = self.cfg.output_limit;
        let u = p + candidate + d;
        let winding = (candidate - self.integral) * u > 0.0;
        if !(u.abs() > u_lim && winding) {
            self.integral = candidate;
        }
        let u = p + self.integral + d;
        let output = u.clamp(-u_lim, u_lim);
        PidTerms {
            p,
            i: self.integral,
            d,
            output,
            saturated: output != u,
        }
    }
}

/// What motor 1 regulates.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum Mode {
    /// Zero current.
    #[default]
    Off,
    /// Open loop: the reference is `tau_m` itself (Nm at the gear output).
    Torque,
    /// Open loop: the reference is motor 1's current set-point itself (A), sent to the driver
    /// unchanged (the driver's limits still apply). What a replay of a recorded run and an
    /// identification experiment command: no torque constant stands between the record and
    /// the driver.
    Current,
    /// Eq. 12: the gear angle `q_g` (reference in rad).
    GearPosition,
    /// Eq. 13: the link angle `q_l` (reference in rad).
    LinkPosition,
    /// Eq. 14: the deflection `Delta_q = q_l - q_g` (reference in rad, the paper's sign).
    Deflection,
}

/// What motor 2 regulates.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum Motor2Mode {
    /// Zero current (the rollers are free; the screw back-drives unless self-locking).
    Off,
    /// Stiffness control: the reference is the zero-deflection stiffness (Nm/rad), turned into
    /// a roller position by the inverse model, `x_r = cbrt(3 n E I r^2 / k)` (exact for the
    /// large deflection model at `q = 0`), clamped to the roller travel less
    /// [`ROLLER_MARGIN`] at each end.
    #[default]
    Stiffness,
    /// The reference is the roller position `x_r` itself (m), clamped like the stiffness.
    Roller,
    /// Stiffness control at the current deflection: the reference is the local stiffness
    /// `d tau_s / dq` (Nm/rad) at the measured deflection, turned into a roller position by the
    /// torque map's inverse in both arguments ([`MapView::roller_for_stiffness_at`], the
    /// controller's map: [`ActuatorController::with_map`]); without a map, the small deflection
    /// model's inverse, Eq. 9: `x_r = cbrt(3 n E I r^2 cos(q/2) / k)`. Clamped like the
    /// stiffness.
    StiffnessAtDeflection,
    /// Open loop: the reference is motor 2's current set-point itself (A), as [`Mode::Current`]
    /// for motor 1. The rollers go where the current, the leaves and the screw take them.
    Current,
}

/// Everything a controller is set up from.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ControllerConfig {
    /// Motor-1 mode.
    pub mode: Mode,
    /// Motor-1 PID (output: `tau_m`, Nm at the gear output).
    pub pid: PidConfig,
    /// Motor-2 mode.
    pub motor2_mode: Motor2Mode,
    /// Motor-2 PID on the motor-2 angle (output: motor-2 torque, Nm).
    pub motor2_pid: PidConfig,
}

impl ControllerConfig {
    /// The paper's gains for `mode` (Eq. 12, 13 or 14; [`GEAR_POSITION_GAINS`] otherwise), the
    /// output saturated at the drivers' peak torque (`N kt1 I_peak` at the gear output,
    /// `kt2 I_peak` on motor 2), derivative on error, and stiffness control on motor 2.
    pub fn paper(config: &ActuatorConfig, mode: Mode) -> Self {
        let gains = match mode {
            Mode::LinkPosition => LINK_POSITION_GAINS,
            Mode::Deflection => DEFLECTION_GAINS,
            _ => GEAR_POSITION_GAINS,
        };
        let u1 = config.gear.ratio * config.motor1.torque_constant * config.motor1.current_peak;
        let u2 = config.motor2.torque_constant * config.motor2.current_peak;
        ControllerConfig {
            mode,
            pid: PidConfig {
                gains,
                output_limit: u1,
                integral_limit: u1,
                derivative: Derivative::OnError,
            },
            motor2_mode: Motor2Mode::Stiffness,
            motor2_pid: PidConfig {
                gains: ROLLER_GAINS,
                output_limit: u2,
                integral_limit: u2,
                derivative: Derivative::OnError,
            },
        }
    }
}

/// References of one tick: value and rate.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct References {
    /// Motor-1 reference: rad (position, deflection), Nm (torque mode) or A (current mode).
    pub motor1: Sample,
    /// Motor-2 reference: Nm/rad (stiffness), m (roller position) or A (current mode).
    pub motor2: Sample,
}

/// Motor commands: driver current set-points, A.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Commands {
    /// Motor 1, A.
    pub i_m1: f64,
    /// Motor 2, A.
    pub i_m2: f64,
}

/// What the controller did in one tick.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct ControlReport {
    /// `tau_m`, Nm at the gear output (after saturation).
    pub tau_m: f64,
    /// The motor-1 PID's terms (zero in the open-loop modes).
    pub motor1: PidTerms,
    /// The motor-1 loop's error `r - y` in the paper's sign (rad, or 0).
    pub error: f64,
    /// Motor-2 torque command, Nm.
    pub tau_m2: f64,
    /// The motor-2 PID's terms.
    pub motor2: PidTerms,
    /// Roller position reference, m (NaN when motor 2 is off).
    pub roller_ref: f64,
    /// `CONTROL_SATURATED` if a PID output saturated.
    pub faults: Faults,
}

/// The VSSEA's controller: one motor-1 loop and the stiffness loop. Allocation-free,
/// `Copy`, usable without `alloc`. It borrows the torque map (`'a`) when it has one
/// ([`ActuatorController::with_map`]).
#[derive(Clone, Copy, Debug)]
pub struct ActuatorController<'a> {
    cfg: ControllerConfig,
    pid1: Pid,
    pid2: Pid,
    dt: f64,
    inv_nkt1: f64,
    inv_kt2: f64,
    /// `N kt1`, Nm/A at the gear output: the `tau_m` a current-mode set-point stands for.
    nkt1: f64,
    /// `kt2`, Nm/A.
    kt2: f64,
    inv_eta: f64,
    k_coef: f64,
    /// The inverse of the zero-deflection stiffness for a non-uniform leaf profile (uniform
    /// leaves invert in closed form, `cbrt(k_coef / k)`).
    k_inverse: Option<StiffnessInverse>,
    x_min: f64,
    x_max: f64,
    /// The last stiffness reference and its roller position (cbrt is the costly part).
    k_cache: (f64, f64),
    /// The map the stiffness-at-deflection loop inverts, if any.
    map: Option<MapView<'a>>,
    /// That loop's last roller target, m (the next inversion's starting point).
    x_last: f64,
}

impl<'a> ActuatorController<'a> {
    /// Validate and set up for `config` and a control period `dt` (s).
    pub fn new(
        config: &ActuatorConfig,
        cfg: &ControllerConfig,
        dt: f64,
    ) -> Result<Self, SetupError> {
        config.validate()?;
        check("controller.dt", dt, 1e-6, 1.0)?;
        let c = config;
        let r = c.vsam.lever_radius;
        Ok(ActuatorController {
            cfg: *cfg,
            pid1: Pid::new(cfg.pid)?,
            pid2: Pid::new(cfg.motor2_pid)?,
            dt,
            inv_nkt1: 1.0 / (c.gear.ratio * c.motor1.torque_constant),
            inv_kt2: 1.0 / c.motor2.torque_constant,
            nkt1: c.gear.ratio * c.motor1.torque_constant,
            kt2: c.motor2.torque_constant,
            inv_eta: 1.0 / c.eta(),
            k_coef: 3.0 * c.leaf.count as f64 * c.leaf_rigidity() * r * r,
            k_inverse: if c.leaf.profile.is_uniform() {
                None
            } else {
                Some(Vsam::new(c)?.stiffness_inverse())
            },
            x_min: c.rollers.min + ROLLER_MARGIN,
            x_max: c.rollers.max - ROLLER_MARGIN,
            k_cache: (f64::NAN, f64::NAN),
            map: None,
            x_last: f64::NAN,
        })
    }

    /// The torque map (of the same configuration) the stiffness-at-deflection loop inverts.
    pub fn with_map(mut self, map: MapView<'a>) -> Self {
        self.map = Some(map);
        self
    }

    /// The roller position (m) and its rate for a stiffness reference at the deflection `q`
    /// (rad; Nm/rad, Nm/(rad s)), clamped to the travel less [`ROLLER_MARGIN`]: the map's
    /// inverse in both arguments, or the small deflection model's (Eq. 9) without a map. The
    /// rate is the reference's (`k_dot / (dk/dx_r)`); the deflection's own rate is left to the
    /// loop. `guess`: a nearby roller position (m) to start from.
    #[inline]
    pub fn roller_for_stiffness_at(&self, k: Sample, q: f64, guess: Option<f64>) -> Sample {
        let kk = if k.value > 0.0 {
            k.value
        } else {
            f64::MIN_POSITIVE
        };
        let q = if q.is_finite() { q } else { 0.0 };
        let found = self
            .map
            .and_then(|m| m.roller_for_stiffness_at(kk, q, guess));
        let x = match found {
            Some((x, dkdx)) => Sample {
                value: x,
                rate: if dkdx != 0.0 { k.rate / dkdx } else { 0.0 },
            },
            None => {
                let x = cbrt(self.k_coef * cos(0.5 * q) / kk);
                Sample {
                    value: x,
                    rate: -x * k.rate / (3.0 * kk),
                }
            }
        };
        self.clamp_roller(x)
    }

    /// The configuration.
    pub fn config(&self) -> &ControllerConfig {
        &self.cfg
    }

    /// Clear both integrators.
    pub fn reset(&mut self) {
        self.pid1.reset();
        self.pid2.reset();
    }

    /// Switch the motor-1 mode without a jump in `tau_m`: the new loop's integrator is preset
    /// so that, for these sensors and references, it outputs `tau_m` (the last command).
    pub fn switch_mode(
        &mut self,
        mode: Mode,
        pid: PidConfig,
        tau_m: f64,
        s: &Sensors,
        r: &References,
    ) -> Result<(), SetupError> {
        self.pid1 = Pid::new(pid)?;
        self.cfg.mode = mode;
        self.cfg.pid = pid;
        if let Some((rr, y, yd)) = Self::loop_signals(mode, s, r) {
            self.pid1.reset_bumpless(tau_m, rr, y, yd);
        }
        Ok(())
    }

    /// The roller positions a roller-position reference may ask for, `(min, max)`, m: the
    /// travel widened by [`ROLLER_MARGIN`] at each end. The loop holds the rollers that margin
    /// inside the end stops, so a reference at an end stop (or up to the margin beyond it, the
    /// paper's round 985 Nm/rad for this prototype's 984.6) is held at the margin, and one
    /// further out is refused when a scenario is set up.
    pub fn roller_reach(&self) -> (f64, f64) {
        (
            self.x_min - 2.0 * ROLLER_MARGIN,
            self.x_max + 2.0 * ROLLER_MARGIN,
        )
    }

    /// The stiffness references the loop accepts, `(softest, stiffest)`, Nm/rad: those whose
    /// roller position is within [`roller_reach`](Self::roller_reach).
    pub fn stiffness_reach(&self) -> (f64, f64) {
        let (x0, x1) = self.roller_reach();
        (self.k_coef / (x1 * x1 * x1), self.k_coef / (x0 * x0 * x0))
    }

    /// The roller position (m) and its rate for a stiffness reference (Nm/rad, Nm/(rad s)),
    /// clamped to the travel less [`ROLLER_MARGIN`].
    #[inline]
    pub fn roller_for_stiffness(&self, k: Sample) -> Sample {
        let kk = if k.value > 0.0 {
            k.value
        } else {
            f64::MIN_POSITIVE
        };
        if let Some(inv) = &self.k_inverse {
            let (x, dx_dk) = inv.roller(kk);
            return self.clamp_roller(Sample {
                value: x,
                rate: dx_dk * k.rate,
            });
        }
        let x = cbrt(self.k_coef / kk);
        self.clamp_roller(Sample {
            value: x,
            rate: -x * k.rate / (3.0 * kk),
        })
    }

    /// [`roller_for_stiffness`](Self::roller_for_stiffness), reusing the last root while the
    /// reference holds still (the same bits either way).
    #[inline]
    fn roller_cached(&mut self, k: Sample) -> Sample {
        let kk = if k.value > 0.0 {
            k.value
        } else {
            f64::MIN_POSITIVE
        };
        if self.k_inverse.is_some() {
            return self.roller_for_stiffness(k);
        }
        let x = if kk == self.k_cache.0 {
            self.k_cache.1
        } else {
            let x = cbrt(self.k_coef / kk);
            self.k_cache = (kk, x);
            x
        };
        self.clamp_roller(Sample {
            value: x,
            rate: -x * k.rate / (3.0 * kk),
        })
    }

    #[inline]
    fn clamp_roller(&self, x: Sample) -> Sample {
        if x.value <= self.x_min {
            Sample {
                value: self.x_min,
                rate: 0.0,
            }
        } else if x.value >= self.x_max {
            Sample {
                value: self.x_max,
                rate: 0.0,
            }
        } else {
            x
        }
    }

    /// `(reference, measurement, measurement rate)` fed to the motor-1 PID.
    #[inline(always)]
    fn loop_signals(mode: Mode, s: &Sensors, r: &References) -> Option<(Sample, f64, f64)> {
        match mode {
            Mode::Off | Mode::Torque | Mode::Current => None,
            Mode::GearPosition => Some((r.motor1, s.q_g, s.w_g)),
            Mode::LinkPosition => Some((r.motor1, s.q_l, s.w_l)),
            // Negative feedback on the wind-up q_g - q_l (see the module docs).
            Mode::Deflection => Some((
                Sample {
                    value: -r.motor1.value,
                    rate: -r.motor1.rate,
                },
                -s.deflection,
                -s.deflection_rate,
            )),
        }
    }

    /// One control update: sensors and references in, currents out.
    #[inline]
    pub fn update(&mut self, s: &Sensors, r: &References) -> (Commands, ControlReport) {
        let mut rep = ControlReport {
            roller_ref: f64::NAN,
            ..ControlReport::default()
        };
        // In the current modes the set-point is the reference itself (not a torque divided by
        // kt and multiplied back): a replay sends the recorded bits.
        let mut i_m1 = None;
        let mut i_m2 = None;
        let tau_m = match Self::loop_signals(self.cfg.mode, s, r) {
            Some((rr, y, yd)) => {
                let t = self.pid1.update(rr, y, yd, self.dt);
                rep.motor1 = t;
                rep.error = if self.cfg.mode == Mode::Deflection {
                    -(rr.value - y)
                } else {
                    rr.value - y
                };
                rep.faults.set_if(Faults::CONTROL_SATURATED, t.saturated);
                t.output
            }
            None if self.cfg.mode == Mode::Torque => r.motor1.value,
            None if self.cfg.mode == Mode::Current => {
                i_m1 = Some(r.motor1.value);
                r.motor1.value * self.nkt1
            }
            None => 0.0,
        };
        let x_ref = match self.cfg.motor2_mode {
            Motor2Mode::Off => None,
            Motor2Mode::Current => {
                i_m2 = Some(r.motor2.value);
                None
            }
            Motor2Mode::Stiffness => Some(self.roller_cached(r.motor2)),
            Motor2Mode::Roller => Some(self.clamp_roller(r.motor2)),
            Motor2Mode::StiffnessAtDeflection => {
                let guess = if self.x_last.is_finite() {
                    Some(self.x_last)
                } else {
                    None
                };
                let x = self.roller_for_stiffness_at(r.motor2, s.deflection, guess);
                self.x_last = x.value;
                Some(x)
            }
        };
        let tau_m2 = match x_ref {
            None if i_m2.is_some() => r.motor2.value * self.kt2,
            None => 0.0,
            Some(x) => {
                rep.roller_ref = x.value;
                let q_ref = Sample {
                    value: x.value * self.inv_eta,
                    rate: x.rate * self.inv_eta,
                };
                let t = self.pid2.update(q_ref, s.q_m2, s.w_m2, self.dt);
                rep.motor2 = t;
                rep.faults.set_if(Faults::CONTROL_SATURATED, t.saturated);
                t.output
            }
        };
        rep.tau_m = tau_m;
        rep.tau_m2 = tau_m2;
        (
            Commands {
                i_m1: i_m1.unwrap_or(tau_m * self.inv_nkt1),
                i_m2: i_m2.unwrap_or(tau_m2 * self.inv_kt2),
            },
            rep,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pid(kp: f64, ki: f64, kd: f64, lim: f64) -> Pid {
        Pid::new(PidConfig {
            gains: PidGains { kp, ki, kd },
            output_limit: lim,
            integral_limit: lim,
            derivative: Derivative::OnError,
        })
        .unwrap()
    }

    #[test]
    fn pid_terms_add_up_and_saturate() {
        let mut p = pid(2.0, 1.0, 0.5, 10.0);
        let t = p.update(
            Sample {
                value: 1.0,
                rate: 0.2,
            },
            0.5,
            0.1,
            0.1,
        );
        assert_eq!(t.p, 1.0);
        assert!((t.i - 0.05).abs() < 1e-15);
        assert!((t.d - 0.05).abs() < 1e-15);
        assert!((t.output - 1.1).abs() < 1e-15 && !t.saturated);
        let t = p.update(
            Sample {
                value: 100.0,
                rate: 0.0,
            },
            0.0,
            0.0,
            0.1,
        );
        assert_eq!(t.output, 10.0);
        assert!(t.saturated);
    }

    #[test]
    fn integrator_does_not_wind_up_in_saturation() {
        let mut p = pid(1.0, 10.0, 0.0, 1.0);
        for _ in 0..1000 {
            p.update(
                Sample {
                    value: 5.0,
                    rate: 0.0,
                },
                0.0,
                0.0,
                0.01,
            );
        }
        // Saturated from the first tick: the integral stayed where it was.
        assert_eq!(p.integral(), 0.0);
        // Error reverses: the output leaves saturation at once.
        let t = p.update(
            Sample {
                value: -0.5,
                rate: 0.0,
            },
            0.0,
            0.0,
            0.01,
        );
        assert!(!t.saturated && t.output < 0.0);
    }

    #[test]
    fn bumpless_reset_continues_the_output() {
        let mut p = pid(3.0, 1.0, 0.2, 100.0);
        let r = Sample {
            value: 0.4,
            rate: 0.0,
        };
        p.reset_bumpless(7.0, r, 0.1, 0.3);
        let t = p.update(r, 0.1, 0.3, 0.0);
        assert!((t.output - 7.0).abs() < 1e-12);
    }

    #[test]
    fn derivative_on_measurement_ignores_reference_rate() {
        let mut cfg = *pid(0.0, 0.0, 2.0, 10.0).config();
        cfg.derivative = Derivative::OnMeasurement;
        let mut p = Pid::new(cfg).unwrap();
        let t = p.update(
            Sample {
                value: 0.0,
                rate: 5.0,
            },
            0.0,
            1.0,
            0.001,
        );
        assert_eq!(t.d, -2.0);
    }

    #[test]
    fn deflection_loop_is_negative_feedback() {
        let cfg = ActuatorConfig::paper_prototype();
        let c = ControllerConfig::paper(&cfg, Mode::Deflection);
        let mut ctl = ActuatorController::new(&cfg, &c, 1e-3).unwrap();
        // Measured deflection above the reference: tau_m must raise q_g (which lowers q_l - q_g).
        let s = Sensors {
            deflection: 0.05,
            ..Sensors::default()
        };
        let r = References {
            motor1: Sample {
                value: 0.0,
                rate: 0.0,
            },
            motor2: Sample {
                value: 100.0,
                rate: 0.0,
            },
        };
        let (cmd, rep) = ctl.update(&s, &r);
        assert!(rep.tau_m > 0.0 && cmd.i_m1 > 0.0, "{rep:?}");
        assert!((rep.error + 0.05).abs() < 1e-15);
    }

    #[test]
    fn units_of_the_current_command() {
        let cfg = ActuatorConfig::paper_prototype();
        let mut c = ControllerConfig::paper(&cfg, Mode::Torque);
        c.motor2_mode = Motor2Mode::Off;
        let mut ctl = ActuatorController::new(&cfg, &c, 1e-3).unwrap();
        let r = References {
            motor1: Sample {
                value: 10.0,
                rate: 0.0,
            },
            ..References::default()
        };
        let (cmd, _) = ctl.update(&Sensors::default(), &r);
        assert!((cmd.i_m1 - 10.0 / (cfg.gear.ratio * cfg.motor1.torque_constant)).abs() < 1e-15);
        assert_eq!(cmd.i_m2, 0.0);
    }

    #[test]
    fn current_modes_send_the_reference_unchanged() {
        let cfg = ActuatorConfig::paper_prototype();
        let mut c = ControllerConfig::paper(&cfg, Mode::Current);
        c.motor2_mode = Motor2Mode::Current;
        let mut ctl = ActuatorController::new(&cfg, &c, 1e-3).unwrap();
        // Values whose product with kt and its inverse would not round-trip to the same bits.
        let (i1, i2) = (0.1 + 0.2, -1.0 / 3.0);
        let r = References {
            motor1: Sample {
                value: i1,
                rate: 0.0,
            },
            motor2: Sample {
                value: i2,
                rate: 0.0,
            },
        };
        let s = Sensors {
            q_g: 0.3,
            q_m2: 50.0,
            ..Sensors::default()
        };
        let (cmd, rep) = ctl.update(&s, &r);
        assert_eq!(
            (cmd.i_m1.to_bits(), cmd.i_m2.to_bits()),
            (i1.to_bits(), i2.to_bits())
        );
        // The torques reported are what the set-points stand for: N kt1 i1 at the gear output, kt2 i2.
        let nkt1 = cfg.gear.ratio * cfg.motor1.torque_constant;
        assert!((rep.tau_m - nkt1 * i1).abs() < 1e-15 * nkt1);
        assert!((rep.tau_m2 - cfg.motor2.torque_constant * i2).abs() < 1e-18);
        // No loop ran: no PID terms, no roller target, no saturation flag.
        assert_eq!(
            (rep.motor1, rep.motor2),
            (PidTerms::default(), PidTerms::default())
        );
        assert!(rep.roller_ref.is_nan() && rep.faults == Faults::NONE && rep.error == 0.0);
    }

    #[test]
    fn stiffness_reference_maps_to_the_roller_travel() {
        let cfg = ActuatorConfig::paper_prototype();
        let ctl =
            ActuatorController::new(&cfg, &ControllerConfig::paper(&cfg, Mode::Off), 1e-3).unwrap();
        let v = crate::mechanism::vsam::Vsam::new(&cfg).unwrap();
        let x = ctl.roller_for_stiffness(Sample {
            value: 200.0,
            rate: 10.0,
        });
        assert!((x.value - v.roller_for_stiffness(200.0)).abs() < 1e-15);
        let h = 1e-4;
        let fd = (v.roller_for_stiffness(200.0 + h) - v.roller_for_stiffness(200.0 - h))
            / (2.0 * h)
            * 10.0;
        assert!((x.rate - fd).abs() < 1e-9 * fd.abs());
        assert_eq!(
            ctl.roller_for_stiffness(Sample {
                value: 1e6,
                rate: 0.0
            })
            .value,
            cfg.rollers.min + ROLLER_MARGIN
        );
        assert_eq!(
            ctl.roller_for_stiffness(Sample {
                value: 1.0,
                rate: 0.0
            })
            .value,
            cfg.rollers.max - ROLLER_MARGIN
        );
    }
}
