//! Precomputed maps of the large deflection model over roller position x deflection, with
//! allocation-free, bounded-time lookups for the 1 ms loop.
//!
//! Layout: a uniform grid `x_r in [x_min, x_max]` (nx nodes) by `q in [0, q_max]` (nq nodes);
//! negative `q` uses the symmetry of the mechanism (torque odd, axial force and energy even).
//! Each node stores, per channel, the value and its derivatives `[f, df/dx, df/dq, d2f/dxdq]`
//! and the lookup is the bicubic Hermite interpolant of those (C1 across cells).
//!
//! Channels and where the node derivatives come from:
//! - torque: `tau`, `dtau/dx` and `dtau/dq` (the stiffness) analytic from [`Vsam::ldm`];
//!   the cross derivative by fourth-order finite differences of the analytic stiffness along x.
//! - axial force: likewise.
//! - energy `U`: all four exact, since `dU/dq = tau`, `dU/dx = -F_ax` and `d2U/dxdq = dtau/dx`.
//!
//! The stiffness a lookup returns is the exact q-derivative of the torque interpolant, so the
//! two are consistent (integrating the looked-up stiffness over q gives the looked-up torque).

#[cfg(feature = "alloc")]
use crate::vsam::{LdmPoint, Vsam};
#[cfg(feature = "alloc")]
use crate::{config::ActuatorConfig, error::MapError};
#[cfg(feature = "alloc")]
use alloc::vec::Vec;

/// Node data of one channel: `[f, df/dx, df/dq, d2f/dxdq]`.
pub type Node = [f64; 4];

/// The grid of a map: uniform in roller position and deflection.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Grid {
    /// First roller position, m.
    pub x_min: f64,
    /// Last roller position, m.
    pub x_max: f64,
    /// Number of roller positions (>= 4).
    pub nx: usize,
    /// Largest tabulated deflection, rad (the grid starts at 0).
    pub q_max: f64,
    /// Number of deflections (>= 4).
    pub nq: usize,
}

impl Grid {
    /// Roller position of column `i`, m.
    #[inline]
    pub fn x(&self, i: usize) -> f64 {
        self.x_min + (self.x_max - self.x_min) * i as f64 / (self.nx - 1) as f64
    }
    /// Deflection of row `j`, rad.
    #[inline]
    pub fn q(&self, j: usize) -> f64 {
        self.q_max * j as f64 / (self.nq - 1) as f64
    }
    /// Grid spacing in x, m.
    #[inline]
    pub fn hx(&self) -> f64 {
        (self.x_max - self.x_min) / (self.nx - 1) as f64
    }
    /// Grid spacing in q, rad.
    #[inline]
    pub fn hq(&self) -> f64 {
        self.q_max / (self.nq - 1) as f64
    }
    /// Number of nodes.
    #[inline]
    pub fn len(&self) -> usize {
        self.nx * self.nq
    }
    /// Whether the grid has no nodes (never true for a valid grid).
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// What a lookup returns: the spring torque, its stiffness and the motor-2 load at `(x_r, q)`.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Lookup {
    /// Spring torque `tau_s`, Nm.
    pub torque: f64,
    /// Stiffness `d tau_s / dq` of the interpolant, Nm/rad.
    pub stiffness: f64,
    /// Total axial roller force, N (positive toward the free end).
    pub axial_force: f64,
    /// Torque motor 2 must apply to hold the rollers, `-eta F_ax`, Nm (Eq. 1's `tau_s^dis`).
    pub motor2_torque: f64,
    /// False when `(x_r, q)` was outside the grid: `x_r` is clamped to the roller travel and
    /// `|q| > q_max` is extended linearly with the edge stiffness.
    pub in_range: bool,
}

/// A borrowed, read-only map: what the loop holds. Works without `alloc` (the tables may be
/// `static` arrays in firmware). Build it with [`MapView::new`] (which checks the table sizes)
/// or [`TorqueMap::view`].
#[derive(Clone, Copy, Debug)]
pub struct MapView<'a> {
    /// The grid.
    pub grid: Grid,
    /// Ball-screw transmission `eta`, m/rad (turns axial force into motor-2 torque).
    pub eta: f64,
    torque: &'a [Node],
    axial: &'a [Node],
    energy: &'a [Node],
    safe: &'a [f64],
    /// Per-cell monomial coefficients (torque `[x^i q^j]`, i, j < 4; axial force j < 5), derived
    /// from the nodes by [`TorqueMap`]: the fast path of [`MapView::lookup`].
    cells: Option<&'a [Cell2]>,
    hx: f64,
    hq: f64,
    inv_hx: f64,
    inv_hq: f64,
    /// `nx - 1` (the last node, as a float), `nx - 2` and `nq - 2` (the last cells).
    top_x: f64,
    last_x: u32,
    last_q: u32,
}

/// Coefficients of one cell: one aligned block of 256 bytes. In local coordinates `(tx, tq)`
/// in [0, 1]^2, `ta[i][j] = [t, a]` holds the coefficients of `tx^i tq^j` in the torque (`t`)
/// and in the axial force (`a`). Exception: the first q-cell uses the even basis
/// `{tq^2, tq^4}` for the axial force (no `tq`, `tq^3` terms), and there `ta[i][3][1]`
/// multiplies `tx^i tq^4`.
///
/// The layout serves the lookup's evaluation order: first reduce along x (independent cubics in
/// `tx`, one row per power of `tx`), then the q polynomials; torque and axial force side by side,
/// so both channels are one two-lane (SSE2) evaluation with no shuffles, bit for bit the scalar
/// formulas. Measured with callgrind on `examples/cg_loop.rs` against separate torque and axial
/// blocks (whose coefficients the compiler paired with unpack instructions): 178 -> 120
/// instructions per plant lookup, 13,199 -> 10,992 per closed-loop millisecond.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(128))]
pub struct Cell2 {
    /// `[torque, axial force]` coefficients of `tx^i tq^j` (`tq^4` for the axial force in slot
    /// 3 of the first q-cell).
    pub ta: [[[f64; 2]; 4]; 4],
}

/// `2^52`: adding it to a float in `[0, 2^51)` rounds that to an integer held in the low
/// mantissa bits (a float-to-index conversion without the saturating `as` casts).
const ROUND: f64 = 4_503_599_627_370_496.0;

/// Cell index and local coordinate of the grid coordinate `f` (in steps, `0 <= f <= last + 1`
/// or NaN) on an axis whose last cell is `last`. The index is the integer nearest to `f - 1/2`,
/// clamped to `[0, last]`: `floor(f)` except at an integer `f`, where it may be `f - 1` with local
/// coordinate 1 (the same point of the C1 interpolant). Exact: `f - index` has no rounding.
/// A NaN `f` gives index 0 and a NaN local coordinate (so the result is NaN).
#[inline(always)]
fn split(f: f64, last: u32) -> (usize, f64) {
    let r = f - 0.5;
    // A select that compiles to maxsd (NaN goes to 0).
    let r = if r > 0.0 { r } else { 0.0 };
    let i = ((r + ROUND).to_bits() as u32).min(last);
    (i as usize, f - f64::from(i))
}

/// The x reduction of one channel of a cell: the coefficients of `tq^j` at `tx` (`tx2 = tx^2`),
/// four independent cubics in Estrin's scheme (pairs, then the squared variable: Horner's
/// operation count, half its dependency chain).
#[inline(always)]
fn reduce_x(rows: &[[[f64; 2]; 4]; 4], tx: f64, tx2: f64) -> [[f64; 2]; 4] {
    let mut p = [[0.0; 2]; 4];
    for (k, pk) in p.iter_mut().enumerate() {
        for (l, v) in pk.iter_mut().enumerate() {
            *v = (rows[3][k][l] * tx + rows[2][k][l]) * tx2 + (rows[1][k][l] * tx + rows[0][k][l]);
        }
    }
    p
}

/// Lane `l` of a reduced pair row: `0` the torque, `1` the axial force.
#[inline(always)]
fn lane(p: &[[f64; 2]; 4], l: usize) -> [f64; 4] {
    [p[0][l], p[1][l], p[2][l], p[3][l]]
}

/// Torque value and d/dtq from the reduced torque row `p` at `tq` (`tq2 = tq^2`).
#[inline(always)]
fn torque_q(p: &[f64; 4], tq: f64, tq2: f64) -> (f64, f64) {
    let t = (p[3] * tq + p[2]) * tq2 + (p[1] * tq + p[0]);
    let dt = (3.0 * p[3]) * tq2 + ((p[2] + p[2]) * tq + p[1]);
    (t, dt)
}

/// Axial value from the reduced axial row `p`; `first` for the first q-cell (even basis, see
/// [`Cell2`]): the top term is `p3 tq^3`, or `p3 tq^4` in the first q-cell.
#[inline(always)]
fn axial_q(p: &[f64; 4], tq: f64, tq2: f64, first: bool) -> f64 {
    let top = if first { tq2 } else { tq };
    (p[3] * top + p[2]) * tq2 + (p[1] * tq + p[0])
}

/// d/dtq of [`axial_q`].
#[inline(always)]
fn axial_dq(p: &[f64; 4], tq: f64, tq2: f64, first: bool) -> f64 {
    let top_d = if first { 4.0 * tq2 * tq } else { 3.0 * tq2 };
    p[3] * top_d + ((p[2] + p[2]) * tq + p[1])
}

/// Monomial coefficients of the cubic Hermite basis on [0, 1]: value at 0, slope at 0, value at
/// 1, slope at 1.
#[cfg(feature = "alloc")]
const HERMITE_POLY: [[f64; 5]; 4] = [
    [1.0, 0.0, -3.0, 2.0, 0.0],
    [0.0, 1.0, -2.0, 1.0, 0.0],
    [0.0, 0.0, 3.0, -2.0, 0.0],
    [0.0, 0.0, -1.0, 1.0, 0.0],
];
/// The even first-cell basis in q: nothing from q = 0, value `2t^2 - t^4`, slope `(t^4 - t^2)/2`.
#[cfg(feature = "alloc")]
const EVEN_POLY: [[f64; 5]; 4] = [
    [0.0; 5],
    [0.0; 5],
    [0.0, 0.0, 2.0, 0.0, -1.0],
    [0.0, 0.0, -0.5, 0.0, 0.5],
];

/// Monomial coefficients `a[i][j]` of the bicubic Hermite patch of one channel in cell `(i, j)`.
#[cfg(feature = "alloc")]
fn patch(nodes: &[Node], g: &Grid, i: usize, j: usize, even_first: bool) -> [[f64; 5]; 4] {
    let (hx, hq) = (g.hx(), g.hq());
    let qpoly = if even_first && j == 0 {
        &EVEN_POLY
    } else {
        &HERMITE_POLY
    };
    let mut a = [[0.0; 5]; 4];
    for ea in 0..2 {
        for eb in 0..2 {
            let n = &nodes[(i + ea) * g.nq + j + eb];
            // (x basis, q basis, weight) for [f, f_x, f_q, f_xq].
            let terms = [
                (&HERMITE_POLY[2 * ea], &qpoly[2 * eb], n[0]),
                (&HERMITE_POLY[2 * ea + 1], &qpoly[2 * eb], n[1] * hx),
                (&HERMITE_POLY[2 * ea], &qpoly[2 * eb + 1], n[2] * hq),
                (
                    &HERMITE_POLY[2 * ea + 1],
                    &qpoly[2 * eb + 1],
                    n[3] * hx * hq,
                ),
            ];
            for (px, pq, w) in terms {
                for (ix, cx) in px.iter().take(4).enumerate() {
                    for (iq, cq) in pq.iter().enumerate() {
                        a[ix][iq] += w * cx * cq;
                    }
                }
            }
        }
    }
    a
}

/// Hermite basis of one axis at one lookup: value weights and q-derivative weights per node
/// slot `[value at start, slope at start, value at end, slope at end]`, slopes pre-scaled.
#[derive(Clone, Copy)]
struct Basis {
    wx: [f64; 4],
    wq: [f64; 4],
    dwq: [f64; 4],
}

#[inline(always)]
fn hermite(t: f64) -> ([f64; 4], [f64; 4]) {
    let t2 = t * t;
    let t3 = t2 * t;
    (
        [
            2.0 * t3 - 3.0 * t2 + 1.0,
            t3 - 2.0 * t2 + t,
            -2.0 * t3 + 3.0 * t2,
            t3 - t2,
        ],
        [
            6.0 * t2 - 6.0 * t,
            3.0 * t2 - 4.0 * t + 1.0,
            -6.0 * t2 + 6.0 * t,
            3.0 * t2 - 2.0 * t,
        ],
    )
}

#[inline(always)]
fn even_first_cell(t: f64) -> ([f64; 4], [f64; 4]) {
    let t2 = t * t;
    let t3 = t2 * t;
    let t4 = t2 * t2;
    (
        [0.0, 0.0, 2.0 * t2 - t4, 0.5 * (t4 - t2)],
        [0.0, 0.0, 4.0 * t - 4.0 * t3, 2.0 * t3 - t],
    )
}

/// Cell coordinates of a lookup: indices, local coordinates and spacings.
#[derive(Clone, Copy)]
struct Cell {
    i: usize,
    j: usize,
    tx: f64,
    tq: f64,
    /// `|q| - q_max` when beyond the table (linear extension), else 0.
    beyond: f64,
    /// The sign bit of `q` (the torque is odd: its sign is `q`'s).
    sign: u64,
    in_range: bool,
}

/// `v` with the sign bit `sign` applied: `-v` when `q < 0`, a one-cycle XOR where a multiply
/// by `-1` would be four on the loop's dependency chain (same value; `q = -0` gives `-0`).
#[inline(always)]
fn odd(sign: u64, v: f64) -> f64 {
    f64::from_bits(v.to_bits() ^ sign)
}

/// The linear extension beyond `q_max`: `v + slope * beyond`, or `v` itself inside the table
/// (no add on the chain; the two differ only for `v = -0`).
#[inline(always)]
fn extend(v: f64, slope: f64, beyond: f64) -> f64 {
    if beyond != 0.0 {
        v + slope * beyond
    } else {
        v
    }
}

impl<'a> MapView<'a> {
    /// A view over node tables laid out as [`TorqueMap`] stores them (`nx * nq` nodes per
    /// channel, index `i * nq + j`, and `nx` safe deflections). `None` if a size is wrong or the
    /// grid is degenerate.
    pub fn new(
        grid: Grid,
        eta: f64,
        torque: &'a [Node],
        axial: &'a [Node],
        energy: &'a [Node],
        safe: &'a [f64],
    ) -> Option<Self> {
        let n = grid.nx.checked_mul(grid.nq)?;
        let ok = (4..=1 << 31).contains(&grid.nx)
            && (4..=1 << 31).contains(&grid.nq)
            && grid.x_max > grid.x_min
            && grid.q_max > 0.0
            && torque.len() == n
            && axial.len() == n
            && energy.len() == n
            && safe.len() == grid.nx;
        if !ok {
            return None;
        }
        let (hx, hq) = (grid.hx(), grid.hq());
        Some(MapView {
            grid,
            eta,
            torque,
            axial,
            energy,
            safe,
            cells: None,
            hx,
            hq,
            inv_hx: 1.0 / hx,
            inv_hq: 1.0 / hq,
            top_x: (grid.nx - 1) as f64,
            last_x: (grid.nx - 2) as u32,
            last_q: (grid.nq - 2) as u32,
        })
    }

    /// Cell coefficients matching the nodes (see [`TorqueMap`]); `None` if the size is wrong.
    pub fn with_cells(mut self, cells: &'a [Cell2]) -> Option<Self> {
        if cells.len() != (self.grid.nx - 1) * (self.grid.nq - 1) {
            return None;
        }
        self.cells = Some(cells);
        Some(self)
    }

    #[inline(always)]
    fn cell(&self, x_r: f64, q: f64) -> Cell {
        let g = &self.grid;
        // x in steps, clamped to the roller travel; a NaN stays NaN (and reaches the result
        // through the local coordinate).
        let fx = (x_r - g.x_min) * self.inv_hx;
        let fx = if fx < 0.0 {
            0.0
        } else if fx > self.top_x {
            self.top_x
        } else {
            fx
        };
        let sign = q.to_bits() & (1 << 63);
        let aq = q.abs();
        let q_in = aq <= g.q_max;
        // NaN and infinite deflections propagate into the result (no silent finite value).
        let (aq, beyond) = if q_in {
            (aq, 0.0)
        } else {
            (g.q_max, aq - g.q_max)
        };
        let (i, tx) = split(fx, self.last_x);
        let (j, tq) = split(aq * self.inv_hq, self.last_q);
        Cell {
            i,
            j,
            tx,
            tq,
            beyond,
            sign,
            in_range: (x_r >= g.x_min) & (x_r <= g.x_max) & q_in,
        }
    }

    /// The Hermite weights of a cell. For an `even` channel (axial force, energy: `f(0) =
    /// f_q(0) = 0`, `f ~ a q^2 + b q^4`) the first q-cell uses the even basis `{q^2, q^4}` fitted
    /// to the node at `q = h`, which a cubic cannot represent: it would leave a relative error
    /// `~ (h/scale)^2` next to `q = 0`.
    #[inline(always)]
    fn basis(&self, c: &Cell, even: bool) -> Basis {
        let (bx, _) = hermite(c.tx);
        let (bq, dq) = if even && c.j == 0 {
            even_first_cell(c.tq)
        } else {
            hermite(c.tq)
        };
        let (hx, hq, ihq) = (self.hx, self.hq, self.inv_hq);
        Basis {
            wx: [bx[0], hx * bx[1], bx[2], hx * bx[3]],
            wq: [bq[0], hq * bq[1], bq[2], hq * bq[3]],
            dwq: [dq[0] * ihq, dq[1], dq[2] * ihq, dq[3]],
        }
    }

    /// Bicubic Hermite value and q-derivative of one channel in a cell.
    #[inline(always)]
    fn eval(&self, nodes: &[Node], c: &Cell, b: &Basis) -> (f64, f64) {
        let k00 = c.i * self.grid.nq + c.j;
        let k10 = k00 + self.grid.nq;
        // Two bounds checks instead of four: each row pair is contiguous.
        let (r0, r1) = (&nodes[k00..k00 + 2], &nodes[k10..k10 + 2]);
        let n = [&r0[0], &r0[1], &r1[0], &r1[1]];
        let mut v = 0.0;
        let mut d = 0.0;
        for a in 0..2 {
            let (wx, wxd) = (b.wx[2 * a], b.wx[2 * a + 1]);
            for e in 0..2 {
                let nd = n[a * 2 + e];
                // Combine along x first: value- and slope-in-q coefficients of this q end.
                let fv = nd[0] * wx + nd[1] * wxd;
                let fd = nd[2] * wx + nd[3] * wxd;
                v += fv * b.wq[2 * e] + fd * b.wq[2 * e + 1];
                d += fv * b.dwq[2 * e] + fd * b.dwq[2 * e + 1];
            }
        }
        (v, d)
    }

    /// The cell coefficients of `c` (fast path), if the view has them.
    #[inline(always)]
    fn cell2(&self, c: &Cell) -> Option<&'a Cell2> {
        match self.cells {
            Some(cells) => Some(&cells[c.i * (self.grid.nq - 1) + c.j]),
            None => None,
        }
    }

    /// Torque (before the sign and the linear extension) and stiffness in a cell.
    #[inline(always)]
    fn torque_at(&self, c: &Cell) -> (f64, f64) {
        match self.cell2(c) {
            Some(cc) => {
                let p = reduce_x(&cc.ta, c.tx, c.tx * c.tx);
                let (t, k) = torque_q(&lane(&p, 0), c.tq, c.tq * c.tq);
                (t, k * self.inv_hq)
            }
            None => self.eval(self.torque, c, &self.basis(c, false)),
        }
    }

    /// Axial force and its q-derivative in a cell, node path.
    #[inline(always)]
    fn axial_nodes(&self, c: &Cell) -> (f64, f64) {
        self.eval(self.axial, c, &self.basis(c, c.j == 0))
    }

    /// Spring torque and stiffness at `(x_r, q)`: [`lookup`](Self::lookup) without the axial
    /// force (what the motor-1 side needs), bit for bit the same two numbers.
    #[inline]
    pub fn torque_stiffness(&self, x_r: f64, q: f64) -> (f64, f64) {
        let c = self.cell(x_r, q);
        let (t, k) = self.torque_at(&c);
        (odd(c.sign, extend(t, k, c.beyond)), k)
    }

    /// Spring torque, axial force and `in_range` at `(x_r, q)`: [`lookup`](Self::lookup)'s
    /// values without the stiffness (what the plant's right-hand side needs), bit for bit the
    /// same numbers. The slopes are evaluated only beyond `q_max` (linear extension).
    #[inline(always)]
    pub fn torque_axial(&self, x_r: f64, q: f64) -> (f64, f64, bool) {
        let c = self.cell(x_r, q);
        let (torque, axial) = match self.cell2(&c) {
            Some(cc) => {
                let (tx, tq) = (c.tx, c.tq);
                let (tx2, tq2) = (tx * tx, tq * tq);
                let first = c.j == 0;
                let p = reduce_x(&cc.ta, tx, tx2);
                // Both channels in lanes: `(p3 top + p2) tq^2 + (p1 tq + p0)` with `top = tq`,
                // or `tq^2` for the axial force in the first q-cell (what `axial_q` computes).
                let top = [tq, if first { tq2 } else { tq }];
                let v: [f64; 2] = core::array::from_fn(|l| {
                    (p[3][l] * top[l] + p[2][l]) * tq2 + (p[1][l] * tq + p[0][l])
                });
                let (t, a) = (v[0], v[1]);
                let (pt, pa) = (lane(&p, 0), lane(&p, 1));
                if c.beyond != 0.0 {
                    let (_, k) = torque_q(&pt, tq, tq2);
                    let ad = axial_dq(&pa, tq, tq2, first) * self.inv_hq;
                    (
                        odd(c.sign, extend(t, k * self.inv_hq, c.beyond)),
                        extend(a, ad, c.beyond),
                    )
                } else {
                    // What `extend` gives inside the table, without its slopes.
                    (odd(c.sign, t), a)
                }
            }
            None => {
                let (t, k) = self.torque_at(&c);
                let (a, ad) = self.axial_nodes(&c);
                (odd(c.sign, extend(t, k, c.beyond)), extend(a, ad, c.beyond))
            }
        };
        (torque, axial, c.in_range)
    }

    /// Torque, stiffness and motor-2 load at roller position `x_r` (m) and deflection `q` (rad).
    /// Bounded time (no search, no loop over data), no allocation.
    #[inline]
    pub fn lookup(&self, x_r: f64, q: f64) -> Lookup {
        let c = self.cell(x_r, q);
        let (t, k, a, ad) = match self.cell2(&c) {
            Some(cc) => {
                // One x reduction serves both channels (lanes 0 and 1).
                let (tq, tq2) = (c.tq, c.tq * c.tq);
                let p = reduce_x(&cc.ta, c.tx, c.tx * c.tx);
                let (t, k) = torque_q(&lane(&p, 0), tq, tq2);
                let pa = lane(&p, 1);
                let first = c.j == 0;
                let ad = if c.beyond != 0.0 {
                    axial_dq(&pa, tq, tq2, first) * self.inv_hq
                } else {
                    0.0
                };
                (t, k * self.inv_hq, axial_q(&pa, tq, tq2, first), ad)
            }
            None => {
                let (t, k) = self.torque_at(&c);
                let (a, ad) = self.axial_nodes(&c);
                (t, k, a, ad)
            }
        };
        let torque = odd(c.sign, extend(t, k, c.beyond));
        let axial_force = extend(a, ad, c.beyond);
        Lookup {
            torque,
            stiffness: k,
            axial_force,
            motor2_torque: -self.eta * axial_force,
            in_range: c.in_range,
        }
    }

    /// Elastic energy stored in the leaves at `(x_r, q)`, J (exact-derivative interpolant of U,
    /// whose q-derivative is the torque).
    #[inline]
    pub fn energy(&self, x_r: f64, q: f64) -> f64 {
        let c = self.cell(x_r, q);
        let (u, t) = self.eval(self.energy, &c, &self.basis(&c, true));
        if c.beyond > 0.0 {
            let (_, k) = self.eval(self.torque, &c, &self.basis(&c, false));
            u + t * c.beyond + 0.5 * k * c.beyond * c.beyond
        } else {
            u
        }
    }

    /// Safe deflection at roller position `x_r` (m), rad: linear between the tabulated columns.
    pub fn safe_deflection(&self, x_r: f64) -> f64 {
        let g = &self.grid;
        let fx = ((x_r - g.x_min) * self.inv_hx).clamp(0.0, (g.nx - 1) as f64);
        let i = (fx as usize).min(g.nx - 2);
        let t = fx - i as f64;
        self.safe[i] * (1.0 - t) + self.safe[i + 1] * t
    }

    /// Zero-deflection stiffness at `x_r` (the interpolant along the q = 0 row), Nm/rad.
    pub fn zero_deflection_stiffness(&self, x_r: f64) -> f64 {
        self.torque_stiffness(x_r, 0.0).1
    }

    /// The roller position whose zero-deflection stiffness is `k` (Nm/rad): bisection on the
    /// monotone q = 0 row to 1e-12 of the travel (bounded: at most 64 interpolant evaluations).
    /// `k` outside the tabulated range is clamped; `None` if `k` is not finite.
    pub fn roller_for_stiffness(&self, k: f64) -> Option<f64> {
        if !k.is_finite() {
            return None;
        }
        let g = &self.grid;
        let (mut lo, mut hi) = (g.x_min, g.x_max);
        if k >= self.zero_deflection_stiffness(lo) {
            return Some(lo);
        }
        if k <= self.zero_deflection_stiffness(hi) {
            return Some(hi);
        }
        for _ in 0..64 {
            let mid = 0.5 * (lo + hi);
            if self.zero_deflection_stiffness(mid) > k {
                lo = mid;
            } else {
                hi = mid;
            }
            if hi - lo <= 1e-12 * (g.x_max - g.x_min) {
                break;
            }
        }
        Some(0.5 * (lo + hi))
    }

    /// Batched lookup over slices (all of one length): what the bindings call with numpy
    /// arrays. Returns the number of points that were outside the grid (clamped / extended).
    pub fn lookup_into(
        &self,
        x_r: &[f64],
        q: &[f64],
        torque: &mut [f64],
        stiffness: &mut [f64],
        motor2: &mut [f64],
    ) -> usize {
        let n = x_r.len();
        assert!(q.len() == n && torque.len() == n && stiffness.len() == n && motor2.len() == n);
        let mut outside = 0;
        // Zipped iterators: no per-element bounds checks.
        let outs = torque
            .iter_mut()
            .zip(stiffness.iter_mut())
            .zip(motor2.iter_mut());
        for ((&x, &q), ((t, k), m)) in x_r.iter().zip(q).zip(outs) {
            let l = self.lookup(x, q);
            *t = l.torque;
            *k = l.stiffness;
            *m = l.motor2_torque;
            outside += usize::from(!l.in_range);
        }
        outside
    }

    /// Batched [`energy`](Self::energy).
    pub fn energy_into(&self, x_r: &[f64], q: &[f64], out: &mut [f64]) {
        assert!(x_r.len() == q.len() && q.len() == out.len());
        for i in 0..out.len() {
            out[i] = self.energy(x_r[i], q[i]);
        }
    }
}

/// Options of [`TorqueMap::build`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BuildOptions {
    /// Roller positions (>= 4), across the configured roller travel.
    pub nx: usize,
    /// Deflections (>= 4), from 0 to `q_max`.
    pub nq: usize,
    /// Largest deflection, rad; `None`: 1.1 x the configured deflection hard stop, so that a
    /// simulated hard-stop penetration stays inside the table.
    pub q_max: Option<f64>,
}

impl Default for BuildOptions {
    fn default() -> Self {
        BuildOptions {
            nx: 256,
            nq: 256,
            q_max: None,
        }
    }
}

/// An owning torque map (needs `alloc`); [`TorqueMap::view`] gives the loop's [`MapView`].
#[cfg(feature = "alloc")]
#[derive(Clone, Debug, PartialEq)]
pub struct TorqueMap {
    pub(crate) config: ActuatorConfig,
    pub(crate) grid: Grid,
    pub(crate) torque: Vec<Node>,
    pub(crate) axial: Vec<Node>,
    pub(crate) energy: Vec<Node>,
    pub(crate) safe: Vec<f64>,
    /// Derived from the nodes (not stored in files): the lookup's fast path.
    cells: Vec<Cell2>,
}

#[cfg(feature = "alloc")]
impl TorqueMap {
    /// Tabulate the large deflection model of `config` (validated here).
    pub fn build(config: &ActuatorConfig, opts: BuildOptions) -> Result<Self, MapError> {
        let vsam = Vsam::new(config)?;
        let cap = config.vsam.deflection_limit;
        let q_max = opts.q_max.unwrap_or(1.1 * cap);
        for (name, v) in [("nx", opts.nx), ("nq", opts.nq)] {
            if !(4..=4096).contains(&v) {
                return Err(MapError::OutOfRange {
                    name,
                    value: v as f64,
                    min: 4.0,
                    max: 4096.0,
                });
            }
        }
        if !(q_max.is_finite() && q_max > 0.0 && q_max < 1.5) {
            return Err(MapError::OutOfRange {
                name: "q_max",
                value: q_max,
                min: 0.0,
                max: 1.5,
            });
        }
        let (x_min, x_max) = vsam.roller_limits();
        let grid = Grid {
            x_min,
            x_max,
            nx: opts.nx,
            q_max,
            nq: opts.nq,
        };
        let n = grid.len();
        let mut points: Vec<LdmPoint> = Vec::with_capacity(n);
        for i in 0..grid.nx {
            for j in 0..grid.nq {
                points.push(vsam.ldm(grid.x(i), grid.q(j))?);
            }
        }
        let cross = |f: fn(&LdmPoint) -> f64| -> Vec<f64> { d_dx(&grid, &points, f) };
        let k_x = cross(|p| p.stiffness);
        let a_x = cross(|p| p.daxial_dq);
        let mut torque = Vec::with_capacity(n);
        let mut axial = Vec::with_capacity(n);
        let mut energy = Vec::with_capacity(n);
        for (idx, p) in points.iter().enumerate() {
            torque.push([p.torque, p.dtorque_dx, p.stiffness, k_x[idx]]);
            axial.push([p.axial_force, p.daxial_dx, p.daxial_dq, a_x[idx]]);
            energy.push([p.energy, -p.axial_force, p.torque, p.dtorque_dx]);
        }
        let safe = (0..grid.nx)
            .map(|i| vsam.safe_deflection(grid.x(i)).0)
            .collect();
        Ok(TorqueMap::from_tables(
            *config, grid, torque, axial, energy, safe,
        ))
    }

    /// Assemble a map from node tables (validated sizes are the caller's duty), deriving the
    /// per-cell coefficients of the fast lookup path.
    pub(crate) fn from_tables(
        config: ActuatorConfig,
        grid: Grid,
        torque: Vec<Node>,
        axial: Vec<Node>,
        energy: Vec<Node>,
        safe: Vec<f64>,
    ) -> Self {
        let mut cells = Vec::with_capacity((grid.nx - 1) * (grid.nq - 1));
        for i in 0..grid.nx - 1 {
            for j in 0..grid.nq - 1 {
                let t = patch(&torque, &grid, i, j, false);
                let a = patch(&axial, &grid, i, j, true);
                let mut c = Cell2 {
                    ta: [[[0.0; 2]; 4]; 4],
                };
                for ix in 0..4 {
                    for jq in 0..4 {
                        c.ta[ix][jq] = [t[ix][jq], a[ix][jq]];
                    }
                    if j == 0 {
                        // Even basis: only tq^2 and tq^4 (EVEN_POLY), so the tq^3 slot is free.
                        debug_assert!(a[ix][1] == 0.0 && a[ix][3] == 0.0);
                        c.ta[ix][3][1] = a[ix][4];
                    } else {
                        debug_assert!(a[ix][4] == 0.0);
                    }
                }
                cells.push(c);
            }
        }
        TorqueMap {
            config,
            grid,
            torque,
            axial,
            energy,
            safe,
            cells,
        }
    }

    /// The borrowed view the loop uses.
    #[inline]
    pub fn view(&self) -> MapView<'_> {
        MapView::new(
            self.grid,
            self.config.eta(),
            &self.torque,
            &self.axial,
            &self.energy,
            &self.safe,
        )
        .and_then(|v| v.with_cells(&self.cells))
        .expect("an owned map's tables match its grid")
    }

    /// The view without the per-cell coefficients (the node path, as firmware with only the node
    /// tables would run it): for tests that both paths agree.
    pub fn node_view(&self) -> MapView<'_> {
        MapView::new(
            self.grid,
            self.config.eta(),
            &self.torque,
            &self.axial,
            &self.energy,
            &self.safe,
        )
        .expect("an owned map's tables match its grid")
    }

    /// The configuration the map was built from.
    pub fn config(&self) -> &ActuatorConfig {
        &self.config
    }

    /// The grid.
    pub fn grid(&self) -> Grid {
        self.grid
    }

    /// See [`MapView::lookup`].
    #[inline]
    pub fn lookup(&self, x_r: f64, q: f64) -> Lookup {
        self.view().lookup(x_r, q)
    }
}

/// Fourth-order finite difference in x of `f` over the node table (one-sided at the edges).
#[cfg(feature = "alloc")]
fn d_dx(grid: &Grid, points: &[LdmPoint], f: fn(&LdmPoint) -> f64) -> Vec<f64> {
    let (nx, nq, h) = (grid.nx, grid.nq, grid.hx());
    let at = |i: usize, j: usize| f(&points[i * nq + j]);
    let mut out = Vec::with_capacity(points.len());
    for i in 0..nx {
        for j in 0..nq {
            let d = if nx < 5 {
                // Too few columns for a five-point stencil: second order.
                if i == 0 {
                    (at(1, j) - at(0, j)) / h
                } else if i == nx - 1 {
                    (at(i, j) - at(i - 1, j)) / h
                } else {
                    (at(i + 1, j) - at(i - 1, j)) / (2.0 * h)
                }
            } else if i >= 2 && i + 2 < nx {
                (at(i - 2, j) - 8.0 * at(i - 1, j) + 8.0 * at(i + 1, j) - at(i + 2, j)) / (12.0 * h)
            } else if i < 2 {
                // Forward, fourth order, evaluated at node i with the five nodes i0..i0+4.
                let s = i as f64;
                fivepoint(|k| at(k, j), 0, s, h)
            } else {
                let s = (i - (nx - 5)) as f64;
                fivepoint(|k| at(k, j), nx - 5, s, h)
            };
            out.push(d);
        }
    }
    out
}

/// Derivative at offset `s` (in steps) from node `i0` of the quartic through nodes `i0..i0+4`.
#[cfg(feature = "alloc")]
fn fivepoint<F: Fn(usize) -> f64>(f: F, i0: usize, s: f64, h: f64) -> f64 {
    // Lagrange basis derivatives on nodes 0..4 at position s.
    let mut d = 0.0;
    for k in 0..5 {
        let mut num_sum = 0.0;
        let mut denom = 1.0;
        for m in 0..5 {
            if m != k {
                denom *= k as f64 - m as f64;
                let mut prod = 1.0;
                for l in 0..5 {
                    if l != k && l != m {
                        prod *= s - l as f64;
                    }
                }
                num_sum += prod;
            }
        }
        d += f(i0 + k) * num_sum / denom;
    }
    d / h
}

#[cfg(all(test, feature = "alloc"))]
mod tests {
    use super::*;

    /// `torque_stiffness` and `torque_axial` give `lookup`'s numbers bit for bit, on both paths,
    /// inside, at the edges, beyond the table, and for NaN and infinite inputs.
    #[test]
    fn partial_lookups_agree_with_lookup_bit_for_bit() {
        let cfg = ActuatorConfig::paper_prototype();
        let opts = BuildOptions {
            nx: 12,
            nq: 10,
            q_max: None,
        };
        let map = TorqueMap::build(&cfg, opts).unwrap();
        let g = map.grid();
        let mut s = 0x1234_5678_u64;
        let mut next = || {
            s = s
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut pts = Vec::new();
        for _ in 0..20_000 {
            let x = g.x_min - 0.002 + (g.x_max - g.x_min + 0.004) * next();
            let q = (2.4 * next() - 1.2) * g.q_max;
            pts.push((x, q));
        }
        let specials = [
            0.0,
            -0.0,
            g.q_max,
            -g.q_max,
            g.q(1),
            -g.q(1),
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        for x in [
            g.x_min,
            g.x_max,
            g.x(3),
            0.5 * (g.x_min + g.x_max),
            f64::NAN,
        ] {
            for q in specials {
                pts.push((x, q));
            }
        }
        let bits = |v: f64| if v.is_nan() { u64::MAX } else { v.to_bits() };
        for view in [map.view(), map.node_view()] {
            for &(x, q) in &pts {
                let l = view.lookup(x, q);
                let (t, k) = view.torque_stiffness(x, q);
                let (t2, a, r) = view.torque_axial(x, q);
                let ctx = (x, q, l, t, k, t2, a, r);
                assert_eq!(bits(t), bits(l.torque), "{ctx:?}");
                assert_eq!(bits(k), bits(l.stiffness), "{ctx:?}");
                assert_eq!(bits(t2), bits(l.torque), "{ctx:?}");
                assert_eq!(bits(a), bits(l.axial_force), "{ctx:?}");
                assert_eq!(r, l.in_range, "{ctx:?}");
            }
        }
    }
}
