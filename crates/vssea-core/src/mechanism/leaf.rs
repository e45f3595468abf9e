//! A leaf of any profile `EI(s)` held by a frictionless roller: a shooting solver.
//!
//! The closed form (`elastica::roller_contact`) holds for a uniform leaf only, where lengths
//! scale with `sqrt(EI / F)`. For a leaf whose bending stiffness varies along its length
//! ([`LeafProfile`](crate::mechanism::profile::LeafProfile)) nothing scales, so we integrate the
//! beam from the clamp and adjust the unknowns until the leaf meets the roller (derivation in
//! `docs/mechanics.md` section 7).
//!
//! Coordinates from the clamp: the roller touches the leaf at `(x_r, y)` (m); `s` is the arc
//! length. The roller's force on the leaf is normal to the leaf at the contact (frictionless
//! rolling) and the leaf beyond the contact carries nothing. With the force components
//! `a = F_n cos(phi_c)` (lateral, N) and `b = F_n sin(phi_c)` (axial, N; the leaf pushes the
//! roller toward its free end with `b`), and `X = x_r - x(s)`, `Y = y - y(s)` the contact seen
//! from the point `s`, the bending moment is `M = a X + b Y` and
//!
//! ```text
//! X' = -cos(phi),  Y' = -sin(phi),  phi' = (a X + b Y) / EI(s),
//! X(0) = x_r,      Y(0) = y,        phi(0) = 0.
//! ```
//!
//! The unknowns `(a, b, s_c)` satisfy three conditions at the contact arc length `s_c`:
//! `X(s_c) = 0`, `Y(s_c) = 0` (the leaf passes through the contact point) and
//! `a sin(phi) - b cos(phi) = 0` (the force is normal to the leaf there); the moment, and so
//! the curvature, then vanish at the contact by construction. Newton's method solves them, with
//! the Jacobian from the variational equations integrated alongside (sensitivities to `a`, `b`
//! and to the initial `X(0) = x_r`, `Y(0) = y`); the last two, through the implicit function
//! theorem, give the derivatives of the forces in `x_r` and `y` that the stiffness needs.
//!
//! The integrator is Gragg-Bulirsch-Stoer extrapolation of the modified midpoint rule with a
//! fixed step sequence (order 12) on a fixed number of macro steps, which never straddle a
//! break of the profile (a step, a table node, the leaf end): bounded work, no allocation, no
//! data-dependent loop but Newton's (at most [`MAX_NEWTON`] iterations, each with at most
//! [`MAX_HALVINGS`] step halvings).

use crate::config::LeafSprings;
use crate::error::{ElasticaError, Range};
use crate::mechanism::elastica::{contact_state, roller_u_max};
use crate::mechanism::profile::{LeafProfile, Piece, Sections};
use libm::sqrt;

/// States integrated: `X, Y`, `c = cos(phi)`, `s = sin(phi)` (the slope as its direction, so
/// that the right-hand side is polynomial but for `1 / EI`: no trigonometry in the loop), the
/// strain energy, and the sensitivities of `X, Y, c, s` to `a`, `b`, `X(0)`, `Y(0)`.
const NZ: usize = 21;
/// States of a Newton shot: the same without the sensitivities to `X(0)`, `Y(0)` (only the
/// last shot needs them, for the derivatives of the forces).
const NZ_NEWTON: usize = 13;
/// Index of the first sensitivity column (`X, Y, c, s, U` before it).
const SENS: usize = 5;
/// Extrapolation levels: midpoint substeps `2, 4, ..., 2 LEVELS`.
const LEVELS: usize = 6;
/// Macro steps over `[0, s_c]` (more where the profile breaks).
pub const MACRO_STEPS: usize = 6;
/// Most Newton iterations of one solve.
pub const MAX_NEWTON: usize = 40;
/// Most step halvings in one Newton iteration.
pub const MAX_HALVINGS: usize = 30;

/// A leaf under a roller at `(x_r, y)`, per leaf, SI units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LeafContact {
    /// Roller's axial position from the clamp, m (as given).
    pub x_r: f64,
    /// Roller's lateral position, m (as given, `>= 0`).
    pub y: f64,
    /// Lateral force of the leaf on the roller, `F_n cos(phi_c)`, N.
    pub lateral: f64,
    /// Axial force of the leaf on the roller, `F_n sin(phi_c)`, N (toward the free end).
    pub axial: f64,
    /// Arc length from the clamp to the contact, m.
    pub arc_length: f64,
    /// Leaf slope at the contact, rad.
    pub angle: f64,
    /// Bending moment at the clamp, `a x_r + b y`, N m.
    pub clamp_moment: f64,
    /// Strain energy `int M^2 / (2 EI) ds`, J.
    pub energy: f64,
    /// Peak bending stress `E t(s) kappa(s) / 2` over the leaf, Pa.
    pub max_stress: f64,
    /// Where the peak stress is, m from the clamp.
    pub max_stress_at: f64,
    /// `d lateral / d x_r` (N/m) and `d lateral / d y` (N/m).
    pub dlateral: [f64; 2],
    /// `d axial / d x_r`, `d axial / d y`, N/m.
    pub daxial: [f64; 2],
    /// `d arc_length / d x_r`, `d arc_length / d y`, 1.
    pub darc: [f64; 2],
    /// Newton iterations taken.
    pub iterations: u32,
}

/// The shooting solver of one leaf (`Copy`, no allocation).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LeafSolver {
    sec: Sections,
}

/// The state at the end of one shot, and the peak stress along it.
struct Shot {
    z: [f64; NZ],
    /// `EI` at the contact end.
    ei_end: f64,
    max_stress: f64,
    max_stress_at: f64,
}

/// The right-hand side at `s` on piece `p` (`z` as [`NZ`], or its first [`NZ_NEWTON`]):
/// `X' = -c`, `Y' = -s`, `c' = -s kappa`, `s' = c kappa`, `kappa = (a X + b Y) / EI`,
/// `U' = M kappa / 2`, and their variations.
#[inline(always)]
fn rhs<const N: usize>(p: &Piece, s: f64, z: &[f64; N], a: f64, b: f64) -> [f64; N] {
    let inv = 1.0 / p.rigidity(s);
    let (cs, sn) = (z[2], z[3]);
    let m = a * z[0] + b * z[1];
    let kappa = m * inv;
    let mut d = [0.0; N];
    d[0] = -cs;
    d[1] = -sn;
    d[2] = -sn * kappa;
    d[3] = cs * kappa;
    d[4] = 0.5 * m * kappa;
    // Sensitivities: columns a, b, X(0), Y(0); the forcing of kappa by a and b is X / EI, Y / EI.
    let forcing = [z[0] * inv, z[1] * inv, 0.0, 0.0];
    for (c, f) in forcing.iter().enumerate().take((N - SENS) / 4) {
        let k = SENS + 4 * c;
        let (dx, dy, dc, ds) = (z[k], z[k + 1], z[k + 2], z[k + 3]);
        let dkappa = inv * (a * dx + b * dy) + f;
        d[k] = -dc;
        d[k + 1] = -ds;
        d[k + 2] = -ds * kappa - sn * dkappa;
        d[k + 3] = dc * kappa + cs * dkappa;
    }
    d
}

/// Bending stress `E t kappa / 2` and its derivative along `s` at state `z`.
#[inline]
fn stress<const N: usize>(p: &Piece, e: f64, s: f64, z: &[f64; N], a: f64, b: f64) -> (f64, f64) {
    let (ei, dei) = p.rigidity_slope(s);
    let t = p.thickness(s);
    let m = a * z[0] + b * z[1];
    let dm = -(a * z[2] + b * z[3]);
    let kappa = m / ei;
    let dkappa = (dm * ei - m * dei) / (ei * ei);
    (0.5 * e * t * kappa, 0.5 * e * (p.t1 * kappa + t * dkappa))
}

/// `1 / ((n_j / n_{j-c})^2 - 1)` of the extrapolation with substeps `n_j = 2 (j + 1)`.
const fn neville_weights() -> [[f64; LEVELS]; LEVELS] {
    let mut w = [[0.0; LEVELS]; LEVELS];
    let mut j = 1;
    while j < LEVELS {
        let mut c = 1;
        while c <= j {
            let r = (j + 1) as f64 / (j + 1 - c) as f64;
            w[j][c] = 1.0 / (r * r - 1.0);
            c += 1;
        }
        j += 1;
    }
    w
}
const NEVILLE: [[f64; LEVELS]; LEVELS] = neville_weights();

/// One macro step of length `h` from `s0`: Gragg-Bulirsch-Stoer, the modified midpoint rule
/// with `2, 4, ..., 2 LEVELS` substeps extrapolated to zero step (Aitken-Neville in `h^2`, the
/// tableau updated in place: `t[c]` holds column `c` of the latest row).
fn gbs_step<const N: usize>(p: &Piece, s0: f64, h: f64, z0: &[f64; N], a: f64, b: f64) -> [f64; N] {
    let f0 = rhs(p, s0, z0, a, b);
    let mut t = [[0.0; N]; LEVELS];
    for j in 0..LEVELS {
        let n = 2 * (j + 1);
        let hh = h / n as f64;
        let mut old = *z0;
        let mut cur = [0.0; N];
        for k in 0..N {
            cur[k] = z0[k] + hh * f0[k];
        }
        for i in 1..n {
            let f = rhs(p, s0 + i as f64 * hh, &cur, a, b);
            for k in 0..N {
                let next = old[k] + 2.0 * hh * f[k];
                old[k] = cur[k];
                cur[k] = next;
            }
        }
        let f = rhs(p, s0 + h, &cur, a, b);
        let w = &NEVILLE[j];
        for k in 0..N {
            let mut v = 0.5 * (cur[k] + old[k] + hh * f[k]);
            for c in 1..=j {
                let below = t[c - 1][k];
                t[c - 1][k] = v;
                v += (v - below) * w[c];
            }
            t[j][k] = v;
        }
    }
    t[LEVELS - 1]
}

impl LeafSolver {
    /// The solver for `leaf` (validated; any profile, the uniform one included).
    pub fn new(leaf: &LeafSprings) -> Self {
        LeafSolver {
            sec: LeafProfile::sections(leaf),
        }
    }

    /// The profile's pieces.
    pub fn sections(&self) -> &Sections {
        &self.sec
    }

    /// Integrate from the clamp to `s_c` with forces `(a, b)` from `(X, Y) = (x_r, y)`.
    /// With `N = NZ` the last shot (sensitivities to the initial offsets, the peak stress when
    /// `peak`), with `N = NZ_NEWTON` a Newton shot.
    fn shoot<const N: usize>(
        &self,
        x_r: f64,
        y: f64,
        a: f64,
        b: f64,
        s_c: f64,
        peak: bool,
    ) -> Shot {
        let mut z = [0.0; N];
        z[0] = x_r;
        z[1] = y;
        z[2] = 1.0;
        if N == NZ {
            // d/dX(0) and d/dY(0): unit initial perturbations.
            z[SENS + 8] = 1.0;
            z[SENS + 12 + 1] = 1.0;
        }
        let e = self.sec.youngs_modulus;
        let pieces = self.sec.pieces();
        // The largest stress at a node, and the interval whose interpolant peaks highest inside
        // it (the estimate; its piece, start, length, state at the start, end slopes).
        let (mut best, mut best_at) = (0.0f64, 0.0);
        let mut est = 0.0f64;
        let mut inner: Option<(Piece, f64, f64, [f64; N], f64, f64)> = None;
        let mut ei_end = pieces[0].rigidity(0.0);
        for p in pieces {
            if p.s0 >= s_c {
                break;
            }
            let end = if p.s1 < s_c { p.s1 } else { s_c };
            let len = end - p.s0;
            // Macro steps in proportion to the length (at least one per piece).
            let m = {
                let m = (MACRO_STEPS as f64 * len / s_c) as usize + 1;
                if m > MACRO_STEPS {
                    MACRO_STEPS
                } else {
                    m
                }
            };
            let h = len / m as f64;
            // The stress at the piece's start with its own section (it jumps at a step).
            let mut last = (0.0, 0.0);
            if peak {
                last = stress(p, e, p.s0, &z, a, b);
                if last.0 > best {
                    (best, best_at) = (last.0, p.s0);
                }
            }
            for k in 0..m {
                let s0 = p.s0 + k as f64 * h;
                let z0 = z;
                z = gbs_step(p, s0, h, &z, a, b);
                if peak {
                    let s1 = if k + 1 == m { end } else { s0 + h };
                    let (st, ds) = stress(p, e, s1, &z, a, b);
                    // Between the nodes: the maximum of the stress's cubic Hermite interpolant
                    // where its slope turns from rising to falling (refined below).
                    if last.1 > 0.0 && ds < 0.0 {
                        let (v, _) = hermite_max(last.0, st, last.1 * h, ds * h);
                        if v > est.max(best) {
                            est = v;
                            inner = Some((*p, s0, h, z0, last.1, ds));
                        }
                    }
                    if st > best {
                        (best, best_at) = (st, s1);
                    }
                    last = (st, ds);
                }
            }
            ei_end = p.rigidity(end);
        }
        // An interior peak above every node: regula falsi (Illinois) on the stress slope across
        // its interval, integrating from the interval's start to each trial point (at most 8
        // steps); the peak is the largest stress evaluated (the interpolant's own estimate,
        // which may overshoot, is not used).
        if let Some((p, s0, h, z0, d0, d1)) = inner.filter(|_| est > best) {
            let (mut lo, mut hi, mut f_lo, mut f_hi) = (0.0, 1.0, d0, d1);
            let mut side = 0;
            for _ in 0..8 {
                let u = (lo * f_hi - hi * f_lo) / (f_hi - f_lo);
                let zu = gbs_step(&p, s0, u * h, &z0, a, b);
                let (st, ds) = stress(&p, e, s0 + u * h, &zu, a, b);
                if st > best {
                    (best, best_at) = (st, s0 + u * h);
                }
                if ds > 0.0 {
                    (lo, f_lo) = (u, ds);
                    if side == 1 {
                        f_hi *= 0.5;
                    }
                    side = 1;
                } else {
                    (hi, f_hi) = (u, ds);
                    if side == -1 {
                        f_lo *= 0.5;
                    }
                    side = -1;
                }
                if hi - lo < 1e-9 {
                    break;
                }
            }
        }
        let mut full = [0.0; NZ];
        full[..N].copy_from_slice(&z);
        Shot {
            z: full,
            ei_end,
            max_stress: best,
            max_stress_at: best_at,
        }
    }

    /// The contact of a roller at axial position `x_r > 0` (m from the clamp) and lateral
    /// position `y >= 0` (m). `guess`: a solution nearby (its derivatives predict the start);
    /// otherwise the uniform closed form with the rigidity that has the same small-deflection
    /// compliance at `x_r` starts it.
    pub fn contact(
        &self,
        x_r: f64,
        y: f64,
        guess: Option<&LeafContact>,
    ) -> Result<LeafContact, ElasticaError> {
        if !(x_r.is_finite() && x_r > 0.0) {
            return Err(ElasticaError::OutOfRange {
                name: "x_r",
                value: x_r,
                range: Range::open(0.0, f64::INFINITY),
            });
        }
        if !(y.is_finite() && y >= 0.0) {
            return Err(ElasticaError::OutOfRange {
                name: "y",
                value: y,
                range: Range::closed_open(0.0, f64::INFINITY),
            });
        }
        // Scales: forces in EI(0) / x_r^2, lengths in x_r.
        let f0 = self.sec.rigidity(0.0) / (x_r * x_r);
        let l0 = x_r;
        let mut p = if y == 0.0 {
            [0.0, 0.0, x_r]
        } else if let Some(g) = guess {
            let (dx, dy) = (x_r - g.x_r, y - g.y);
            [
                g.lateral + g.dlateral[0] * dx + g.dlateral[1] * dy,
                g.axial + g.daxial[0] * dx + g.daxial[1] * dy,
                g.arc_length + g.darc[0] * dx + g.darc[1] * dy,
            ]
        } else {
            self.closed_form_start(x_r, y)
        };
        let residual = |shot: &Shot, p: &[f64; 3]| {
            let (cs, sn) = (shot.z[2], shot.z[3]);
            [shot.z[0] / l0, shot.z[1] / l0, (p[0] * sn - p[1] * cs) / f0]
        };
        let norm = |r: &[f64; 3]| r[0].abs().max(r[1].abs()).max(r[2].abs());
        let mut shot = self.shoot::<NZ_NEWTON>(x_r, y, p[0], p[1], p[2], false);
        let mut r = residual(&shot, &p);
        let mut spent = 0u32;
        for it in 0..MAX_NEWTON {
            spent = it as u32 + 1;
            let jac = self.jacobian(&shot, &p, f0, l0);
            let step = solve3(jac.0, [-r[0], -r[1], -r[2]]);
            // In the unknowns' own units (the Jacobian's columns are scaled by f0, f0, l0).
            let mut d = [step[0] * f0, step[1] * f0, step[2] * l0];
            // Quadratic convergence (the Jacobian is exact): after a step below 1e-7 of the
            // unknowns the error is ~1e-14 of them, so that step is taken whole and its shot is
            // the answer once its residual confirms it. Relative to the lateral force (not the
            // force scale), so that tiny loads keep their digits; the axial force relative to
            // the lateral one (it vanishes faster, as y^2).
            let small = step[0].abs() <= 1e-7 * p[0].abs() / f0
                && step[1].abs() <= 1e-7 * (p[0].abs() + p[1].abs()) / f0
                && step[2].abs() <= 1e-7 * p[2] / l0;
            if !(d[0].is_finite() && d[1].is_finite() && d[2].is_finite()) {
                break;
            }
            let mut accepted = false;
            for _ in 0..MAX_HALVINGS {
                let q = [p[0] + d[0], p[1] + d[1], p[2] + d[2]];
                if q[2] > 0.0 {
                    let s = if small {
                        self.shoot::<NZ>(x_r, y, q[0], q[1], q[2], true)
                    } else {
                        self.shoot::<NZ_NEWTON>(x_r, y, q[0], q[1], q[2], false)
                    };
                    let rq = residual(&s, &q);
                    // Close to the root the step is taken whole (the residual is then near
                    // round-off and need not decrease).
                    if small || (norm(&rq).is_finite() && norm(&rq) < norm(&r)) {
                        (p, shot, r) = (q, s, rq);
                        accepted = true;
                        break;
                    }
                }
                d = [0.5 * d[0], 0.5 * d[1], 0.5 * d[2]];
            }
            if !accepted {
                break;
            }
            if small && norm(&r) <= 1e-11 {
                return Ok(self.finish(x_r, y, &p, &shot, f0, l0, it as u32 + 1));
            }
        }
        Err(ElasticaError::NoConvergence {
            name: "roller lateral position y (shooting)",
            value: y,
            iterations: spent,
        })
    }

    /// The Jacobian of the scaled residual in the scaled unknowns `(a / f0, b / f0, s_c / l0)`,
    /// and the scaled residual's derivatives in `(x_r, y)` (per m, unscaled inputs).
    fn jacobian(
        &self,
        shot: &Shot,
        p: &[f64; 3],
        f0: f64,
        l0: f64,
    ) -> ([[f64; 3]; 3], [[f64; 2]; 3]) {
        let z = &shot.z;
        let (a, b) = (p[0], p[1]);
        let (cs, sn) = (z[2], z[3]);
        // Columns a, b, X(0), Y(0): (dX, dY, dc, ds), and d(a s - b c) along each.
        let col = |j: usize| {
            let k = SENS + 4 * j;
            (z[k], z[k + 1], a * z[k + 3] - b * z[k + 2])
        };
        let (xa, ya, ra) = col(0);
        let (xb, yb, rb) = col(1);
        let (xx, yx, rx) = col(2);
        let (xy, yy, ry) = col(3);
        // At s_c: X' = -c, Y' = -s, (a s - b c)' = kappa (a c + b s).
        let kappa = (a * z[0] + b * z[1]) / shot.ei_end;
        let j = [
            [xa / l0 * f0, xb / l0 * f0, -cs],
            [ya / l0 * f0, yb / l0 * f0, -sn],
            [sn + ra, -cs + rb, kappa * (a * cs + b * sn) / f0 * l0],
        ];
        let dxy = [[xx / l0, xy / l0], [yx / l0, yy / l0], [rx / f0, ry / f0]];
        (j, dxy)
    }

    #[allow(clippy::too_many_arguments)]
    fn finish(
        &self,
        x_r: f64,
        y: f64,
        p: &[f64; 3],
        shot: &Shot,
        f0: f64,
        l0: f64,
        iterations: u32,
    ) -> LeafContact {
        let (j, dxy) = self.jacobian(shot, p, f0, l0);
        // dp/d(x_r, y) = -J^-1 dR/d(x_r, y), in the scaled unknowns.
        let dx = solve3(j, [-dxy[0][0], -dxy[1][0], -dxy[2][0]]);
        let dy = solve3(j, [-dxy[0][1], -dxy[1][1], -dxy[2][1]]);
        let (a, b) = (p[0], p[1]);
        LeafContact {
            x_r,
            y,
            lateral: a,
            axial: b,
            arc_length: p[2],
            angle: libm::atan2(b, a),
            clamp_moment: a * x_r + b * y,
            energy: shot.z[4],
            max_stress: shot.max_stress,
            max_stress_at: shot.max_stress_at,
            dlateral: [dx[0] * f0, dy[0] * f0],
            daxial: [dx[1] * f0, dy[1] * f0],
            darc: [dx[2] * l0, dy[2] * l0],
            iterations,
        }
    }

    /// The closed form of a uniform leaf whose small-deflection compliance at `x_r` is this
    /// leaf's: `EI_eff = x_r^3 / (3 C(x_r))`.
    fn closed_form_start(&self, x_r: f64, y: f64) -> [f64; 3] {
        let (c, _) = self.sec.compliance(x_r);
        let ei = x_r * x_r * x_r / (3.0 * c);
        let u = (y / x_r).min(0.95 * roller_u_max());
        match contact_state(u) {
            Ok(st) => {
                let f = ei / (x_r * x_r);
                [f * st.lateral, f * st.axial, x_r * st.contact.arc_length]
            }
            // Not reachable for u in [0, u_max); a linear start otherwise.
            Err(_) => [y / c, 0.0, x_r],
        }
    }
}

/// The maximum of the cubic Hermite interpolant on [0, 1] with values `v0`, `v1` and
/// slopes (per unit of the local coordinate) `d0 > 0`, `d1 < 0`, and where it is.
fn hermite_max(v0: f64, v1: f64, d0: f64, d1: f64) -> (f64, f64) {
    let h = |u: f64| {
        let (u2, u3) = (u * u, u * u * u);
        (2.0 * u3 - 3.0 * u2 + 1.0) * v0
            + (u3 - 2.0 * u2 + u) * d0
            + (3.0 * u2 - 2.0 * u3) * v1
            + (u3 - u2) * d1
    };
    // h'(u) = A u^2 + B u + C.
    let qa = 6.0 * (v0 - v1) + 3.0 * (d0 + d1);
    let qb = -6.0 * (v0 - v1) - 4.0 * d0 - 2.0 * d1;
    let qc = d0;
    let mut best = (v0.max(v1), if v0 >= v1 { 0.0 } else { 1.0 });
    let mut try_root = |u: f64| {
        if u > 0.0 && u < 1.0 {
            let v = h(u);
            if v > best.0 {
                best = (v, u);
            }
        }
    };
    if qa.abs() <= 1e-14 * (qb.abs() + qc.abs()) {
        if qb != 0.0 {
            try_root(-qc / qb);
        }
    } else {
        let disc = qb * qb - 4.0 * qa * qc;
        if disc >= 0.0 {
            let sq = sqrt(disc);
            // Stable roots of the quadratic.
            let q = -0.5 * (qb + if qb >= 0.0 { sq } else { -sq });
            try_root(q / qa);
            if q != 0.0 {
                try_root(qc / q);
            }
        }
    }
    best
}

/// Solve `m x = r` (3 x 3) by Gaussian elimination with partial pivoting. A singular `m`
/// gives non-finite values (the caller checks).
fn solve3(mut m: [[f64; 3]; 3], mut r: [f64; 3]) -> [f64; 3] {
    for c in 0..3 {
        let mut piv = c;
        for k in c + 1..3 {
            if m[k][c].abs() > m[piv][c].abs() {
                piv = k;
            }
        }
        m.swap(c, piv);
        r.swap(c, piv);
        let pivot = m[c];
        for k in c + 1..3 {
            let f = m[k][c] / pivot[c];
            for (mk, pj) in m[k].iter_mut().zip(pivot).skip(c) {
                *mk -= f * pj;
            }
            r[k] -= f * r[c];
        }
    }
    let mut x = [0.0; 3];
    for c in (0..3).rev() {
        let mut v = r[c];
        for j in c + 1..3 {
            v -= m[c][j] * x[j];
        }
        x[c] = v / m[c][c];
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ActuatorConfig;
    use crate::mechanism::profile::ProfileKind;

    fn uniform_leaf() -> LeafSprings {
        ActuatorConfig::paper_prototype().leaf
    }

    fn tapered_leaf() -> LeafSprings {
        let mut leaf = uniform_leaf();
        leaf.profile = LeafProfile::Tapered {
            width_tip: 0.006,
            thickness_tip: 0.001,
        };
        leaf
    }

    fn rigidity(leaf: &LeafSprings) -> f64 {
        leaf.youngs_modulus * leaf.width * leaf.thickness.powi(3) / 12.0
    }

    /// Shooting on a uniform leaf against the closed form (Carlson integrals, itself checked
    /// against a 30-digit reference): every output to 1e-12 relative (derivatives relative to
    /// their scale where they cross zero), from roller positions across the travel and beyond
    /// it, up to 85 % of the largest holdable offset, from the cold start and from a neighbour.
    #[test]
    fn uniform_leaf_matches_the_closed_form_to_1e_12() {
        let leaf = uniform_leaf();
        let solver = LeafSolver::new(&leaf);
        let ei = rigidity(&leaf);
        let u_max = roller_u_max();
        let mut worst = 0.0f64;
        for &x in &[0.02, 0.02493, 0.05, 0.07, 0.08989, 0.099] {
            let mut prev: Option<LeafContact> = None;
            for k in 0..=60 {
                let u = 0.85 * u_max * k as f64 / 60.0;
                let st = contact_state(u).unwrap();
                let f = ei / (x * x);
                let last = prev;
                for guess in [None, last.as_ref()] {
                    let c = solver.contact(x, u * x, guess).unwrap();
                    let rel = |a: f64, b: f64, scale: f64| (a - b).abs() / b.abs().max(scale);
                    let errs = [
                        rel(c.lateral / f, st.lateral, 1e-300),
                        rel(c.axial / f, st.axial, 1e-300),
                        rel(c.arc_length / x, st.contact.arc_length, 1e-300),
                        rel(c.angle, st.contact.angle, 1e-300),
                        rel(c.clamp_moment * x / ei, st.clamp_moment, 1e-300),
                        rel(c.energy * x / ei, st.energy, 1e-300),
                        // Dimensionless derivatives are O(1) (3 at u = 0); d lateral / du
                        // crosses zero at the lateral force's peak.
                        rel(c.dlateral[1] * x / f, st.dlateral_du, 1.0),
                        rel(c.daxial[1] * x / f, st.daxial_du, 1.0),
                        // Scaling: lateral = EI/x^2 g(y/x), so d/dx = -(EI/x^3)(2 g + u g').
                        rel(
                            c.dlateral[0] * x / f,
                            -(2.0 * st.lateral + u * st.dlateral_du),
                            1.0,
                        ),
                        rel(
                            c.daxial[0] * x / f,
                            -(2.0 * st.axial + u * st.daxial_du),
                            1.0,
                        ),
                        // Stress at the clamp for a uniform leaf.
                        rel(
                            c.max_stress,
                            leaf.youngs_modulus * leaf.thickness * c.clamp_moment / (2.0 * ei),
                            1e-300,
                        ),
                    ];
                    for (i, e) in errs.iter().enumerate() {
                        assert!(*e <= 1e-12, "x {x} u {u} output {i}: {e:e}");
                        worst = worst.max(*e);
                    }
                    assert!(c.iterations <= 6, "{}", c.iterations);
                    prev = Some(c);
                }
            }
        }
        std::eprintln!("worst relative difference from the closed form {worst:e}");
    }

    /// Breaks of the profile that change nothing (a step of the base section, a table of a
    /// uniform leaf) give the closed form too: the integration splits at every break.
    #[test]
    fn breaks_that_change_nothing_give_the_closed_form() {
        let base = uniform_leaf();
        let ei = rigidity(&base);
        let mut stepped = base;
        stepped.profile = LeafProfile::from_parts(
            ProfileKind::Stepped,
            None,
            None,
            Some(&[0.013, 0.04, 0.061]),
            Some(&[base.width; 3]),
            Some(&[base.thickness; 3]),
            None,
            None,
        )
        .unwrap();
        let mut table = base;
        let s: std::vec::Vec<f64> = (0..=7).map(|k| base.length * k as f64 / 7.0).collect();
        table.profile = LeafProfile::from_parts(
            ProfileKind::Table,
            None,
            None,
            None,
            None,
            Some(&[base.thickness; 8]),
            Some(&s),
            Some(&[ei; 8]),
        )
        .unwrap();
        for leaf in [stepped, table] {
            leaf.profile.validate(&leaf).unwrap();
            let solver = LeafSolver::new(&leaf);
            for &x in &[0.03, 0.06, 0.085] {
                for &u in &[0.1, 0.4, 0.7] {
                    let c = solver.contact(x, u * x, None).unwrap();
                    let st = contact_state(u).unwrap();
                    let f = ei / (x * x);
                    assert!((c.lateral / f / st.lateral - 1.0).abs() < 1e-12);
                    assert!((c.axial / f / st.axial - 1.0).abs() < 1e-12);
                    assert!((c.energy * x / ei / st.energy - 1.0).abs() < 1e-12);
                }
            }
        }
    }

    /// Independent of the Jacobian: the forces are the derivatives of the strain energy (virtual
    /// work: `dU/dy = F_lateral`, `dU/dx_r = -F_axial`), and the analytic derivatives match
    /// central differences, on a tapered leaf (width 9 -> 6 mm, thickness 1.5 -> 1 mm).
    #[test]
    fn tapered_leaf_forces_are_energy_derivatives() {
        let leaf = tapered_leaf();
        let solver = LeafSolver::new(&leaf);
        for &(x, y) in &[(0.03, 0.004), (0.05, 0.012), (0.085, 0.03), (0.09, 0.012)] {
            let c = solver.contact(x, y, None).unwrap();
            let at = |x: f64, y: f64| solver.contact(x, y, Some(&c)).unwrap();
            let h = 1e-6 * x;
            let (px, mx, py, my) = (at(x + h, y), at(x - h, y), at(x, y + h), at(x, y - h));
            let d = |a: f64, b: f64| (a - b) / (2.0 * h);
            let close = |a: f64, b: f64, scale: f64| (a - b).abs() <= 1e-7 * scale;
            let fs = c.lateral.abs() + c.axial.abs();
            assert!(close(d(py.energy, my.energy), c.lateral, fs), "{x} {y}");
            assert!(close(d(px.energy, mx.energy), -c.axial, fs), "{x} {y}");
            let ks = fs / x;
            assert!(close(d(py.lateral, my.lateral), c.dlateral[1], ks));
            assert!(close(d(px.lateral, mx.lateral), c.dlateral[0], ks));
            assert!(close(d(py.axial, my.axial), c.daxial[1], ks));
            assert!(close(d(px.axial, mx.axial), c.daxial[0], ks));
            assert!(close(d(py.arc_length, my.arc_length), c.darc[1], 1.0));
            assert!(close(d(px.arc_length, mx.arc_length), c.darc[0], 1.0));
            // The contact force is normal to the leaf: tan(angle) = axial / lateral.
            assert!((libm::tan(c.angle) - c.axial / c.lateral).abs() < 1e-12);
        }
    }

    /// At small offsets the shooting solution is the linear beam: `F = y / C(x)` with the
    /// profile's compliance (an independent quadrature).
    #[test]
    fn small_offsets_give_the_linear_beam() {
        let leaf = tapered_leaf();
        let solver = LeafSolver::new(&leaf);
        for &x in &[0.03, 0.06, 0.09] {
            let (cx, _) = solver.sections().compliance(x);
            let c0 = solver.contact(x, 0.0, None).unwrap();
            assert!((c0.dlateral[1] * cx - 1.0).abs() < 1e-12, "{x}");
            assert_eq!((c0.lateral, c0.axial, c0.energy), (0.0, 0.0, 0.0));
            // Tiny offsets keep their digits (the convergence test is relative to the force):
            // F = y / C (1 + O((y / x)^2)).
            for y in [1e-12 * x, 1e-7 * x] {
                let c = solver.contact(x, y, None).unwrap();
                assert!((c.lateral * cx / y - 1.0).abs() < 1e-12, "{x} {y}");
            }
        }
    }

    /// A tapered leaf's peak stress moves off the clamp in soft settings: the solver's peak is
    /// the largest stress along the leaf (checked against a dense scan of shots).
    #[test]
    fn peak_stress_is_the_largest_along_the_leaf() {
        let mut leaf = uniform_leaf();
        leaf.profile = LeafProfile::Tapered {
            width_tip: 0.009,
            thickness_tip: 0.0006,
        };
        let solver = LeafSolver::new(&leaf);
        let (x, y) = (0.089, 0.03);
        let c = solver.contact(x, y, None).unwrap();
        assert!(c.max_stress_at > 0.005, "{}", c.max_stress_at);
        // Dense scan: integrate the converged solution to s and evaluate the stress there.
        let e = leaf.youngs_modulus;
        let mut dense = 0.0f64;
        for k in 0..=400 {
            let s = c.arc_length * k as f64 / 400.0;
            let sh = solver.shoot::<NZ>(x, y, c.lateral, c.axial, s, false);
            let p = solver.sections().piece_at(s);
            dense = dense.max(stress(p, e, s, &sh.z, c.lateral, c.axial).0);
        }
        assert!(
            c.max_stress >= dense * (1.0 - 1e-6),
            "{} {dense}",
            c.max_stress
        );
        assert!(
            c.max_stress <= dense * (1.0 + 1e-4),
            "{} {dense}",
            c.max_stress
        );
    }

    /// Beyond the largest offset a roller can hold there is no equilibrium: a named error after
    /// bounded work, never a hang or a NaN.
    #[test]
    fn no_equilibrium_is_a_named_error() {
        let solver = LeafSolver::new(&tapered_leaf());
        for y in [2.0 * 0.05, 10.0] {
            match solver.contact(0.05, y, None) {
                Err(ElasticaError::NoConvergence { value, .. }) => assert_eq!(value, y),
                other => panic!("{other:?}"),
            }
        }
        assert!(matches!(
            solver.contact(f64::NAN, 0.01, None),
            Err(ElasticaError::OutOfRange { name: "x_r", .. })
        ));
        assert!(matches!(
            solver.contact(0.05, -0.01, None),
            Err(ElasticaError::OutOfRange { name: "y", .. })
        ));
    }
}
