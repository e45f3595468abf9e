//! The variable stiffness actuation mechanism (VSAM): eight leaves, two rollers on each, moved
//! along the leaves by a ball screw.
//!
//! Conventions (derived in `docs/mechanics.md`):
//! - `x_r` (m): axial roller position from the leaf clamp, `x_r = eta q_m2`, `eta = lead / 2 pi`.
//! - `q` (rad): deflection `q_l - q_g`. The spring torque `tau_s(q)` is odd in `q`, positive for
//!   positive `q`; it acts on the link as `-tau_s` and on the gear as `+tau_s`.
//! - Kinematics: a roller at radius `r` turned by `q` moves `Y = r sin q` across its leaf (the
//!   radial part `r (1 - cos q)` slides along the roller's axis and does no work). By virtual
//!   work `tau dq = n F_Y dY`, so `tau = n F_Y r cos q`.
//! - Axial force: the frictionless contact force is normal to the bent leaf, so each roller is
//!   pushed toward the free end by `F_n sin(phi_c)`; the ball screw turns the total axial force
//!   `F_ax` into `eta F_ax` on motor 2 (virtual work, `F dx_r = tau dq_m2`), not `r F_ax` as Eq. 10
//!   writes (MODEL_NOTES point 4). `motor2_torque` is the torque motor 2 must apply to hold the
//!   rollers, `-eta F_ax`: the `tau_s^dis` of Eq. 1.

use crate::config::ActuatorConfig;
use crate::error::{ConfigError, ElasticaError, Range};
use crate::mechanism::elastica::{contact_state_steps, roller_u_max, CONTACT_MAX_STEPS};
use libm::{cos, sin, tan};

/// Why a large-deflection point is outside the mechanism's safe working range.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum Validity {
    /// Inside the safe working range.
    Valid,
    /// The contact arc length exceeds the leaf length: the roller has run off the leaf end.
    RollerOffLeaf,
    /// The peak bending stress at the clamp exceeds the yield strength.
    Overstress,
    /// The stiffness `d tau / dq` is not positive: past the torque peak (snap-through).
    PastTorquePeak,
}

impl Validity {
    /// A short lowercase reason (`"valid"`, `"roller off the leaf end"`, ...).
    pub const fn reason(self) -> &'static str {
        match self {
            Validity::Valid => "valid",
            Validity::RollerOffLeaf => "roller off the leaf end",
            Validity::Overstress => "bending stress above yield",
            Validity::PastTorquePeak => "past the torque peak",
        }
    }
}

/// One point of the large deflection model at `(x_r, q)`.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct LdmPoint {
    /// Spring torque `tau_s`, Nm (odd in `q`).
    pub torque: f64,
    /// Stiffness `d tau_s / d q`, Nm/rad.
    pub stiffness: f64,
    /// `d tau_s / d x_r`, Nm/m.
    pub dtorque_dx: f64,
    /// Total axial force of the leaves on the rollers, N, positive toward the free end.
    pub axial_force: f64,
    /// `d axial_force / d q`, N/rad.
    pub daxial_dq: f64,
    /// `d axial_force / d x_r`, N/m.
    pub daxial_dx: f64,
    /// Torque motor 2 must apply to hold the rollers, `-eta axial_force`, Nm (Eq. 1's `tau_s^dis`).
    pub motor2_torque: f64,
    /// Lateral force of one leaf on its roller, N (sign of `q`).
    pub lateral_force: f64,
    /// Arc length from the clamp to the contact, m (>= `x_r`).
    pub arc_length: f64,
    /// Leaf slope at the contact, rad (sign of `q`).
    pub contact_angle: f64,
    /// Peak bending stress (at the clamp, outer fibre), Pa.
    pub stress: f64,
    /// Elastic energy stored in all leaves, J.
    pub energy: f64,
    /// Whether the point is inside the safe working range, and if not, why.
    pub validity: Validity,
}

/// The most Carlson duplication steps of one [`Vsam::safe_deflection`] call: 125 model
/// evaluations of at most [`CONTACT_MAX_STEPS`] each.
pub const SAFE_DEFLECTION_MAX_STEPS: u32 = 125 * CONTACT_MAX_STEPS;

/// The mechanism, with the constants of a validated [`ActuatorConfig`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Vsam {
    config: ActuatorConfig,
    n: f64,
    ei: f64,
    r: f64,
    eta: f64,
}

impl Vsam {
    /// Validate `config` and derive the mechanism constants.
    pub fn new(config: &ActuatorConfig) -> Result<Self, ConfigError> {
        config.validate()?;
        Ok(Vsam {
            config: *config,
            n: config.leaf.count as f64,
            ei: config.leaf_rigidity(),
            r: config.vsam.lever_radius,
            eta: config.eta(),
        })
    }

    /// The configuration this mechanism was built from.
    pub fn config(&self) -> &ActuatorConfig {
        &self.config
    }

    /// Roller travel `(min, max)`, m from the clamp (stiffest, softest).
    pub fn roller_limits(&self) -> (f64, f64) {
        (self.config.rollers.min, self.config.rollers.max)
    }

    /// Stiffness at zero deflection at roller position `x_r`: `3 n E I r^2 / x_r^3`, Nm/rad
    /// (Eq. 9 at `q = 0`; the large deflection model has the same limit).
    pub fn zero_deflection_stiffness(&self, x_r: f64) -> f64 {
        3.0 * self.n * self.ei * self.r * self.r / (x_r * x_r * x_r)
    }

    /// Stiffness range at zero deflection `(softest, stiffest)`, Nm/rad.
    pub fn stiffness_range(&self) -> (f64, f64) {
        let (lo, hi) = self.roller_limits();
        (
            self.zero_deflection_stiffness(hi),
            self.zero_deflection_stiffness(lo),
        )
    }

    /// Roller position whose zero-deflection stiffness is `k` (Nm/rad), m, unclamped.
    pub fn roller_for_stiffness(&self, k: f64) -> f64 {
        libm::cbrt(3.0 * self.n * self.ei * self.r * self.r / k)
    }

    /// Eq. 8 exactly as written (with `n` leaves for the paper's 8): `6 n E I r^2 sin(q/2) / x_r^3`, Nm.
    pub fn sdm_torque(&self, x_r: f64, q: f64) -> f64 {
        6.0 * self.n * self.ei * self.r * self.r * sin(0.5 * q) / (x_r * x_r * x_r)
    }

    /// Eq. 9 exactly as written (the `q` derivative of Eq. 8): `3 n E I r^2 cos(q/2) / x_r^3`, Nm/rad.
    pub fn sdm_stiffness(&self, x_r: f64, q: f64) -> f64 {
        3.0 * self.n * self.ei * self.r * self.r * cos(0.5 * q) / (x_r * x_r * x_r)
    }

    /// Eq. 11 divided by the lever `r`: the total axial roller force of the small deflection
    /// model, `tau_s tan(phi) / r` with `phi = F_y x_r^2 / (2 E I)`, `F_y = tau_s / (n r)`, N.
    pub fn sdm_axial_force(&self, x_r: f64, q: f64) -> f64 {
        let tau = self.sdm_torque(x_r, q).abs();
        let phi = tau / (self.n * self.r) * x_r * x_r / (2.0 * self.ei);
        tau * tan(phi) / self.r
    }

    /// Motor-2 hold torque of the small deflection model, `-eta * sdm_axial_force`, Nm
    /// (Eq. 11 with the ball-screw relation of MODEL_NOTES point 4 in place of the lever `r`).
    pub fn sdm_motor2_torque(&self, x_r: f64, q: f64) -> f64 {
        -self.eta * self.sdm_axial_force(x_r, q)
    }

    /// Eq. 11 exactly as written (lever `r`), Nm: kept for comparison with the paper's Fig. 8.
    pub fn sdm_motor2_torque_eq11(&self, x_r: f64, q: f64) -> f64 {
        self.sdm_axial_force(x_r, q) * self.r
    }

    /// The large deflection model at roller position `x_r` (m) and deflection `q` (rad).
    ///
    /// Fails if `|q| >= pi/2`, if `x_r` is not on the leaf (`[leaf.thickness, leaf.length]`:
    /// closer to the clamp than the leaf is thick the slender-beam model does not hold), or if
    /// the leaf cannot hold the roller's lateral offset on the primary branch
    /// (`r sin|q| / x_r >= roller_u_max()`).
    pub fn ldm(&self, x_r: f64, q: f64) -> Result<LdmPoint, ElasticaError> {
        self.ldm_steps(x_r, q, &mut 0)
    }

    /// [`ldm`](Self::ldm), adding to `steps` the Carlson duplication steps of its contact
    /// solve (at most [`CONTACT_MAX_STEPS`]).
    pub fn ldm_steps(&self, x_r: f64, q: f64, steps: &mut u32) -> Result<LdmPoint, ElasticaError> {
        let half_pi = core::f64::consts::FRAC_PI_2;
        let q_range = Range::open(-half_pi, half_pi);
        if !q_range.contains(q) {
            return Err(ElasticaError::OutOfRange {
                name: "q",
                value: q,
                range: q_range,
            });
        }
        // The roller must sit on the leaf, a slender beam between it and the clamp.
        let leaf = &self.config.leaf;
        let x_range = Range::closed(leaf.thickness, leaf.length);
        if !x_range.contains(x_r) {
            return Err(ElasticaError::OutOfRange {
                name: "x_r",
                value: x_r,
                range: x_range,
            });
        }
        let (n, ei, r) = (self.n, self.ei, self.r);
        let sign = if q < 0.0 { -1.0 } else { 1.0 };
        let (sq, cq) = (sin(q.abs()), cos(q));
        let u = r * sq / x_r;
        let u_range = Range::closed_open(0.0, roller_u_max());
        if !u_range.contains(u) {
            return Err(ElasticaError::OutOfRange {
                name: "r sin|q| / x_r",
                value: u,
                range: u_range,
            });
        }
        let st = contact_state_steps(u, steps)?;
        let (x2, x3) = (x_r * x_r, x_r * x_r * x_r);
        let f_y = ei / x2 * st.lateral;
        let torque = sign * n * r * cq * f_y;
        let stiffness = n * r * (-sq * f_y + cq * cq * r * ei / x3 * st.dlateral_du);
        let dtorque_dx = -sign * n * r * cq * ei / x3 * (2.0 * st.lateral + u * st.dlateral_du);
        let axial_force = n * ei / x2 * st.axial;
        let daxial_dq = sign * n * ei / x3 * st.daxial_du * r * cq;
        let daxial_dx = -n * ei / x3 * (2.0 * st.axial + u * st.daxial_du);
        let arc_length = st.contact.arc_length * x_r;
        let stress = self.config.leaf.youngs_modulus * self.config.leaf.thickness * st.clamp_moment
            / (2.0 * x_r);
        let validity = if arc_length > self.config.leaf.length {
            Validity::RollerOffLeaf
        } else if stress > self.config.leaf.yield_strength {
            Validity::Overstress
        } else if stiffness <= 0.0 {
            Validity::PastTorquePeak
        } else {
            Validity::Valid
        };
        Ok(LdmPoint {
            torque,
            stiffness,
            dtorque_dx,
            axial_force,
            daxial_dq,
            daxial_dx,
            motor2_torque: -self.eta * axial_force,
            lateral_force: sign * f_y,
            arc_length,
            contact_angle: sign * st.contact.angle,
            stress,
            energy: n * ei / x_r * st.energy,
            validity,
        })
    }

    /// The largest deflection `q_safe` (rad) such that every `|q| <= q_safe` is valid at `x_r`,
    /// capped at the deflection hard stop, and the limit that binds there. A roller position
    /// where the model fails (not finite, `<= 0`) has no safe deflection: `(0, PastTorquePeak)`.
    pub fn safe_deflection(&self, x_r: f64) -> (f64, Validity) {
        self.safe_deflection_steps(x_r, &mut 0)
    }

    /// [`safe_deflection`](Self::safe_deflection), adding to `steps` the Carlson duplication
    /// steps spent: at most [`SAFE_DEFLECTION_MAX_STEPS`] (a fixed scan of 64 points, then 60
    /// bisections: 125 model evaluations at most).
    pub fn safe_deflection_steps(&self, x_r: f64, steps: &mut u32) -> (f64, Validity) {
        let cap = self.config.vsam.deflection_limit;
        let mut bad = |q: f64| match self.ldm_steps(x_r, q, steps) {
            Ok(p) => p.validity,
            Err(_) => Validity::PastTorquePeak,
        };
        // Each limit is crossed once on the primary branch; scan coarsely, then bisect.
        let n_scan = 64;
        let mut lo = 0.0;
        for i in 1..=n_scan {
            let q = cap * i as f64 / n_scan as f64;
            let v = bad(q);
            if v != Validity::Valid {
                let mut hi = q;
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    if bad(mid) == Validity::Valid {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                return (lo, bad(hi));
            }
            lo = q;
        }
        (cap, Validity::Valid)
    }

    /// Ball-screw transmission `eta`, m/rad.
    pub fn eta(&self) -> f64 {
        self.eta
    }

    /// Elementwise [`ldm`](Self::ldm) over slices of one length; on failure, the index of the
    /// first bad point and its error.
    pub fn ldm_into(
        &self,
        x_r: &[f64],
        q: &[f64],
        out: &mut [LdmPoint],
    ) -> Result<(), (usize, ElasticaError)> {
        assert!(
            x_r.len() == q.len() && q.len() == out.len(),
            "ldm_into: slice lengths differ"
        );
        for (i, o) in out.iter_mut().enumerate() {
            *o = self.ldm(x_r[i], q[i]).map_err(|e| (i, e))?;
        }
        Ok(())
    }

    /// Elementwise small deflection model: `(torque, stiffness, axial force, motor-2 torque)`.
    pub fn sdm_into(&self, x_r: &[f64], q: &[f64], out: &mut [[f64; 4]]) {
        assert!(
            x_r.len() == q.len() && q.len() == out.len(),
            "sdm_into: slice lengths differ"
        );
        for (i, o) in out.iter_mut().enumerate() {
            let (x, q) = (x_r[i], q[i]);
            *o = [
                self.sdm_torque(x, q),
                self.sdm_stiffness(x, q),
                self.sdm_axial_force(x, q),
                self.sdm_motor2_torque(x, q),
            ];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vsam() -> Vsam {
        Vsam::new(&ActuatorConfig::paper_prototype()).unwrap()
    }

    #[test]
    fn prototype_stiffness_range_matches_paper() {
        let (soft, stiff) = vsam().stiffness_range();
        assert!((soft / 21.0 - 1.0).abs() < 0.01, "{soft}");
        assert!((stiff / 985.0 - 1.0).abs() < 0.01, "{stiff}");
    }

    #[test]
    fn ldm_reduces_to_sdm_at_small_deflection() {
        let v = vsam();
        let (lo, hi) = v.roller_limits();
        for i in 0..=20 {
            let x = lo + (hi - lo) * i as f64 / 20.0;
            let p = v.ldm(x, 1e-4).unwrap();
            let t = v.sdm_torque(x, 1e-4);
            let k = v.sdm_stiffness(x, 1e-4);
            assert!(
                (p.torque / t - 1.0).abs() < 1e-6,
                "{x}: {} vs {t}",
                p.torque
            );
            assert!(
                (p.stiffness / k - 1.0).abs() < 1e-6,
                "{x}: {} vs {k}",
                p.stiffness
            );
            let a = v.sdm_axial_force(x, 1e-4);
            assert!(
                (p.axial_force / a - 1.0).abs() < 1e-4,
                "{x}: {} vs {a}",
                p.axial_force
            );
        }
    }

    #[test]
    fn derivatives_match_central_differences() {
        let v = vsam();
        for &(x, q) in &[(0.03, 0.02), (0.05, 0.2), (0.085, 0.43), (0.025, -0.05)] {
            let p = v.ldm(x, q).unwrap();
            let hq = 1e-6;
            let hx = 1e-7;
            let dq = |f: fn(&LdmPoint) -> f64| {
                (f(&v.ldm(x, q + hq).unwrap()) - f(&v.ldm(x, q - hq).unwrap())) / (2.0 * hq)
            };
            let dx = |f: fn(&LdmPoint) -> f64| {
                (f(&v.ldm(x + hx, q).unwrap()) - f(&v.ldm(x - hx, q).unwrap())) / (2.0 * hx)
            };
            let close = |a: f64, b: f64| (a - b).abs() <= 1e-6 * (a.abs() + b.abs()) + 1e-9;
            assert!(
                close(p.stiffness, dq(|p| p.torque)),
                "k {} {}",
                p.stiffness,
                dq(|p| p.torque)
            );
            assert!(
                close(p.dtorque_dx, dx(|p| p.torque)),
                "tx {} {}",
                p.dtorque_dx,
                dx(|p| p.torque)
            );
            assert!(close(p.daxial_dq, dq(|p| p.axial_force)), "aq");
            assert!(
                close(p.daxial_dx, dx(|p| p.axial_force)),
                "ax {} {}",
                p.daxial_dx,
                dx(|p| p.axial_force)
            );
            // The torque is the derivative of the stored energy (virtual work, conservative spring).
            assert!(
                close(p.torque, dq(|p| p.energy)),
                "energy {} {}",
                p.torque,
                dq(|p| p.energy)
            );
            // Axial force = -dU/dx_r at fixed q (the leaves push the rollers toward the free end).
            assert!(
                close(p.axial_force, -dx(|p| p.energy)),
                "axial/energy {} {}",
                p.axial_force,
                -dx(|p| p.energy)
            );
        }
    }
}
