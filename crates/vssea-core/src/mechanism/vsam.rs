//! The variable stiffness actuation mechanism (VSAM): eight leaves, two rollers on each, moved
//! along the leaves by a ball screw.
//!
//! Conventions (derived in `docs/mechanics.md`):
//! - `x_r` (m): axial roller position from the leaf clamp, `x_r = eta q_m2`, `eta = lead / 2 pi`.
//! - `q` (rad): deflection `q_l - q_g`. The spring torque `tau_s(q)` is odd in `q`, positive for
//!   positive `q`; it acts on the link as `-tau_s` and on the gear as `+tau_s`.
//! - Kinematics: a roller at radius `r` turned by `q` moves `Y = r sin q` across its leaf (the
//!   radial part `r (1 - cos q)` slides along the roller's axis and does no work). By virtual
//!   work `tau dq = n F_Y dY`, so `tau = n F_Y r cos q` (`docs/mechanics.md` section 3: the exact
//!   kinematics, not the paper's `delta cos q_l`).
//! - Axial force: the frictionless contact force is normal to the bent leaf, so each roller is
//!   pushed toward the free end by `F_n sin(phi_c)`; the ball screw turns the total axial force
//!   `F_ax` into `eta F_ax` on motor 2 (virtual work, `F dx_r = tau dq_m2`), not `r F_ax` as Eq. 10
//!   writes (`docs/mechanics.md` section 4). `motor2_torque` is the torque motor 2 must apply to hold the
//!   rollers, `-eta F_ax`: the `tau_s^dis` of Eq. 1.

use crate::config::ActuatorConfig;
use crate::error::{ConfigError, ElasticaError, Range};
use crate::mechanism::elastica::{contact_state_steps, roller_u_max, CONTACT_MAX_STEPS};
use crate::mechanism::leaf::{LeafContact, LeafSolver};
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
///
/// A uniform leaf (`leaf.profile` uniform, the default) uses the closed form of
/// `elastica::roller_contact`; any other profile the shooting solver of
/// [`leaf`](crate::mechanism::leaf), and its small-deflection quantities (zero-deflection
/// stiffness, the SDM) the profile's compliance `int_0^x (x - s)^2 / EI ds`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Vsam {
    config: ActuatorConfig,
    n: f64,
    ei: f64,
    r: f64,
    eta: f64,
    /// The shooting solver when the profile is not uniform.
    shooting: Option<LeafSolver>,
}

/// Nodes of a [`StiffnessInverse`] table.
pub const STIFFNESS_INVERSE_NODES: usize = 65;

/// The roller position for a zero-deflection stiffness over the roller travel, for a leaf
/// whose `k0(x_r) = n r^2 / C(x_r)` has no closed-form inverse (a non-uniform profile): a cubic
/// Hermite table of `ln x_r` in `ln k`, on nodes evenly spaced in `ln k` with exact slopes
/// `d ln x / d ln k = -C / (2 x D)`. Bounded lookups (no search), no allocation, `no_std`: what
/// the stiffness loop holds. Within 1e-10 of the exact inverse for a tapered leaf, 4e-9 for a
/// stepped one (whose `k0` has a jump in its third derivative at each step; `tests/leaf_profile.rs`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StiffnessInverse {
    ln_k_lo: f64,
    h: f64,
    inv_h: f64,
    /// `[ln x_r, d ln x_r / d ln k]` at node `i` (`ln k = ln_k_lo + i h`).
    node: [[f64; 2]; STIFFNESS_INVERSE_NODES],
}

impl StiffnessInverse {
    /// Roller position (m) and `d x_r / d k` (m per Nm/rad) for stiffness `k` (Nm/rad). Outside
    /// the travel's stiffness range (or for `k <= 0`), the end of the travel and a zero slope.
    #[inline]
    pub fn roller(&self, k: f64) -> (f64, f64) {
        let last = (STIFFNESS_INVERSE_NODES - 1) as f64;
        let f = if k > 0.0 {
            (libm::log(k) - self.ln_k_lo) * self.inv_h
        } else if k.is_nan() {
            k
        } else {
            0.0
        };
        let (f, inside) = if f < 0.0 {
            (0.0, false)
        } else if f > last {
            (last, false)
        } else if f >= 0.0 {
            (f, true)
        } else {
            // NaN: propagate.
            (f, false)
        };
        let i = if f >= last {
            STIFFNESS_INVERSE_NODES - 2
        } else {
            f as usize
        };
        let t = f - i as f64;
        let (a, b) = (self.node[i], self.node[i + 1]);
        let (t2, t3) = (t * t, t * t * t);
        let h = self.h;
        let ln_x = (2.0 * t3 - 3.0 * t2 + 1.0) * a[0]
            + (t3 - 2.0 * t2 + t) * h * a[1]
            + (3.0 * t2 - 2.0 * t3) * b[0]
            + (t3 - t2) * h * b[1];
        let slope = ((6.0 * t2 - 6.0 * t) * (a[0] - b[0])) * self.inv_h
            + (3.0 * t2 - 4.0 * t + 1.0) * a[1]
            + (3.0 * t2 - 2.0 * t) * b[1];
        let x = libm::exp(ln_x);
        (x, if inside { x / k * slope } else { 0.0 })
    }
}

/// The last contact of a run of [`Vsam::ldm_near`] calls: its solution (and derivatives)
/// start the next shooting solve nearby. A cache only: a result does not depend on it beyond
/// round-off (the solve converges to the same root to ~1e-15). Unused for uniform leaves.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LdmHint(Option<LeafContact>);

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
            shooting: (!config.leaf.profile.is_uniform()).then(|| LeafSolver::new(&config.leaf)),
        })
    }

    /// Whether the leaves are solved by shooting (a non-uniform profile).
    pub fn is_shooting(&self) -> bool {
        self.shooting.is_some()
    }

    /// `n r^2 / C(x)`, `C` the profile's compliance (non-uniform profiles), Nm/rad.
    fn profile_k0(&self, s: &LeafSolver, x_r: f64) -> f64 {
        self.n * self.r * self.r / s.sections().compliance(x_r).0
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
    /// (Eq. 9 at `q = 0`; the large deflection model has the same limit). For a non-uniform
    /// profile `n r^2 / C(x_r)` with `C(x) = int_0^x (x - s)^2 / EI(s) ds`.
    pub fn zero_deflection_stiffness(&self, x_r: f64) -> f64 {
        match &self.shooting {
            None => 3.0 * self.n * self.ei * self.r * self.r / (x_r * x_r * x_r),
            Some(s) => self.profile_k0(s, x_r),
        }
    }

    /// Stiffness range at zero deflection `(softest, stiffest)`, Nm/rad.
    pub fn stiffness_range(&self) -> (f64, f64) {
        let (lo, hi) = self.roller_limits();
        (
            self.zero_deflection_stiffness(hi),
            self.zero_deflection_stiffness(lo),
        )
    }

    /// Roller position whose zero-deflection stiffness is `k` (Nm/rad), m, unclamped. For a
    /// non-uniform profile, Newton on the monotone compliance (`dC/dx = 2 D > 0`), bracketed,
    /// at most 100 iterations; NaN if `k` is not positive and finite.
    pub fn roller_for_stiffness(&self, k: f64) -> f64 {
        let c = 3.0 * self.n * self.ei * self.r * self.r;
        let Some(s) = &self.shooting else {
            return libm::cbrt(c / k);
        };
        if !(k.is_finite() && k > 0.0) {
            return f64::NAN;
        }
        let target = self.n * self.r * self.r / k;
        let sec = s.sections();
        // Bracket [lo, hi] with C(lo) < target < C(hi), C(0) = 0, growing hi geometrically.
        let (mut lo, mut hi) = (0.0, libm::cbrt(c / k));
        for _ in 0..200 {
            if sec.compliance(hi).0 >= target {
                break;
            }
            lo = hi;
            hi *= 2.0;
        }
        let mut x = 0.5 * (lo + hi);
        for _ in 0..100 {
            let (cx, dx) = sec.compliance(x);
            if cx > target {
                hi = x;
            } else {
                lo = x;
            }
            let mut next = x - (cx - target) / (2.0 * dx);
            if !(next > lo && next < hi) {
                next = 0.5 * (lo + hi);
            }
            if (next - x).abs() <= 1e-15 * x || hi - lo <= 1e-15 * hi {
                return next;
            }
            x = next;
        }
        x
    }

    /// The table inverting the zero-deflection stiffness over the roller travel (any profile;
    /// uniform leaves invert in closed form, `roller_for_stiffness`).
    pub fn stiffness_inverse(&self) -> StiffnessInverse {
        let (x_lo, x_hi) = self.roller_limits();
        let (k_lo, k_hi) = (
            self.zero_deflection_stiffness(x_hi),
            self.zero_deflection_stiffness(x_lo),
        );
        let ln_k_lo = libm::log(k_lo);
        let h = (libm::log(k_hi) - ln_k_lo) / (STIFFNESS_INVERSE_NODES - 1) as f64;
        let mut node = [[0.0; 2]; STIFFNESS_INVERSE_NODES];
        for (i, n) in node.iter_mut().enumerate() {
            let x = match i {
                0 => x_hi,
                _ if i == STIFFNESS_INVERSE_NODES - 1 => x_lo,
                _ => self.roller_for_stiffness(libm::exp(ln_k_lo + i as f64 * h)),
            };
            // d ln k0 / d ln x = -x C' / C = -2 x D / C (uniform: -3).
            let dlnk = match &self.shooting {
                None => -3.0,
                Some(s) => {
                    let (c, d) = s.sections().compliance(x);
                    -2.0 * x * d / c
                }
            };
            *n = [libm::log(x), 1.0 / dlnk];
        }
        StiffnessInverse {
            ln_k_lo,
            h,
            inv_h: 1.0 / h,
            node,
        }
    }

    /// `3 n EI r^2 / x_r^3` of Eqs. 8, 9: the zero-deflection stiffness (for any profile).
    fn sdm_k0(&self, x_r: f64) -> f64 {
        match &self.shooting {
            None => 3.0 * self.n * self.ei * self.r * self.r / (x_r * x_r * x_r),
            Some(s) => self.profile_k0(s, x_r),
        }
    }

    /// Eq. 8 exactly as written (with `n` leaves for the paper's 8): `6 n E I r^2 sin(q/2) / x_r^3`, Nm.
    /// For a non-uniform profile, `2 k0(x_r) sin(q/2)` with the profile's zero-deflection
    /// stiffness `k0` (the same small-deflection beam, tip force over tip deflection).
    pub fn sdm_torque(&self, x_r: f64, q: f64) -> f64 {
        if self.shooting.is_some() {
            return 2.0 * self.sdm_k0(x_r) * sin(0.5 * q);
        }
        6.0 * self.n * self.ei * self.r * self.r * sin(0.5 * q) / (x_r * x_r * x_r)
    }

    /// Eq. 9 exactly as written (the `q` derivative of Eq. 8): `3 n E I r^2 cos(q/2) / x_r^3`, Nm/rad.
    /// Non-uniform profile: `k0(x_r) cos(q/2)`.
    pub fn sdm_stiffness(&self, x_r: f64, q: f64) -> f64 {
        if self.shooting.is_some() {
            return self.sdm_k0(x_r) * cos(0.5 * q);
        }
        3.0 * self.n * self.ei * self.r * self.r * cos(0.5 * q) / (x_r * x_r * x_r)
    }

    /// Eq. 11 divided by the lever `r`: the total axial roller force of the small deflection
    /// model, `tau_s tan(phi) / r` with `phi = F_y x_r^2 / (2 E I)`, `F_y = tau_s / (n r)`, N.
    /// Non-uniform profile: the slope of the linear cantilever at the roller,
    /// `phi = F_y int_0^x (x - s) / EI ds`.
    pub fn sdm_axial_force(&self, x_r: f64, q: f64) -> f64 {
        let tau = self.sdm_torque(x_r, q).abs();
        let phi = match &self.shooting {
            None => tau / (self.n * self.r) * x_r * x_r / (2.0 * self.ei),
            Some(s) => tau / (self.n * self.r) * s.sections().compliance(x_r).1,
        };
        tau * tan(phi) / self.r
    }

    /// Motor-2 hold torque of the small deflection model, `-eta * sdm_axial_force`, Nm
    /// (Eq. 11 with the ball-screw relation `tau = eta F` of `docs/mechanics.md` section 4 in place of
    /// the lever `r`).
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
        self.ldm_near_steps(x_r, q, &mut LdmHint::default(), &mut 0)
    }

    /// [`ldm`](Self::ldm), adding to `steps` the Carlson duplication steps of its contact
    /// solve (at most [`CONTACT_MAX_STEPS`]; a profiled leaf's shooting solve is bounded by
    /// its own iteration cap and adds none).
    pub fn ldm_steps(&self, x_r: f64, q: f64, steps: &mut u32) -> Result<LdmPoint, ElasticaError> {
        self.ldm_near_steps(x_r, q, &mut LdmHint::default(), steps)
    }

    /// [`ldm`](Self::ldm) for a run of nearby points (a map column, a scan): for a
    /// non-uniform profile the last contact in `hint` starts the shooting solve.
    pub fn ldm_near(
        &self,
        x_r: f64,
        q: f64,
        hint: &mut LdmHint,
    ) -> Result<LdmPoint, ElasticaError> {
        self.ldm_near_steps(x_r, q, hint, &mut 0)
    }

    /// [`ldm_near`](Self::ldm_near) counting the Carlson steps as [`ldm_steps`](Self::ldm_steps).
    pub fn ldm_near_steps(
        &self,
        x_r: f64,
        q: f64,
        hint: &mut LdmHint,
        steps: &mut u32,
    ) -> Result<LdmPoint, ElasticaError> {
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
        if let Some(solver) = &self.shooting {
            let c = solver.contact(x_r, r * sq, hint.0.as_ref())?;
            hint.0 = Some(c);
            let stiffness = n * r * (-sq * c.lateral + cq * cq * r * c.dlateral[1]);
            return Ok(self.finish(LdmPoint {
                torque: sign * n * r * cq * c.lateral,
                stiffness,
                dtorque_dx: sign * n * r * cq * c.dlateral[0],
                axial_force: n * c.axial,
                daxial_dq: sign * n * c.daxial[1] * r * cq,
                daxial_dx: n * c.daxial[0],
                motor2_torque: -self.eta * n * c.axial,
                lateral_force: sign * c.lateral,
                arc_length: c.arc_length,
                contact_angle: sign * c.angle,
                stress: c.max_stress,
                energy: n * c.energy,
                validity: Validity::Valid,
            }));
        }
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
        Ok(self.finish(LdmPoint {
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
            validity: Validity::Valid,
        }))
    }

    /// The point with its validity: the same limits for every profile.
    fn finish(&self, p: LdmPoint) -> LdmPoint {
        let validity = if p.arc_length > self.config.leaf.length {
            Validity::RollerOffLeaf
        } else if p.stress > self.config.leaf.yield_strength {
            Validity::Overstress
        } else if p.stiffness <= 0.0 {
            Validity::PastTorquePeak
        } else {
            Validity::Valid
        };
        LdmPoint { validity, ..p }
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
        let mut hint = LdmHint::default();
        let mut bad = |q: f64| match self.ldm_near_steps(x_r, q, &mut hint, steps) {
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
                // The limit found at `hi` (kept, not evaluated again: a shooting solve from
                // another start may round the other way exactly at the limit).
                let (mut hi, mut v_hi) = (q, v);
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    match bad(mid) {
                        Validity::Valid => lo = mid,
                        v => (hi, v_hi) = (mid, v),
                    }
                }
                return (lo, v_hi);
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
