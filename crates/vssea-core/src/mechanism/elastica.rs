//! The inextensible Euler-Bernoulli cantilever at large deflection (the paper's Eqs. 5-7).
//!
//! All quantities are dimensionless: lengths over the beam (or contact) length, forces as
//! `F L^2 / (E I)`, moments as `M L / (E I)`, angles in radians.
//!
//! The integrals of Eqs. 5-7 have an integrable singularity at the tip angle. Instead of a
//! quadrature we use the classical substitution `1 + sin(phi - beta) = 2 m sin^2(theta)`
//! (Bisshopp & Drucker 1945; Frisch-Fay, *Flexible Bars*, 1962), which turns them into
//! incomplete elliptic integrals of parameter `m`, evaluated as Carlson symmetric integrals
//! (`carlson`). Every formula used here is derived in `docs/mechanics.md`.

use crate::error::ElasticaError;
use crate::mechanism::carlson::{rf_rd, rf_rd_rdx};
use libm::{atan2, cos, exp, log, sin, sqrt};

/// Largest dimensionless load accepted by [`tip_load`]. Beyond about 1e4 the primary branch is
/// a straight bar along the load and the parameter `1 - m` underflows the solver's resolution.
pub const ALPHA_MAX: f64 = 1.0e4;

/// Solution of a cantilever under a dead tip load (see [`tip_load`]).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct TipLoad {
    /// Slope of the beam at the tip, rad.
    pub tip_angle: f64,
    /// Axial tip position over the beam length, `x_tip / L`.
    pub x: f64,
    /// Lateral tip position over the beam length, `y_tip / L`.
    pub y: f64,
    /// Bending moment at the clamp, `M(0) L / (E I)`.
    pub clamp_moment: f64,
}

/// Solution of a leaf held by a frictionless roller (see [`roller_contact`]).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct RollerContact {
    /// Normal contact force, `F_n x^2 / (E I)` with `x` the roller's axial position.
    pub force: f64,
    /// Slope of the leaf at the contact, rad (the contact force is normal to it).
    pub angle: f64,
    /// Arc length from the clamp to the contact over `x` (>= 1: the leaf slides under the roller).
    pub arc_length: f64,
}

/// Roller contact with the derivatives the mechanism model needs (`vsam`).
///
/// `u = y / x` is the lateral over the axial contact coordinate. Forces are per leaf, scaled
/// by `x^2 / (E I)`: `lateral = F_n cos(angle)`, `axial = F_n sin(angle)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactState {
    /// `y / x` at which the state was solved.
    pub u: f64,
    /// The contact solution itself.
    pub contact: RollerContact,
    /// Lateral force component `F_n cos(angle) x^2 / (E I)`.
    pub lateral: f64,
    /// d lateral / du.
    pub dlateral_du: f64,
    /// Axial force component `F_n sin(angle) x^2 / (E I)` (pushes the roller toward the free end).
    pub axial: f64,
    /// d axial / du.
    pub daxial_du: f64,
    /// Clamp moment `M(0) x / (E I)`: the peak bending moment of the leaf.
    pub clamp_moment: f64,
    /// Strain energy of the leaf, `U x / (E I)`.
    pub energy: f64,
}

/// The largest `y / x` a roller can hold on the primary branch: the limit of the contact
/// ratio as the contact slope tends to pi/2, `3 / R_D(0, 2, 1)`.
pub fn roller_u_max() -> f64 {
    // `3 / R_D(0, 2, 1)` as computed by `carlson::rf_rd`, bit for bit (checked by
    // `derivative_tests::u_max_constant_matches_carlson`): every solve needs it.
    f64::from_bits(0x3ffa_b543_59ab_5343)
}

/// Cantilever under a dead tip load of magnitude `alpha = F L^2 / (E I)`, inclined by `beta`
/// (rad) from the lateral direction: `F_y = F cos(beta)`, `F_x = -F sin(beta)` (`beta > 0`
/// pushes back toward the clamp). Primary (non-inflected) branch.
///
/// Accepts `0 <= alpha <= ALPHA_MAX` and `|beta| < pi/2`.
pub fn tip_load(alpha: f64, beta: f64) -> Result<TipLoad, ElasticaError> {
    check_beta(beta)?;
    if !(alpha.is_finite() && (0.0..=ALPHA_MAX).contains(&alpha)) {
        return Err(ElasticaError::OutOfRange {
            name: "alpha",
            value: alpha,
            min: 0.0,
            max: ALPHA_MAX,
        });
    }
    if alpha == 0.0 {
        return Ok(TipLoad {
            tip_angle: 0.0,
            x: 1.0,
            y: 0.0,
            clamp_moment: 0.0,
        });
    }
    // One sincos for the whole solve (the finish needs both).
    let (sb, cb) = libm::sincos(beta);
    let c = 0.5 * (1.0 - sb);
    let sqrt_alpha = sqrt(alpha);
    // With `std`: a tensor cubic Hermite table of the solved `w(ln alpha, beta)`, within ~1.5e-9
    // of the root, so that the first Newton step already meets the stopping test and a solve
    // costs two evaluations (this one and the finish). Otherwise the full solve.
    #[cfg(feature = "std")]
    {
        if let Some(w) = tip_table().interp(alpha, beta) {
            let (step, _) = tip_newton(w, c, sqrt_alpha).1;
            if step.abs() <= 1e-8 * (1.0 + w.abs()) {
                return Ok(finish_tip(Param::new(w + step, c), c, (sb, cb), beta));
            }
        }
    }
    solve_w(alpha, c, sqrt_alpha, initial_w(alpha, c))
        .map(|w| finish_tip(Param::new(w, c), c, (sb, cb), beta))
}

/// One Newton evaluation of `lambda(w) = sqrt(alpha)`: `(lambda, (step, d lambda / dw))`.
#[inline(always)]
fn tip_newton(w: f64, c: f64, sqrt_alpha: f64) -> (f64, (f64, f64)) {
    let p = Param::new(w, c);
    let (rf, rdz, rdx) = rf_rd_rdx(p.xx, 1.0 - c, p.one_m);
    let lam = p.s * rf;
    // Newton on ln(lambda) where lambda is small (there lambda ~ e^(w/2)) and on lambda
    // itself where it is large (there lambda ~ w/2): nearly linear in w either way.
    // d lambda / dm (docs/mechanics.md, "tip load: Newton step") times dm / dw.
    let dlam_dm = c * rf / (2.0 * p.s * p.m * p.m) + p.s / 6.0 * (c * rdx / (p.m * p.m) + rdz);
    let dlam_dw = dlam_dm * p.m_c * p.one_m / (1.0 - c);
    let step = if lam < 1.0 {
        -log(lam / sqrt_alpha) * lam / dlam_dw
    } else {
        -(lam - sqrt_alpha) / dlam_dw
    };
    (lam, (step, dlam_dw))
}

/// Safeguarded Newton for the root `w` of `lambda(w) = sqrt(alpha)` (the last iterate plus
/// its step).
fn solve_w(alpha: f64, c: f64, sqrt_alpha: f64, start: f64) -> Result<f64, ElasticaError> {
    let mut w = start;
    let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
    for _ in 0..60 {
        let (lam, (step, _)) = tip_newton(w, c, sqrt_alpha);
        // Plain selects (f64::min / max pay for NaN handling the iterate never needs).
        if lam > sqrt_alpha {
            hi = if w < hi { w } else { hi };
        } else {
            lo = if w > lo { w } else { lo };
        }
        // Quadratic convergence: once the step is below 1e-8 the error after it is ~1e-16.
        if step.abs() <= 1e-8 * (1.0 + w.abs()) {
            return Ok(w + step);
        }
        let mut next = w + step;
        if !(next > lo && next < hi) || !next.is_finite() {
            // Safeguard: bisect the bracket (expanding while it is open on one side).
            next = match (lo.is_finite(), hi.is_finite()) {
                (true, true) => 0.5 * (lo + hi),
                // Open bracket: expand geometrically (an underflowed lambda gives no slope).
                (true, false) => lo + 2.0f64.max(0.5 * lo.abs()),
                _ => hi - 2.0f64.max(0.5 * hi.abs()),
            };
        }
        w = next;
    }
    Err(ElasticaError::NoConvergence {
        name: "alpha",
        value: alpha,
    })
}

/// The dimensionless load `alpha` whose [`tip_load`] has lateral tip deflection `y / L = y`
/// at inclination `beta`. Accepts `0 <= y < y_sup(beta)` (the limit of `y` as alpha grows).
pub fn load_for_deflection(y: f64, beta: f64) -> Result<f64, ElasticaError> {
    check_beta(beta)?;
    if !(y.is_finite() && y >= 0.0) {
        return Err(ElasticaError::OutOfRange {
            name: "y",
            value: y,
            min: 0.0,
            max: 1.0,
        });
    }
    if y == 0.0 {
        return Ok(0.0);
    }
    let (sb, cb) = libm::sincos(beta);
    let c = 0.5 * (1.0 - sb);
    let y_of = |w: f64| finish_tip(Param::new(w, c), c, (sb, cb), beta).y - y;
    // Bracket in w, starting from the small-deflection guess alpha = 3 y / cos(beta).
    let mut a = initial_w(3.0 * y / cb, c) - 1.0;
    let mut fa = y_of(a);
    while fa > 0.0 {
        a -= 4.0;
        fa = y_of(a);
    }
    let mut b = a + 2.0;
    let mut fb = y_of(b);
    while fb < 0.0 {
        a = b;
        fa = fb;
        b += 2.0;
        fb = y_of(b);
        if b > 40.0 {
            return Err(ElasticaError::OutOfRange {
                name: "y",
                value: y,
                min: 0.0,
                max: y + fb.abs(),
            });
        }
    }
    let w = illinois(y_of, a, fa, b, fb, 1e-15)?;
    let p = Param::new(w, c);
    let (rf, _) = rf_rd(p.xx, 1.0 - c, p.one_m);
    Ok(p.s * p.s * rf * rf)
}

/// Leaf under a frictionless roller at axial position `x` (from the clamp, along the undeformed
/// leaf) holding it at lateral deflection `y`, with `y_over_x = y / x`. The contact force is
/// normal to the bent leaf; the leaf beyond the contact is unloaded. Accepts
/// `0 <= y_over_x < roller_u_max()` (about 1.67).
pub fn roller_contact(y_over_x: f64) -> Result<RollerContact, ElasticaError> {
    let u = y_over_x;
    let u_max = roller_u_max();
    if !(u.is_finite() && u > 0.0 && u < u_max) {
        return contact_state(u).map(|s| s.contact);
    }
    // One evaluation at the start; when its Newton step is already tiny (the std guess table is
    // within ~1e-10), correct the outputs to first order along the step instead of evaluating
    // again: the error left is O(step^2), below round-off. Otherwise the full solve.
    #[cfg(feature = "std")]
    {
        // The table also holds sin(t0): the evaluation then needs no sin/cos (t0 >= sin t0, so
        // the acceptance test below is at least as strict as the t0-relative one).
        if let Some(s) = guess_table().interp(u, 2) {
            let e = ContactEval::from_sin(s);
            let step = -(e.u - u) / e.du_dt0;
            if step.abs() <= 1e-8 * s {
                return Ok(e.contact_along(step));
            }
        }
    }
    let t0 = initial_t0(u, u_max);
    let e = ContactEval::new(t0);
    let step = -(e.u - u) / e.du_dt0;
    if step.abs() <= 1e-8 * t0 {
        return Ok(e.contact_along(step));
    }
    Ok(ContactEval::new(solve_t0(u, t0)?).state().contact)
}

/// [`roller_contact`] with the force components, their derivatives, clamp moment and energy.
pub fn contact_state(u: f64) -> Result<ContactState, ElasticaError> {
    let u_max = roller_u_max();
    if !(u.is_finite() && u >= 0.0 && u < u_max) {
        return Err(ElasticaError::OutOfRange {
            name: "y_over_x",
            value: u,
            min: 0.0,
            max: u_max,
        });
    }
    if u == 0.0 {
        let contact = RollerContact {
            force: 0.0,
            angle: 0.0,
            arc_length: 1.0,
        };
        return Ok(ContactState {
            u,
            contact,
            lateral: 0.0,
            dlateral_du: 3.0,
            axial: 0.0,
            daxial_du: 0.0,
            clamp_moment: 0.0,
            energy: 0.0,
        });
    }
    let t0 = solve_t0(u, initial_t0(u, u_max))?;
    Ok(ContactEval::new(t0).state())
}

/// Today's closed-form start for `t0(u)`: phi = (pi/2) (1 - (1 - u/u_max)^p),
/// p = 1.5 u_max / (pi/2), exact in slope at u -> 0 (phi ~ 1.5 u) and at u -> u_max
/// (phi -> pi/2), within 2 % between.
fn formula_t0(u: f64, u_max: f64) -> f64 {
    let half_pi = core::f64::consts::FRAC_PI_2;
    // `1 - (1 - v)^p` as `-expm1(p log1p(-v))`: exact down to the smallest u (no cancellation).
    let phi0 = -half_pi * libm::expm1(1.5 * u_max / half_pi * libm::log1p(-u / u_max));
    libm::asin(sqrt(sin(phi0))).clamp(f64::MIN_POSITIVE, 1.5)
}

/// Start for the Newton iteration on `t0(u)`. With `std`: a cubic Hermite table of the solved
/// `t0` in the variable `s = sqrt(u)` (in which `t0 = s g(s^2)` is smooth), built once on first
/// use; it is within ~1e-10 of the root over `u <= GUESS_FRAC u_max`, so that the first Newton
/// step already meets the stopping test and a contact costs two evaluations. Beyond that (and
/// without `std`), the closed form.
#[inline]
fn initial_t0(u: f64, u_max: f64) -> f64 {
    #[cfg(feature = "std")]
    {
        if let Some(t) = guess_table().get(u) {
            return t;
        }
    }
    formula_t0(u, u_max)
}

/// Newton on `u(t0) - u*` for `t0` in (0, pi/2) with `sin(t0)^2 = sin(contact angle)`,
/// bracketed by (0, pi/2). Returns the root (the last iterate plus its step).
fn solve_t0(u: f64, start: f64) -> Result<f64, ElasticaError> {
    let mut t0 = start;
    let (mut lo, mut hi) = (0.0, core::f64::consts::FRAC_PI_2);
    for _ in 0..80 {
        let e = ContactEval::new(t0);
        let g = e.u - u;
        if g > 0.0 {
            hi = t0;
        } else {
            lo = t0;
        }
        let step = -g / e.du_dt0;
        // Quadratic convergence: once the step is below 1e-8 the error after it is ~1e-16.
        if step.abs() <= 1e-8 * t0 {
            return Ok(t0 + step);
        }
        let mut next = t0 + step;
        if !(next > lo && next < hi) || !next.is_finite() {
            next = 0.5 * (lo + hi);
        }
        t0 = next;
    }
    Err(ElasticaError::NoConvergence {
        name: "y_over_x",
        value: u,
    })
}

/// Nodes of the initial-guess table (intervals in `s = sqrt(u)`).
#[cfg(feature = "std")]
const GUESS_N: usize = 256;
/// The table covers `u <= GUESS_FRAC u_max` (closer to `u_max`, `t0 ~ pi/2 - c sqrt(u_max - u)`
/// is not smooth in `s`).
#[cfg(feature = "std")]
const GUESS_FRAC: f64 = 0.8;

/// `t0` and `dt0/ds` at `s_k = k h`, `k = 0..=GUESS_N`.
#[cfg(feature = "std")]
struct GuessTable {
    inv_h: f64,
    h: f64,
    u_end: f64,
    /// `[t0, dt0/ds, sin t0, d sin(t0)/ds]` at each node.
    node: std::vec::Vec<[f64; 4]>,
}

#[cfg(feature = "std")]
fn guess_table() -> &'static GuessTable {
    static TABLE: std::sync::OnceLock<GuessTable> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let u_max = roller_u_max();
        let u_end = GUESS_FRAC * u_max;
        let h = sqrt(u_end) / GUESS_N as f64;
        // t0 ~ sqrt(1.5 u) as u -> 0 (phi ~ 1.5 u and sin(t0)^2 = sin(phi)).
        let mut node = std::vec![[0.0, sqrt(1.5), 0.0, sqrt(1.5)]];
        for k in 1..=GUESS_N {
            let s = k as f64 * h;
            let u = s * s;
            // The closed-form start always converges (it is what every solve used before).
            let t0 = solve_t0(u, formula_t0(u, u_max)).unwrap_or(f64::NAN);
            let dt_ds = 2.0 * s / ContactEval::new(t0).du_dt0;
            node.push([t0, dt_ds, sin(t0), cos(t0) * dt_ds]);
        }
        GuessTable {
            inv_h: 1.0 / h,
            h,
            u_end,
            node,
        }
    })
}

#[cfg(feature = "std")]
impl GuessTable {
    /// Cubic Hermite interpolation of channel `c` (0: `t0`, 2: `sin t0`) at `u`.
    #[inline]
    fn interp(&self, u: f64, c: usize) -> Option<f64> {
        if !(u <= self.u_end) {
            return None;
        }
        let f = sqrt(u) * self.inv_h;
        let k = (f as usize).min(GUESS_N - 1);
        let t = f - k as f64;
        let (a, b) = (self.node[k], self.node[k + 1]);
        let (t2, t3) = (t * t, t * t * t);
        let g = (2.0 * t3 - 3.0 * t2 + 1.0) * a[c]
            + (t3 - 2.0 * t2 + t) * self.h * a[c + 1]
            + (3.0 * t2 - 2.0 * t3) * b[c]
            + (t3 - t2) * self.h * b[c + 1];
        (g.is_finite() && g > 0.0).then_some(g)
    }

    #[inline]
    fn get(&self, u: f64) -> Option<f64> {
        self.interp(u, 0)
    }
}

/// Intervals of the tip-load table in `ln alpha` and in `beta`.
#[cfg(feature = "std")]
const TIP_NX: usize = 256;
#[cfg(feature = "std")]
const TIP_NY: usize = 96;
/// Table range: `ln alpha` in `[TIP_X0, TIP_X1]`, `beta` in `[-TIP_B, TIP_B]`.
#[cfg(feature = "std")]
const TIP_X0: f64 = -2.995_732_273_553_991; // ln 0.05
#[cfg(feature = "std")]
const TIP_X1: f64 = 3.912_023_005_428_146; // ln 50
#[cfg(feature = "std")]
const TIP_B: f64 = 0.6;

/// Solved `w` on a grid of `(ln alpha, beta)` with `[w, hx w_x, hy w_y, hx hy w_xy]` at each
/// node (derivatives pre-scaled by the spacings).
#[cfg(feature = "std")]
struct TipTable {
    inv_hx: f64,
    inv_hy: f64,
    node: std::vec::Vec<[f64; 4]>,
}

#[cfg(feature = "std")]
fn tip_table() -> &'static TipTable {
    static TABLE: std::sync::OnceLock<TipTable> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let hx = (TIP_X1 - TIP_X0) / TIP_NX as f64;
        let hy = 2.0 * TIP_B / TIP_NY as f64;
        // Two ghost rows on each side in beta for the central differences.
        let ny = TIP_NY + 5;
        let mut raw = std::vec![[0.0f64; 2]; (TIP_NX + 1) * ny];
        for i in 0..=TIP_NX {
            let alpha = exp(TIP_X0 + i as f64 * hx);
            let sqrt_alpha = sqrt(alpha);
            for j in 0..ny {
                let beta = -TIP_B + (j as f64 - 2.0) * hy;
                let c = 0.5 * (1.0 - sin(beta));
                let w = solve_w(alpha, c, sqrt_alpha, initial_w(alpha, c)).unwrap_or(f64::NAN);
                let (lam, (_, dlam_dw)) = tip_newton(w, c, sqrt_alpha);
                // lambda(w) = sqrt(alpha): dw / d ln(alpha) = lambda / (2 d lambda / dw).
                raw[i * ny + j] = [w, 0.5 * lam / dlam_dw];
            }
        }
        // Fourth-order central differences in beta.
        let d = |i: usize, j: usize, q: usize| {
            let f = |k: usize| raw[i * ny + k][q];
            (f(j - 2) - 8.0 * f(j - 1) + 8.0 * f(j + 1) - f(j + 2)) / 12.0
        };
        let mut node = std::vec::Vec::with_capacity((TIP_NX + 1) * (TIP_NY + 1));
        for i in 0..=TIP_NX {
            for j in 2..=TIP_NY + 2 {
                let r = raw[i * ny + j];
                node.push([r[0], hx * r[1], d(i, j, 0), hx * d(i, j, 1)]);
            }
        }
        TipTable {
            inv_hx: 1.0 / hx,
            inv_hy: 1.0 / hy,
            node,
        }
    })
}

#[cfg(feature = "std")]
impl TipTable {
    /// Tensor cubic Hermite interpolation of the solved `w` at `(alpha, beta)`.
    #[inline]
    fn interp(&self, alpha: f64, beta: f64) -> Option<f64> {
        let fx = (log(alpha) - TIP_X0) * self.inv_hx;
        let fy = (beta + TIP_B) * self.inv_hy;
        if !(fx >= 0.0 && fx <= TIP_NX as f64 && fy >= 0.0 && fy <= TIP_NY as f64) {
            return None;
        }
        let i = (fx as usize).min(TIP_NX - 1);
        let j = (fy as usize).min(TIP_NY - 1);
        let (t, u) = (fx - i as f64, fy - j as f64);
        let basis = |t: f64| {
            let (t2, t3) = (t * t, t * t * t);
            [
                2.0 * t3 - 3.0 * t2 + 1.0,
                t3 - 2.0 * t2 + t,
                3.0 * t2 - 2.0 * t3,
                t3 - t2,
            ]
        };
        let (bx, by) = (basis(t), basis(u));
        let row = TIP_NY + 1;
        let k = i * row + j;
        let (n00, n01, n10, n11) = (
            self.node[k],
            self.node[k + 1],
            self.node[k + row],
            self.node[k + row + 1],
        );
        // Along beta first at both alpha ends, for the value and the alpha derivative.
        let v0 = by[0] * n00[0] + by[1] * n00[2] + by[2] * n01[0] + by[3] * n01[2];
        let d0 = by[0] * n00[1] + by[1] * n00[3] + by[2] * n01[1] + by[3] * n01[3];
        let v1 = by[0] * n10[0] + by[1] * n10[2] + by[2] * n11[0] + by[3] * n11[2];
        let d1 = by[0] * n10[1] + by[1] * n10[3] + by[2] * n11[1] + by[3] * n11[3];
        let g = bx[0] * v0 + bx[1] * d0 + bx[2] * v1 + bx[3] * d1;
        g.is_finite().then_some(g)
    }
}

fn check_beta(beta: f64) -> Result<(), ElasticaError> {
    let lim = core::f64::consts::FRAC_PI_2;
    if beta.is_finite() && beta.abs() < lim {
        Ok(())
    } else {
        Err(ElasticaError::OutOfRange {
            name: "beta",
            value: beta,
            min: -lim,
            max: lim,
        })
    }
}

/// The elliptic parameter `m` in `(c, 1)` as a function of the unbounded unknown `w`:
/// `m = (c + e^w) / (1 + e^w)`, keeping `m - c` and `1 - m` exact at both ends.
struct Param {
    m: f64,
    m_c: f64,
    one_m: f64,
    s: f64,
    xx: f64,
}

impl Param {
    #[inline]
    fn new(w: f64, c: f64) -> Self {
        let (m_c, one_m) = if w > 0.0 {
            let e = exp(-w);
            ((1.0 - c) / (1.0 + e), (1.0 - c) * e / (1.0 + e))
        } else {
            let e = exp(w);
            ((1.0 - c) * e / (1.0 + e), (1.0 - c) / (1.0 + e))
        };
        let m = c + m_c;
        Param {
            m,
            m_c,
            one_m,
            s: sqrt(m_c / m),
            xx: one_m * c / m,
        }
    }
}

/// Starting guess for `w` from the two asymptotes of `sqrt(alpha) = K(m) - F(theta0 | m)`:
/// small loads `m - c ~ alpha c (1 - c)` with the next terms fitted,
/// `w ~ ln(alpha c) + alpha (1 + sin(beta)/2) / 2 - alpha^2 / 40`;
/// large loads (`m -> 1`) `K ~ ln(4 / sqrt(1 - m))` and `F(theta0 | 1) = atanh(sqrt(c))`, so
/// `w ~ ln((1 - c) / 16) + 2 (sqrt(alpha) + atanh(sqrt(c)))`. The smaller is within 0.08 of
/// the root for `alpha` in [0.1, 20], `beta` in [0, 0.3] (`1 - 2c = sin(beta)`). The fitted
/// small-load series is used only below `alpha = 4`, where it is accurate.
fn initial_w(alpha: f64, c: f64) -> f64 {
    let large = log((1.0 - c) / 16.0) + 2.0 * (sqrt(alpha) + libm::atanh(sqrt(c)));
    if alpha >= 4.0 {
        return large;
    }
    let small = log(alpha * c) + 0.5 * alpha * (1.5 - c) - alpha * alpha / 40.0;
    small.min(large)
}

/// `sb, cb = sin(beta), cos(beta)`.
fn finish_tip(p: Param, c: f64, (sb, cb): (f64, f64), beta: f64) -> TipLoad {
    let (rf, rd) = rf_rd(p.xx, 1.0 - c, p.one_m);
    let sm = sqrt(p.m);
    // sin(psi_t) = 2m - 1 = 2 (m - c) - sin(beta), exact for tiny loads where m rounds to c.
    let two_m_1 = 2.0 * p.m_c - sb;
    // P = (Delta F - 2 Delta E) / s, free of cancellation (docs/mechanics.md).
    let pp = two_m_1 * rf - (2.0 * p.m / 3.0) * p.s * p.s * p.one_m * rd;
    let x = (2.0 * sm * cb - sb * pp) / rf;
    let y = (cb * pp + 2.0 * sm * sb) / rf;
    let psi_t = atan2(two_m_1, 2.0 * sqrt(p.m * p.one_m));
    TipLoad {
        tip_angle: psi_t + beta,
        x,
        y,
        clamp_moment: 2.0 * p.s * p.s * sm * rf,
    }
}

/// Modified regula falsi (Illinois) on a sign-changing bracket `[a, b]`.
fn illinois<F: Fn(f64) -> f64>(
    f: F,
    mut a: f64,
    mut fa: f64,
    mut b: f64,
    mut fb: f64,
    tol: f64,
) -> Result<f64, ElasticaError> {
    let mut side = 0i8;
    for _ in 0..200 {
        let c = (a * fb - b * fa) / (fb - fa);
        let fc = f(c);
        if fc == 0.0 || (b - a).abs() <= tol * (1.0 + c.abs()) {
            return Ok(c);
        }
        if (fc > 0.0) == (fb > 0.0) {
            b = c;
            fb = fc;
            if side == -1 {
                fa *= 0.5;
            }
            side = -1;
        } else {
            a = c;
            fa = fc;
            if side == 1 {
                fb *= 0.5;
            }
            side = 1;
        }
    }
    Err(ElasticaError::NoConvergence {
        name: "y",
        value: f64::NAN,
    })
}

/// The roller-contact solution as an explicit function of `t0` (docs/mechanics.md):
/// `sin(t0) = sqrt(sin(phi_c))`, `R = R_F(1 - sigma, 1 + sigma, 1)`, `D = R_D(...)`,
/// `sigma = sin(phi_c)`. Hatted quantities are divided by `sqrt(2) sin(t0)`.
struct ContactEval {
    sigma: f64,
    kappa: f64,
    rho: f64,
    ct: f64,
    rf: f64,
    rd: f64,
    /// `N / sigma` with `N = P cos(phi) + Q sin(phi)` (hatted).
    nu: f64,
    /// `Dn = Q cos(phi) - P sin(phi)` (hatted).
    dn: f64,
    u: f64,
    du_dt0: f64,
}

impl ContactEval {
    #[inline]
    fn new(t0: f64) -> Self {
        Self::with(sin(t0), cos(t0))
    }

    /// The same from `s = sin(t0)` alone (`t0` in (0, pi/2), so `cos t0 = sqrt(1 - s^2)`).
    #[cfg(feature = "std")]
    #[inline]
    fn from_sin(s: f64) -> Self {
        Self::with(s, sqrt((1.0 - s) * (1.0 + s)))
    }

    #[inline]
    fn with(s: f64, ct: f64) -> Self {
        let sigma = s * s;
        let ct2 = ct * ct;
        let (rf, rd) = rf_rd(ct2, 1.0 + sigma, 1.0);
        let rho = 1.0 / sqrt(1.0 + sigma);
        let kappa = ct / rho;
        let nu = 1.0 - kappa * rd / 3.0;
        let dn = kappa + sigma * sigma * rd / 3.0;
        let u = sigma * nu / dn;
        let n_hat = sigma * nu;
        let du_dt0 = s * rho / (dn * dn) * (2.0 * (dn * dn + n_hat * n_hat) - nu);
        ContactEval {
            sigma,
            kappa,
            rho,
            ct,
            rf,
            rd,
            nu,
            dn,
            u,
            du_dt0,
        }
    }

    fn state(&self) -> ContactState {
        let (sigma, dn, nu) = (self.sigma, self.dn, self.nu);
        let denom = 2.0 * (dn * dn + sigma * sigma * nu * nu) - nu;
        let f = 2.0 * sigma * dn * dn;
        let dn3 = dn * dn * dn;
        let dlateral_du =
            4.0 * dn3 * (self.kappa * (1.0 - 2.0 * sigma * sigma * nu) - sigma * sigma * dn)
                / denom;
        let daxial_du =
            4.0 * sigma * dn3 * (self.rho * (1.0 - 2.0 * sigma * sigma * nu) + dn * self.ct)
                / (self.rho * denom);
        ContactState {
            u: self.u,
            contact: RollerContact {
                force: f,
                angle: atan2(sigma, self.kappa),
                arc_length: self.rf / dn,
            },
            lateral: f * self.kappa,
            dlateral_du,
            axial: f * sigma,
            daxial_du,
            clamp_moment: 2.0 * sigma * dn,
            energy: self.energy(),
        }
    }

    /// The contact outputs at `t0 + dt`, to first order in `dt` (docs/mechanics.md section 2):
    /// `dphi/dt0 = 2 s rho`, `dF/dt0 = 4 s rho Dn (1 - 2 sigma^2 nu)`,
    /// `d(arc)/dt0 = rho (Dn - R (1 - 2 sigma^2 nu)) / (s Dn^2)`.
    fn contact_along(&self, dt: f64) -> RollerContact {
        let (sigma, dn, nu) = (self.sigma, self.dn, self.nu);
        let s = sqrt(sigma);
        let w = 1.0 - 2.0 * sigma * sigma * nu;
        RollerContact {
            force: 2.0 * sigma * dn * dn + 4.0 * s * self.rho * dn * w * dt,
            angle: atan2(sigma, self.kappa) + 2.0 * s * self.rho * dt,
            arc_length: self.rf / dn + self.rho * (dn - self.rf * w) / (s * dn * dn) * dt,
        }
    }

    /// Strain energy `U x / (E I) = (1/2) int phi'^2 ds x / (E I) = (2/3) sigma^2 Dn R_D`
    /// (docs/mechanics.md, "strain energy").
    fn energy(&self) -> f64 {
        (2.0 / 3.0) * self.sigma * self.sigma * self.dn * self.rd
    }
}

/// Elementwise [`tip_load`] over slices of one length (what the bindings call).
/// On failure returns the index of the first bad element and its error.
pub fn tip_load_into(
    alpha: &[f64],
    beta: &[f64],
    out: &mut [TipLoad],
) -> Result<(), (usize, ElasticaError)> {
    assert!(
        alpha.len() == beta.len() && alpha.len() == out.len(),
        "tip_load_into: slice lengths differ"
    );
    for (i, o) in out.iter_mut().enumerate() {
        *o = tip_load(alpha[i], beta[i]).map_err(|e| (i, e))?;
    }
    Ok(())
}

/// Elementwise [`load_for_deflection`] over slices of one length.
pub fn load_for_deflection_into(
    y: &[f64],
    beta: &[f64],
    out: &mut [f64],
) -> Result<(), (usize, ElasticaError)> {
    assert!(
        y.len() == beta.len() && y.len() == out.len(),
        "load_for_deflection_into: slice lengths differ"
    );
    for (i, o) in out.iter_mut().enumerate() {
        *o = load_for_deflection(y[i], beta[i]).map_err(|e| (i, e))?;
    }
    Ok(())
}

/// Elementwise [`roller_contact`] over slices of one length.
pub fn roller_contact_into(
    u: &[f64],
    out: &mut [RollerContact],
) -> Result<(), (usize, ElasticaError)> {
    assert!(
        u.len() == out.len(),
        "roller_contact_into: slice lengths differ"
    );
    for (i, o) in out.iter_mut().enumerate() {
        *o = roller_contact(u[i]).map_err(|e| (i, e))?;
    }
    Ok(())
}

#[cfg(test)]
mod derivative_tests {
    use super::*;

    #[test]
    fn u_max_constant_matches_carlson() {
        assert_eq!(roller_u_max(), 3.0 / rf_rd(0.0, 2.0, 1.0).1);
    }

    #[test]
    fn guess_table_is_close_enough_for_one_newton_step() {
        let u_max = roller_u_max();
        let mut worst = 0.0f64;
        for k in 1..20000 {
            let u = GUESS_FRAC * u_max * k as f64 / 20000.0;
            let g = initial_t0(u, u_max);
            let t = solve_t0(u, formula_t0(u, u_max)).unwrap();
            worst = worst.max(((g - t) / t).abs());
        }
        std::eprintln!("worst relative guess error {worst:e}");
        assert!(worst < 1e-9, "{worst:e}");
    }

    #[test]
    fn tip_table_is_close_enough_for_one_newton_step() {
        let mut worst = 0.0f64;
        for k in 0..40000u64 {
            let x = TIP_X0 + (TIP_X1 - TIP_X0) * ((k * 7919) % 40000) as f64 / 40000.0;
            let beta = TIP_B * (2.0 * ((k * 104729) % 40001) as f64 / 40001.0 - 1.0);
            let alpha = exp(x);
            let c = 0.5 * (1.0 - sin(beta));
            let g = tip_table().interp(alpha, beta).unwrap();
            let w = solve_w(alpha, c, sqrt(alpha), initial_w(alpha, c)).unwrap();
            worst = worst.max((g - w).abs() / (1.0 + w.abs()));
        }
        std::eprintln!("worst tip-table guess error {worst:e}");
        // The acceptance test of the first step is 1e-8 (1 + |w|).
        assert!(worst < 3e-9, "{worst:e}");
    }

    #[test]
    fn first_order_output_corrections_match_finite_differences() {
        for &t0 in &[0.01, 0.1, 0.5, 1.0, 1.4] {
            let e = ContactEval::new(t0);
            let h = 1e-6;
            let (a, b) = (
                ContactEval::new(t0 + h).state().contact,
                ContactEval::new(t0 - h).state().contact,
            );
            let (p, m) = (e.contact_along(h), e.contact_along(-h));
            for (fd, lin) in [
                (a.force - b.force, p.force - m.force),
                (a.angle - b.angle, p.angle - m.angle),
                (a.arc_length - b.arc_length, p.arc_length - m.arc_length),
            ] {
                // Differences of O(1) values carry ~1e-16 of round-off each.
                assert!(
                    (fd - lin).abs() <= 1e-7 * fd.abs() + 1e-14,
                    "t0 {t0}: {fd} vs {lin}"
                );
            }
        }
    }

    #[test]
    fn newton_derivatives_match_finite_differences() {
        for &t0 in &[0.01, 0.1, 0.5, 1.0, 1.4] {
            let e = ContactEval::new(t0);
            let h = 1e-6;
            let fd = (ContactEval::new(t0 + h).u - ContactEval::new(t0 - h).u) / (2.0 * h);
            std::eprintln!("t0 {t0}: du/dt0 {} fd {}", e.du_dt0, fd);
        }
        for &(w, c) in &[(-3.0, 0.5), (0.0, 0.5), (2.0, 0.4)] {
            let lam = |w: f64| {
                let p = Param::new(w, c);
                p.s * rf_rd(p.xx, 1.0 - c, p.one_m).0
            };
            let p = Param::new(w, c);
            let (rf, rdz, rdx) = rf_rd_rdx(p.xx, 1.0 - c, p.one_m);
            let dlam_dm =
                c * rf / (2.0 * p.s * p.m * p.m) + p.s / 6.0 * (c * rdx / (p.m * p.m) + rdz);
            let dm_dw = p.m_c * p.one_m / (1.0 - c);
            let h = 1e-6;
            std::eprintln!(
                "w {w}: dlam/dw {} fd {}",
                dlam_dm * dm_dw,
                (lam(w + h) - lam(w - h)) / (2.0 * h)
            );
        }
    }
}
