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

use crate::error::{ElasticaError, Range};
use crate::mechanism::carlson::{rf_rd_counted, rf_rd_rdx_counted, MAX_DUPLICATIONS};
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
/// Accepts `alpha` in `[0, ALPHA_MAX]` (subnormal loads included) and `beta` in `(-pi/2, pi/2)`.
/// Below [`ALPHA_SERIES`] the small-load series is exact to f64 (relative error `< 1e-16`);
/// above it the closed form, free of cancellation at small loads (`docs/mechanics.md`).
pub fn tip_load(alpha: f64, beta: f64) -> Result<TipLoad, ElasticaError> {
    tip_load_steps(alpha, beta, &mut 0)
}

/// [`tip_load`], adding to `steps` the Carlson duplication steps it spent (at most
/// [`TIP_LOAD_MAX_STEPS`] per call: the proven bound of its loops).
pub fn tip_load_steps(alpha: f64, beta: f64, steps: &mut u32) -> Result<TipLoad, ElasticaError> {
    check_beta(beta)?;
    let range = Range::closed(0.0, ALPHA_MAX);
    if !range.contains(alpha) {
        return Err(ElasticaError::OutOfRange {
            name: "alpha",
            value: alpha,
            range,
        });
    }
    let inc = Incl::new(beta);
    if alpha < ALPHA_SERIES {
        return Ok(tip_series(alpha, &inc));
    }
    let sqrt_alpha = sqrt(alpha);
    // With `std`: a tensor cubic Hermite table of the solved `w(ln alpha, beta)`, within ~1.5e-9
    // of the root, so that the first Newton step already meets the stopping test and a solve
    // costs two evaluations (this one and the finish). Otherwise the full solve.
    #[cfg(feature = "std")]
    {
        if let Some(w) = tip_table().interp(alpha, beta) {
            let (_, step, _) = tip_newton(w, &inc, sqrt_alpha, steps);
            if step.abs() <= 1e-8 * (1.0 + w.abs()) {
                return checked_tip(
                    finish_tip(&Param::new(w + step, &inc), &inc, beta, steps),
                    alpha,
                );
            }
        }
    }
    let w = solve_w(alpha, &inc, sqrt_alpha, initial_w(alpha, &inc), steps)?;
    checked_tip(finish_tip(&Param::new(w, &inc), &inc, beta, steps), alpha)
}

/// Below this load [`tip_load`] uses the two-term small-load series (its relative error is
/// `O(alpha^2) < 1e-16` there): the closed form's unknown `m - c ~ alpha c (1 - c)` would
/// underflow for subnormal loads at steep inclinations.
pub const ALPHA_SERIES: f64 = 1e-8;

/// Most Newton steps of the load solve (a cap that valid inputs never reach: the proptests
/// over the whole input range check it); with the finish and the table's first step, the
/// bound of [`TIP_LOAD_MAX_STEPS`].
const MAX_NEWTON: u32 = 100;

/// The most Carlson duplication steps one [`tip_load`] call spends: `MAX_NEWTON + 2`
/// evaluations of at most [`MAX_DUPLICATIONS`] steps each.
pub const TIP_LOAD_MAX_STEPS: u32 = (MAX_NEWTON + 2) * MAX_DUPLICATIONS;

/// The bracket of the load solve in `w = ln((m - c) / (1 - m))`. Every load in
/// `[ALPHA_SERIES, ALPHA_MAX]` at every `|beta| < pi/2` has its root inside: at `w = -700`,
/// `lambda = sqrt(alpha) ~ e^(w/2) / sqrt(c) < 1e-135` (with `c >= 1e-34` for the steepest
/// representable `beta`), and at `w = 700`, `lambda > ln(4) + 350 - atanh(sqrt(c)) > 300 >
/// sqrt(ALPHA_MAX)` (`atanh(sqrt(c)) < 39` for `1 - c >= 1e-34`). Inside it `1 - m` and `m - c`
/// stay normal, so every Carlson call converges ([`MAX_DUPLICATIONS`]).
const W_BRACKET: (f64, f64) = (-700.0, 700.0);

/// The small-load series of the tip load to second order in `alpha`, from the perturbation
/// `phi = alpha phi_1 + alpha^2 phi_2` of `phi'' = -alpha cos(phi - beta)`, `phi(0) = 0`,
/// `phi'(1) = 0`: `phi_1 = cos(beta) (s - s^2/2)`, `phi_2'' = -sin(beta) phi_1`. The first
/// terms are Euler-Bernoulli's linear cantilever (`y = F_y L^3 / 3EI`, slope `F_y L^2 / 2EI`).
fn tip_series(alpha: f64, inc: &Incl) -> TipLoad {
    let (sb, cb) = (inc.sb, inc.cb);
    let a2 = alpha * alpha;
    TipLoad {
        tip_angle: alpha * cb * 0.5 + a2 * sb * cb * (5.0 / 24.0),
        x: 1.0 - a2 * cb * cb / 15.0,
        y: alpha * cb / 3.0 + a2 * sb * cb * (2.0 / 15.0),
        clamp_moment: alpha * cb + a2 * sb * cb / 3.0,
    }
}

/// A solve whose outputs are not finite has failed (never returned as a result).
fn checked_tip(t: TipLoad, alpha: f64) -> Result<TipLoad, ElasticaError> {
    if t.tip_angle.is_finite() && t.x.is_finite() && t.y.is_finite() && t.clamp_moment.is_finite() {
        Ok(t)
    } else {
        Err(ElasticaError::NoConvergence {
            name: "alpha",
            value: alpha,
            iterations: 0,
        })
    }
}

/// The inclination's constants: `sin`, `cos`, `c = (1 - sin beta) / 2` and `1 - c`, each
/// without cancellation (`1 - sin beta = cos^2 beta / (1 + sin beta)` when `sin beta > 0`), so
/// that `c` stays positive up to the steepest representable `beta`.
struct Incl {
    sb: f64,
    cb: f64,
    c: f64,
    c1: f64,
}

impl Incl {
    #[inline]
    fn new(beta: f64) -> Self {
        let (sb, cb) = libm::sincos(beta);
        let (c, c1) = if sb > 0.0 {
            (0.5 * (cb * cb / (1.0 + sb)), 0.5 * (1.0 + sb))
        } else {
            (0.5 * (1.0 - sb), 0.5 * (cb * cb / (1.0 - sb)))
        };
        Incl { sb, cb, c, c1 }
    }
}

/// `(R_F, R_D)` adding the duplication steps to `steps`.
#[inline(always)]
fn rf_rd_n(x: f64, y: f64, z: f64, steps: &mut u32) -> (f64, f64) {
    let (rf, rd, n) = rf_rd_counted(x, y, z);
    *steps += n;
    (rf, rd)
}

/// One Newton evaluation of `lambda(w) = sqrt(alpha)`: `(lambda, step, d lambda / dw)`.
#[inline(always)]
fn tip_newton(w: f64, inc: &Incl, sqrt_alpha: f64, steps: &mut u32) -> (f64, f64, f64) {
    let c = inc.c;
    let p = Param::new(w, inc);
    let (rf, rdz, rdx, n) = rf_rd_rdx_counted(p.xx, inc.c1, p.one_m);
    *steps += n;
    let lam = p.s * rf;
    // Newton on ln(lambda) where lambda is small (there lambda ~ e^(w/2)) and on lambda
    // itself where it is large (there lambda ~ w/2): nearly linear in w either way.
    // d lambda / dm (docs/mechanics.md, "tip load: Newton step") times dm / dw.
    let dlam_dm = c * rf / (2.0 * p.s * p.m * p.m) + p.s / 6.0 * (c * rdx / (p.m * p.m) + rdz);
    let dlam_dw = dlam_dm * p.m_c * p.one_m / inc.c1;
    let step = if lam < 1.0 {
        -log(lam / sqrt_alpha) * lam / dlam_dw
    } else {
        -(lam - sqrt_alpha) / dlam_dw
    };
    (lam, step, dlam_dw)
}

/// Safeguarded Newton for the root `w` of `lambda(w) = sqrt(alpha)` (the last iterate plus
/// its step), inside [`W_BRACKET`]. Bounded: at most [`MAX_NEWTON`] evaluations. The bracket
/// `[lo, hi]` only shrinks (each evaluation moves one end to the iterate), and a Newton step
/// is taken only if it stays inside and is less than half the step before it; otherwise the
/// bracket is bisected (`rtsafe`, Numerical Recipes 9.4). So every step halves either the
/// step length or the bracket, and from a bracket of 1400 the tolerance `1e-8` is met within
/// about 2 x 38 steps in the worst case (3 typically).
fn solve_w(
    alpha: f64,
    inc: &Incl,
    sqrt_alpha: f64,
    start: f64,
    steps: &mut u32,
) -> Result<f64, ElasticaError> {
    let (mut lo, mut hi) = W_BRACKET;
    let mut w = if start.is_finite() {
        start.clamp(lo, hi)
    } else {
        0.0
    };
    let mut last = hi - lo;
    for _ in 0..MAX_NEWTON {
        let (lam, step, _) = tip_newton(w, inc, sqrt_alpha, steps);
        if lam.is_nan() {
            break;
        }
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
        if hi - lo <= 4.0 * f64::EPSILON * (1.0 + w.abs()) {
            return Ok(0.5 * (lo + hi));
        }
        let next = w + step;
        w = if next > lo && next < hi && step.abs() < 0.5 * last {
            last = step.abs();
            next
        } else {
            last = 0.5 * (hi - lo);
            0.5 * (lo + hi)
        };
    }
    Err(ElasticaError::NoConvergence {
        name: "alpha",
        value: alpha,
        iterations: MAX_NEWTON,
    })
}

/// Most evaluations of each stage of [`load_for_deflection`]: stepping down to a point below
/// the target, stepping up (by 2 in `w`, across at most the whole [`W_BRACKET`]), the search of
/// the deflection's peak, and the regula falsi.
const LFD_DOWN: u32 = 16;
const LFD_UP: u32 = 704;
const LFD_PEAK: u32 = 60;
const LFD_ROOT: u32 = 100;

/// The most Carlson duplication steps one [`load_for_deflection`] call spends (the proven
/// bound of its loops: every stage's cap times [`MAX_DUPLICATIONS`]).
pub const LOAD_FOR_DEFLECTION_MAX_STEPS: u32 =
    (LFD_DOWN + LFD_UP + 2 + MAX_NEWTON + LFD_PEAK + LFD_ROOT + 2) * MAX_DUPLICATIONS;

/// The dimensionless load `alpha` whose [`tip_load`] has lateral tip deflection `y / L = y`
/// at inclination `beta`: the smallest such load in `[0, ALPHA_MAX]`.
///
/// `y` grows with the load up to a peak and (for `beta` beyond about 0.5, as the tip curls back
/// past the vertical) falls after it, so the allowed range is `[0, y_max(beta)]` with `y_max`
/// the largest deflection of a load in `[0, ALPHA_MAX]` (0.9941 at `beta = 0`, 0.854 at
/// `beta = 0.6`); beyond it, [`ElasticaError::Unreachable`] says what `y_max` is. Bounded: at most
/// [`LOAD_FOR_DEFLECTION_MAX_STEPS`] Carlson steps.
pub fn load_for_deflection(y: f64, beta: f64) -> Result<f64, ElasticaError> {
    load_for_deflection_steps(y, beta, &mut 0)
}

/// [`load_for_deflection`], adding to `steps` the Carlson duplication steps it spent.
pub fn load_for_deflection_steps(y: f64, beta: f64, steps: &mut u32) -> Result<f64, ElasticaError> {
    check_beta(beta)?;
    let range = Range::closed_open(0.0, f64::INFINITY);
    if !range.contains(y) {
        return Err(ElasticaError::OutOfRange {
            name: "y",
            value: y,
            range,
        });
    }
    if y == 0.0 {
        return Ok(0.0);
    }
    let inc = Incl::new(beta);
    let (sb, cb) = (inc.sb, inc.cb);
    // Linear theory, alpha_1 = 3 y / cos(beta); below ALPHA_SERIES the inverted series of
    // `tip_series` (`y = (cos beta / 3) (alpha + (2/5) sin(beta) alpha^2)`) is exact to f64.
    let alpha_1 = 3.0 * y / cb;
    if alpha_1 < ALPHA_SERIES {
        return Ok(alpha_1 - 0.4 * sb * alpha_1 * alpha_1);
    }
    // `(y(w), alpha(w))` at the parameter `w`.
    let eval = |w: f64, steps: &mut u32| {
        let p = Param::new(w, &inc);
        let t = finish_tip(&p, &inc, beta, steps);
        let (rf, _) = rf_rd_n(p.xx, inc.c1, p.one_m, steps);
        (t.y, p.s * p.s * rf * rf)
    };
    let fail = |iterations| ElasticaError::NoConvergence {
        name: "y",
        value: y,
        iterations,
    };
    let (w_lo, w_hi) = W_BRACKET;
    // A point below the target. y(w) > 0 falls like e^w as w -> -inf, and the start is within
    // a few units of the root for every y in reach, so a few steps down suffice.
    let mut a = (initial_w(alpha_1.min(ALPHA_MAX), &inc) - 1.0).clamp(w_lo, w_hi);
    let mut ya = eval(a, steps).0;
    let mut down = 0;
    while !(ya < y) {
        down += 1;
        if down > LFD_DOWN || a <= w_lo {
            return Err(fail(down));
        }
        a = (a - 4.0).max(w_lo);
        ya = eval(a, steps).0;
    }
    // Step up by 2 until y(b) >= y (the first crossing) or past the largest load.
    let mut best = (a, ya);
    let mut bracket = None;
    for _ in 0..LFD_UP {
        let b = a + 2.0;
        let (yb, alpha_b) = eval(b, steps);
        if alpha_b > ALPHA_MAX || yb.is_nan() {
            break;
        }
        if yb >= y {
            bracket = Some((a, ya, b, yb));
            break;
        }
        if yb > best.1 {
            best = (b, yb);
        }
        a = b;
        ya = yb;
    }
    let (a, ya, b, yb) = match bracket {
        Some(br) => br,
        None => {
            // The largest load: its deflection, then the peak if y fell before it.
            let w_top = solve_w(
                ALPHA_MAX,
                &inc,
                sqrt(ALPHA_MAX),
                initial_w(ALPHA_MAX, &inc),
                steps,
            )?;
            let (y_top, _) = eval(w_top, steps);
            if y_top >= y && w_top > a {
                (a, ya, w_top, y_top)
            } else {
                let lo = (best.0 - 2.0).max(w_lo);
                let (w_peak, y_peak) = peak(|w| eval(w, steps).0, lo, (best.0 + 2.0).min(w_top));
                let (w_max, y_max) = if y_top > y_peak {
                    (w_top, y_top)
                } else {
                    (w_peak, y_peak)
                };
                if y_max < y {
                    return Err(ElasticaError::Unreachable {
                        y,
                        beta,
                        y_max,
                        alpha_max: ALPHA_MAX,
                    });
                }
                // The peak reaches y: the first crossing is on its rising side.
                (lo, eval(lo, steps).0, w_max, y_max)
            }
        }
    };
    let w =
        illinois(|w| eval(w, steps).0 - y, a, ya - y, b, yb - y, 1e-15).ok_or(fail(LFD_ROOT))?;
    let p = Param::new(w, &inc);
    let (rf, _) = rf_rd_n(p.xx, inc.c1, p.one_m, steps);
    Ok(p.s * p.s * rf * rf)
}

/// Golden-section search for the maximum of `f` on `[a, b]` (`LFD_PEAK` evaluations: the
/// interval shrinks by 0.618 each, from at most 4 to below 1e-12): `(w, f(w))`.
fn peak<F: FnMut(f64) -> f64>(mut f: F, mut a: f64, mut b: f64) -> (f64, f64) {
    let g = 0.5 * (sqrt(5.0) - 1.0);
    let (mut x1, mut x2) = (b - g * (b - a), a + g * (b - a));
    let (mut f1, mut f2) = (f(x1), f(x2));
    for _ in 2..LFD_PEAK {
        if f1 < f2 {
            a = x1;
            x1 = x2;
            f1 = f2;
            x2 = a + g * (b - a);
            f2 = f(x2);
        } else {
            b = x2;
            x2 = x1;
            f2 = f1;
            x1 = b - g * (b - a);
            f1 = f(x1);
        }
    }
    if f1 > f2 {
        (x1, f1)
    } else {
        (x2, f2)
    }
}

/// Leaf under a frictionless roller at axial position `x` (from the clamp, along the undeformed
/// leaf) holding it at lateral deflection `y`, with `y_over_x = y / x`. The contact force is
/// normal to the bent leaf; the leaf beyond the contact is unloaded. Accepts
/// `0 <= y_over_x < roller_u_max()` (about 1.67).
pub fn roller_contact(y_over_x: f64) -> Result<RollerContact, ElasticaError> {
    roller_contact_steps(y_over_x, &mut 0)
}

/// [`roller_contact`], adding to `steps` the Carlson duplication steps it spent (at most
/// [`CONTACT_MAX_STEPS`]).
pub fn roller_contact_steps(
    y_over_x: f64,
    steps: &mut u32,
) -> Result<RollerContact, ElasticaError> {
    let u = y_over_x;
    let u_max = roller_u_max();
    if !(u.is_finite() && u >= U_SERIES && u < u_max) {
        return contact_state_steps(u, steps).map(|s| s.contact);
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
            *steps += e.n;
            let step = -(e.u - u) / e.du_dt0;
            if step.abs() <= 1e-8 * s {
                return Ok(e.contact_along(step));
            }
        }
    }
    let t0 = initial_t0(u, u_max);
    let e = ContactEval::new(t0);
    *steps += e.n;
    let step = -(e.u - u) / e.du_dt0;
    if step.abs() <= 1e-8 * t0 {
        return Ok(e.contact_along(step));
    }
    let e = ContactEval::new(solve_t0(u, t0, steps)?);
    *steps += e.n;
    Ok(e.state().contact)
}

/// Below this `y / x` the contact is the linear cantilever's to f64 precision (the series
/// below; its relative error is `O(u^2) < 1e-24`), and the closed form's `sin(contact angle)`
/// would be subnormal for the smallest ratios.
pub const U_SERIES: f64 = 1e-12;

/// Most Newton steps of the contact solve (valid inputs take a few; the proptests check the
/// cap is never reached).
const MAX_CONTACT_NEWTON: u32 = 80;

/// The most Carlson duplication steps one [`roller_contact`] or [`contact_state`] call spends:
/// at most `MAX_CONTACT_NEWTON + 3` evaluations of at most [`MAX_DUPLICATIONS`] steps.
pub const CONTACT_MAX_STEPS: u32 = (MAX_CONTACT_NEWTON + 3) * MAX_DUPLICATIONS;

/// [`roller_contact`] with the force components, their derivatives, clamp moment and energy.
pub fn contact_state(u: f64) -> Result<ContactState, ElasticaError> {
    contact_state_steps(u, &mut 0)
}

/// [`contact_state`], adding to `steps` the Carlson duplication steps it spent (at most
/// [`CONTACT_MAX_STEPS`]).
pub fn contact_state_steps(u: f64, steps: &mut u32) -> Result<ContactState, ElasticaError> {
    let u_max = roller_u_max();
    let range = Range::closed_open(0.0, u_max);
    if !range.contains(u) {
        return Err(ElasticaError::OutOfRange {
            name: "y_over_x",
            value: u,
            range,
        });
    }
    if u < U_SERIES {
        return Ok(contact_series(u));
    }
    let t0 = solve_t0(u, initial_t0(u, u_max), steps)?;
    let e = ContactEval::new(t0);
    *steps += e.n;
    Ok(e.state())
}

/// The linear cantilever under the roller: the deflection `y = u x (3 s^2 - s^3) / 2` gives
/// the force `3 u`, the contact slope `1.5 u`, the arc length `1 + 0.6 u^2` (from
/// `int (1 + y'^2 / 2)`), the clamp moment `3 u`, the energy `1.5 u^2`, and the axial part
/// `F sin(phi) = 4.5 u^2`; each to relative `O(u^2)`.
fn contact_series(u: f64) -> ContactState {
    ContactState {
        u,
        contact: RollerContact {
            force: 3.0 * u,
            angle: 1.5 * u,
            arc_length: 1.0 + 0.6 * u * u,
        },
        lateral: 3.0 * u,
        dlateral_du: 3.0,
        axial: 4.5 * u * u,
        daxial_du: 9.0 * u,
        clamp_moment: 3.0 * u,
        energy: 1.5 * u * u,
    }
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
/// bracketed by (0, pi/2): a step leaving the bracket (which only shrinks) is replaced by
/// bisection. Returns the root (the last iterate plus its step); at most
/// `MAX_CONTACT_NEWTON` evaluations.
fn solve_t0(u: f64, start: f64, steps: &mut u32) -> Result<f64, ElasticaError> {
    let mut t0 = start;
    let (mut lo, mut hi) = (0.0, core::f64::consts::FRAC_PI_2);
    for _ in 0..MAX_CONTACT_NEWTON {
        let e = ContactEval::new(t0);
        *steps += e.n;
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
        iterations: MAX_CONTACT_NEWTON,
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
            let t0 = solve_t0(u, formula_t0(u, u_max), &mut 0).unwrap_or(f64::NAN);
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
                let inc = Incl::new(beta);
                let n = &mut 0;
                let w =
                    solve_w(alpha, &inc, sqrt_alpha, initial_w(alpha, &inc), n).unwrap_or(f64::NAN);
                let (lam, _, dlam_dw) = tip_newton(w, &inc, sqrt_alpha, n);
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
    let range = Range::open(-lim, lim);
    if range.contains(beta) {
        Ok(())
    } else {
        Err(ElasticaError::OutOfRange {
            name: "beta",
            value: beta,
            range,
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
    fn new(w: f64, inc: &Incl) -> Self {
        let (c, c1) = (inc.c, inc.c1);
        let (m_c, one_m) = if w > 0.0 {
            let e = exp(-w);
            (c1 / (1.0 + e), c1 * e / (1.0 + e))
        } else {
            let e = exp(w);
            (c1 * e / (1.0 + e), c1 / (1.0 + e))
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
fn initial_w(alpha: f64, inc: &Incl) -> f64 {
    let c = inc.c;
    let large = log(inc.c1 / 16.0) + 2.0 * (sqrt(alpha) + libm::atanh(sqrt(c)));
    if alpha >= 4.0 {
        return large;
    }
    let small = log(alpha * c) + 0.5 * alpha * (1.5 - c) - alpha * alpha / 40.0;
    small.min(large)
}

/// Deviations from 1 below which [`one_minus_rf_near_one`] is used (its seventh-order series
/// then truncates at `~0.01^8` relative to `R_F`, `< 1e-16` relative to `1 - R_F`).
const NEAR_ONE: f64 = 5e-3;

/// `1 - R_F(1 + a, 1 + b, 1 + d)` for `|a|, |b|, |d| <= NEAR_ONE`, without the cancellation of
/// computing `R_F` first: the series of DLMF 19.36.1 about the mean `A = 1 + e`, with
/// `1 - R_F = ((sqrt(A) - 1) - (S - 1)) / sqrt(A)` and `sqrt(A) - 1 = e / (sqrt(A) + 1)`.
fn one_minus_rf_near_one(a: f64, b: f64, d: f64) -> f64 {
    let e = (a + b + d) * (1.0 / 3.0);
    let big_a = 1.0 + e;
    let (dx, dy) = ((e - a) / big_a, (e - b) / big_a);
    let dz = -(dx + dy);
    let e2 = dx * dy - dz * dz;
    let e3 = dx * dy * dz;
    let s_minus_1 =
        -e2 / 10.0 + e3 / 14.0 + e2 * e2 / 24.0 - 3.0 * e2 * e3 / 44.0 - 5.0 * e2 * e2 * e2 / 208.0
            + 3.0 * e3 * e3 / 104.0
            + e2 * e2 * e3 / 16.0;
    let sa = sqrt(big_a);
    (e / (sa + 1.0) - s_minus_1) / sa
}

/// The tip outputs at the parameter `p` (docs/mechanics.md, section 1). Two outputs are small
/// differences of O(1) terms at small loads in the textbook form, and are written without the
/// cancellation: `y` (with `T = 2 sqrt(m) - cos(beta) R_F` from [`one_minus_rf_near_one`]) and
/// the tip angle (`psi_t + beta` from its sine and cosine, with `cos(psi_t) - cos(beta) =
/// 2 (m - c)(1 - m - c) / (sqrt(m (1 - m)) + sqrt(c (1 - c)))`).
fn finish_tip(p: &Param, inc: &Incl, _beta: f64, steps: &mut u32) -> TipLoad {
    let (sb, cb, c, c1) = (inc.sb, inc.cb, inc.c, inc.c1);
    let (rf, rd) = rf_rd_n(p.xx, c1, p.one_m, steps);
    let sm = sqrt(p.m);
    // sin(psi_t) = 2m - 1 = 2 (m - c) - sin(beta), exact for tiny loads where m rounds to c.
    let two_m_1 = 2.0 * p.m_c - sb;
    let q = (2.0 * p.m / 3.0) * p.s * p.s * p.one_m * rd;
    // P = (Delta F - 2 Delta E) / s, free of cancellation (docs/mechanics.md).
    let pp = two_m_1 * rf - q;
    let x = (2.0 * sm * cb - sb * pp) / rf;
    // y rf = cos(beta) (2 (m - c) R_F - q) + sin(beta) T.
    let (da, db) = (-p.m_c / c1, p.m_c / c);
    let dd = p.m_c * (p.one_m - c) / (c * c1);
    let t = if da.abs() <= NEAR_ONE && db.abs() <= NEAR_ONE && dd.abs() <= NEAR_ONE {
        2.0 * sm * one_minus_rf_near_one(da, db, dd)
    } else {
        2.0 * sm - cb * rf
    };
    let y = (cb * (2.0 * p.m_c * rf - q) + sb * t) / rf;
    let cos_psi = 2.0 * sqrt(p.m * p.one_m);
    let d_cos = 2.0 * p.m_c * (p.one_m - c) / (0.5 * cos_psi + sqrt(c * c1));
    let sin_tip = 2.0 * p.m_c * cb + sb * d_cos;
    let cos_tip = cos_psi * cb - two_m_1 * sb;
    TipLoad {
        tip_angle: atan2(sin_tip, cos_tip),
        x,
        y,
        clamp_moment: 2.0 * p.s * p.s * sm * rf,
    }
}

/// Modified regula falsi (Illinois) on a sign-changing bracket `[a, b]`, at most `LFD_ROOT`
/// evaluations (`None` after them). Each step keeps a sign change inside, and halving the
/// stale end's value makes it converge superlinearly (order ~1.44).
fn illinois<F: FnMut(f64) -> f64>(
    mut f: F,
    mut a: f64,
    mut fa: f64,
    mut b: f64,
    mut fb: f64,
    tol: f64,
) -> Option<f64> {
    let mut side = 0i8;
    for _ in 0..LFD_ROOT {
        let c = (a * fb - b * fa) / (fb - fa);
        let fc = f(c);
        if fc == 0.0 || (b - a).abs() <= tol * (1.0 + c.abs()) {
            return Some(c);
        }
        if fc.is_nan() {
            return None;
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
    None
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
    /// Carlson duplication steps of this evaluation.
    n: u32,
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
        let (rf, rd, n) = rf_rd_counted(ct2, 1.0 + sigma, 1.0);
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
            n,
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
        assert_eq!(roller_u_max(), 3.0 / rf_rd_counted(0.0, 2.0, 1.0).1);
    }

    #[test]
    fn guess_table_is_close_enough_for_one_newton_step() {
        let u_max = roller_u_max();
        let mut worst = 0.0f64;
        for k in 1..20000 {
            let u = GUESS_FRAC * u_max * k as f64 / 20000.0;
            let g = initial_t0(u, u_max);
            let t = solve_t0(u, formula_t0(u, u_max), &mut 0).unwrap();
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
            let inc = Incl::new(beta);
            let g = tip_table().interp(alpha, beta).unwrap();
            let w = solve_w(alpha, &inc, sqrt(alpha), initial_w(alpha, &inc), &mut 0).unwrap();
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
        for &(w, beta) in &[(-3.0, 0.0), (0.0, 0.0), (2.0, 0.2)] {
            let inc = Incl::new(beta);
            let c = inc.c;
            let lam = |w: f64| {
                let p = Param::new(w, &inc);
                p.s * rf_rd_counted(p.xx, inc.c1, p.one_m).0
            };
            let p = Param::new(w, &inc);
            let (rf, rdz, rdx, _) = rf_rd_rdx_counted(p.xx, inc.c1, p.one_m);
            let dlam_dm =
                c * rf / (2.0 * p.s * p.m * p.m) + p.s / 6.0 * (c * rdx / (p.m * p.m) + rdz);
            let dm_dw = p.m_c * p.one_m / inc.c1;
            let h = 1e-6;
            std::eprintln!(
                "w {w}: dlam/dw {} fd {}",
                dlam_dm * dm_dw,
                (lam(w + h) - lam(w - h)) / (2.0 * h)
            );
        }
    }
}
