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

#[cfg(feature = "std")]
pub mod io;

#[cfg(feature = "alloc")]
use crate::mechanism::vsam::{LdmHint, LdmPoint, Vsam};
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
/// in [0, 1]^2, with `t_j` and `a_j` the coefficients of `tx^i tq^j` in the torque and in the
/// axial force, the registers `[t_0, t_2], [t_1, t_3], [a_0, a_2], [a_1, a_3]` (`m = 0..4`) of
/// power `i` are `regs[m][i]`: the torque's in the first 128 bytes (two cache lines, all that
/// [`MapView::torque_stiffness`] reads), the axial force's in the other two. Exception: the first q-cell uses the even basis `{tq^2, tq^4}` for the axial force (no `tq`,
/// `tq^3` terms), and there the slot of `a_3` holds the coefficient of `tx^i tq^4`.
///
/// The layout serves the lookup's evaluation order: first reduce along x (independent cubics in
/// `tx`, one row per power of `tx`, two q-powers per register), then the q polynomials
/// `(p_3 tq + p_2) tq^2 + (p_1 tq + p_0)`, whose inner pair `[p_1 tq + p_0, p_3 tq + p_2]` is one
/// two-lane (SSE2) multiply-add of the registers `[p_1, p_3]` and `[p_0, p_2]`; bit for bit the
/// scalar formulas. Measured with callgrind on `examples/cg_loop.rs`: pairing the channels
/// `[torque, axial]` per register instead of separate torque and axial blocks (whose
/// coefficients the compiler paired with unpack instructions) took a plant lookup from 178 to
/// 120 instructions and the closed-loop millisecond from 13,199 to 10,992; pairing q-powers
/// keeps the plant's lookup at two more instructions than that and halves the torque-only
/// reduction of [`MapView::torque_stiffness`] (whose single torque lane the compiler had
/// gathered from the channel pairs with two loads and a shuffle per register), which then also
/// reads half the cache lines.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(128))]
pub struct Cell2 {
    /// `regs[m][i]`: register `m` of `[[t_0, t_2], [t_1, t_3], [a_0, a_2], [a_1, a_3]]` for the
    /// power `tx^i` (`a_3` is the `tq^4` coefficient of the axial force in the first q-cell).
    pub regs: [[[f64; 2]; 4]; 4],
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

/// The x reduction of a cell: the coefficients of `tq^j` at `tx` (`tx2 = tx^2`), in the
/// registers of [`Cell2`] (`[[t_0, t_2], [t_1, t_3], [a_0, a_2], [a_1, a_3]]`): eight independent
/// cubics in Estrin's scheme (pairs, then the squared variable: Horner's operation count, half
/// its dependency chain).
#[inline(always)]
fn reduce_x(regs: &[[[f64; 2]; 4]; 4], tx: f64, tx2: f64) -> [[f64; 2]; 4] {
    let mut p = [[0.0; 2]; 4];
    for (r, pk) in regs.iter().zip(p.iter_mut()) {
        for (l, v) in pk.iter_mut().enumerate() {
            *v = (r[3][l] * tx + r[2][l]) * tx2 + (r[1][l] * tx + r[0][l]);
        }
    }
    p
}

/// Channel `l` of a reduced cell, `[p_0, p_1, p_2, p_3]`: `0` the torque, `1` the axial force.
#[inline(always)]
fn lane(p: &[[f64; 2]; 4], l: usize) -> [f64; 4] {
    let (even, odd) = (p[2 * l], p[2 * l + 1]);
    [even[0], odd[0], even[1], odd[1]]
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

/// Torque and axial values from a reduced cell `p` (see [`reduce_x`]) at `tq` (`tq2 = tq^2`):
/// `(p3 top + p2) tq^2 + (p1 tq + p0)` with `top = tq`, or `tq^2` for the axial force in the
/// first q-cell (what [`torque_q`] and [`axial_q`] compute for the values).
#[inline(always)]
fn pair_values(p: &[[f64; 2]; 4], tq: f64, tq2: f64, first: bool) -> [f64; 2] {
    let top = if first { tq2 } else { tq };
    // `[p1 tq + p0, p3 top + p2]` per channel.
    let zt = [p[1][0] * tq + p[0][0], p[1][1] * tq + p[0][1]];
    let za = [p[3][0] * tq + p[2][0], p[3][1] * top + p[2][1]];
    [zt[1] * tq2 + zt[0], za[1] * tq2 + za[0]]
}

/// The values of a cell's two channels at `(tx, tq)`, `[torque, axial force]`, with the sign
/// bit of `sign_of` applied to the torque: [`reduce_x`], [`pair_values`] and [`odd`], bit for
/// bit. On x86_64 written with SSE2 intrinsics (the x86_64 baseline), which fixes the register
/// use of the plant's inlined lookup: left to itself, the compiler's vectorizer gathered the
/// coefficients lane by lane (two loads and a shuffle per register, ~10 more instructions per
/// lookup) and moved the torque through an integer register for its sign. The portable
/// version elsewhere, and in tests on x86_64.
#[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
#[allow(unsafe_code)]
#[inline(always)]
fn cell_values(cc: &Cell2, tx: f64, tq: f64, first: bool, sign_of: f64) -> [f64; 2] {
    use core::arch::x86_64::{
        __m128d, _mm_add_pd, _mm_and_pd, _mm_load_pd, _mm_mul_pd, _mm_set1_pd, _mm_set_pd,
        _mm_set_sd, _mm_storeu_pd, _mm_unpackhi_pd, _mm_unpacklo_pd, _mm_xor_pd,
    };
    let (tx2, tq2) = (tx * tx, tq * tq);
    let mut out = [0.0; 2];
    // SAFETY: the cfg above compiles this only where the target enables SSE2 (the x86_64
    // baseline; a soft-float target such as x86_64-unknown-none takes the portable version); `Cell2` is aligned to 128 bytes, so each `[f64; 2]` pair of `regs` is 16-byte
    // aligned as `_mm_load_pd` requires, and the pointers come from references (valid for
    // reads of 16 bytes); `out` is two writable f64 for `_mm_storeu_pd` (no alignment needed).
    unsafe {
        let ld = |i: usize, m: usize| _mm_load_pd(cc.regs[m][i].as_ptr());
        let (vx, vx2) = (_mm_set1_pd(tx), _mm_set1_pd(tx2));
        // `(r3 tx + r2) tx^2 + (r1 tx + r0)` per lane, as `reduce_x`.
        let p: [__m128d; 4] = core::array::from_fn(|m| {
            _mm_add_pd(
                _mm_mul_pd(_mm_add_pd(_mm_mul_pd(ld(3, m), vx), ld(2, m)), vx2),
                _mm_add_pd(_mm_mul_pd(ld(1, m), vx), ld(0, m)),
            )
        });
        // As `pair_values`: `[p1 tq + p0, p3 top + p2]` per channel, then the high lanes times
        // `tq^2` plus the low lanes, both channels in one register (`_mm_set_pd` takes the
        // high lane first).
        let top = if first { tq2 } else { tq };
        let zt = _mm_add_pd(_mm_mul_pd(p[1], _mm_set1_pd(tq)), p[0]);
        let za = _mm_add_pd(_mm_mul_pd(p[3], _mm_set_pd(top, tq)), p[2]);
        let v = _mm_add_pd(
            _mm_mul_pd(_mm_unpackhi_pd(zt, za), _mm_set1_pd(tq2)),
            _mm_unpacklo_pd(zt, za),
        );
        // `odd`: XOR the torque with `[sign bit of sign_of, 0]`.
        let sign = _mm_and_pd(_mm_set_sd(sign_of), _mm_set_sd(-0.0));
        _mm_storeu_pd(out.as_mut_ptr(), _mm_xor_pd(v, sign));
    }
    out
}

/// Torque, its `tq`-derivative and the axial force in a cell at `(tx, tq)`: [`reduce_x`], then
/// [`torque_q`] and [`axial_q`], bit for bit, written with SSE2 intrinsics on x86_64 like
/// [`cell_values`] (left to itself, the compiler regathered the coefficients lane by lane).
/// A caller that drops the axial force gets the torque-only code (the compiler removes it).
#[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
#[allow(unsafe_code)]
#[inline(always)]
fn cell_all(cc: &Cell2, tx: f64, tq: f64, first: bool) -> (f64, f64, f64) {
    use core::arch::x86_64::{
        __m128d, _mm_add_pd, _mm_add_sd, _mm_cvtsd_f64, _mm_load_pd, _mm_mul_pd, _mm_mul_sd,
        _mm_set1_pd, _mm_set_pd, _mm_set_sd, _mm_unpackhi_pd, _mm_unpacklo_pd,
    };
    // SAFETY: as in `cell_values`: the cfg above guarantees SSE2 and every pair of the 128-byte
    // aligned `Cell2` is 16-byte aligned for `_mm_load_pd` (read through a reference).
    unsafe {
        let ld = |i: usize, m: usize| _mm_load_pd(cc.regs[m][i].as_ptr());
        let (vx, vx2) = (_mm_set1_pd(tx), _mm_set1_pd(tx * tx));
        // `[p0, p2]` and `[p1, p3]` of the torque, then of the axial force, as `reduce_x`.
        let p: [__m128d; 4] = core::array::from_fn(|m| {
            _mm_add_pd(
                _mm_mul_pd(_mm_add_pd(_mm_mul_pd(ld(3, m), vx), ld(2, m)), vx2),
                _mm_add_pd(_mm_mul_pd(ld(1, m), vx), ld(0, m)),
            )
        });
        let (vq, tq2) = (_mm_set1_pd(tq), tq * tq);
        // Values `(p3 top + p2) tq^2 + (p1 tq + p0)` as in `cell_values`: `[torque, axial]`.
        let top = if first { tq2 } else { tq };
        let zt = _mm_add_pd(_mm_mul_pd(p[1], vq), p[0]);
        let za = _mm_add_pd(_mm_mul_pd(p[3], _mm_set_pd(top, tq)), p[2]);
        let v = _mm_add_pd(
            _mm_mul_pd(_mm_unpackhi_pd(zt, za), _mm_set1_pd(tq2)),
            _mm_unpacklo_pd(zt, za),
        );
        // `dt = (3 p3) tq^2 + ((p2 + p2) tq + p1)` of the torque, in scalars (low lanes).
        let (p1, p2, p3) = (
            p[1],
            _mm_unpackhi_pd(p[0], p[0]),
            _mm_unpackhi_pd(p[1], p[1]),
        );
        let inner = _mm_add_sd(_mm_mul_sd(_mm_add_sd(p2, p2), vq), p1);
        let dt = _mm_add_sd(
            _mm_mul_sd(_mm_mul_sd(_mm_set_sd(3.0), p3), _mm_set_sd(tq2)),
            inner,
        );
        let a = _mm_unpackhi_pd(v, v);
        (_mm_cvtsd_f64(v), _mm_cvtsd_f64(dt), _mm_cvtsd_f64(a))
    }
}

/// Portable [`cell_all`].
#[cfg(any(test, not(all(target_arch = "x86_64", target_feature = "sse2"))))]
#[inline(always)]
fn cell_all_portable(cc: &Cell2, tx: f64, tq: f64, first: bool) -> (f64, f64, f64) {
    let p = reduce_x(&cc.regs, tx, tx * tx);
    let tq2 = tq * tq;
    let (t, dt) = torque_q(&lane(&p, 0), tq, tq2);
    (t, dt, axial_q(&lane(&p, 1), tq, tq2, first))
}

#[cfg(not(all(target_arch = "x86_64", target_feature = "sse2")))]
use cell_all_portable as cell_all;

/// Portable [`cell_values`] (the same operations in the same order).
#[cfg(any(test, not(all(target_arch = "x86_64", target_feature = "sse2"))))]
#[inline(always)]
fn cell_values_portable(cc: &Cell2, tx: f64, tq: f64, first: bool, sign_of: f64) -> [f64; 2] {
    let p = reduce_x(&cc.regs, tx, tx * tx);
    let [t, a] = pair_values(&p, tq, tq * tq, first);
    [odd(sign_of.to_bits() & (1 << 63), t), a]
}

#[cfg(not(all(target_arch = "x86_64", target_feature = "sse2")))]
use cell_values_portable as cell_values;

/// How many points ahead [`MapView::lookup_into`] prefetches: enough lookups (~30 ns each) to
/// cover a DRAM access (~100 ns) with a few cells in flight.
const PREFETCH_AHEAD: usize = 8;

/// Prefetch the four 64-byte lines of a cell (`_mm_prefetch`, SSE, part of the x86_64
/// baseline): a hint, which changes no result.
#[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
#[allow(unsafe_code)]
#[inline(always)]
fn prefetch_cell(cc: &Cell2) {
    use core::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
    let p = (cc as *const Cell2).cast::<i8>();
    for line in 0..core::mem::size_of::<Cell2>() / 64 {
        // SAFETY: compiled only where the target enables SSE2 (and so SSE; the cfg above); a
        // prefetch reads nothing and cannot fault, and the offsets are < size_of::<Cell2>(), so
        // the address stays inside the referenced cell.
        unsafe { _mm_prefetch::<_MM_HINT_T0>(p.wrapping_add(64 * line)) };
    }
}

/// The portable [`prefetch_cell`]: nothing (the batch gives the same results, without the
/// overlap of memory accesses).
#[cfg(not(all(target_arch = "x86_64", target_feature = "sse2")))]
#[inline(always)]
fn prefetch_cell(_: &Cell2) {}

/// The cell a run of nearby lookups expects to stay in, for
/// [`MapView::torque_axial_near`]: a cache that changes no result. A new cursor (`default`)
/// holds no cell, so its first lookup takes the full path and remembers the cell it found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cursor {
    /// Column and row of the cell as floats (NaN in a new cursor: every test fails).
    fi: f64,
    fj: f64,
    /// The same as integers.
    i: u32,
    j: u32,
}

impl Default for Cursor {
    fn default() -> Self {
        Cursor {
            fi: f64::NAN,
            fj: f64::NAN,
            i: 0,
            j: 0,
        }
    }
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
        let sign = q.to_bits() & (1 << 63);
        let aq = q.abs();
        let q_in = aq <= g.q_max;
        // NaN and infinite deflections propagate into the result (no silent finite value).
        let (aq, beyond) = if q_in {
            (aq, 0.0)
        } else {
            (g.q_max, aq - g.q_max)
        };
        let (i, tx, j, tq) = self.coords(x_r, aq);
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

    /// Cell indices and local coordinates of `(x_r, aq)` with `0 <= aq <= q_max` (or NaN).
    #[inline(always)]
    fn coords(&self, x_r: f64, aq: f64) -> (usize, f64, usize, f64) {
        // x in steps, clamped to the roller travel; a NaN stays NaN (and reaches the result
        // through the local coordinate).
        let fx = (x_r - self.grid.x_min) * self.inv_hx;
        let fx = if fx < 0.0 {
            0.0
        } else if fx > self.top_x {
            self.top_x
        } else {
            fx
        };
        let (i, tx) = split(fx, self.last_x);
        let (j, tq) = split(aq * self.inv_hq, self.last_q);
        (i, tx, j, tq)
    }

    /// The fast path's cell of `(x_r, q)` inside the table: its coefficients, `tx`, `tq` (as
    /// [`cell`](Self::cell) gives them) and whether it is in the first q-row. `None` off the
    /// roller travel, beyond `q_max` (NaN included) or without cell coefficients: the general
    /// path then (one branch, so the fast path carries neither the clamp nor the linear
    /// extension's selects, and its `in_range` is true).
    #[inline(always)]
    fn inside(&self, x_r: f64, q: f64) -> Option<(&'a Cell2, f64, f64, bool)> {
        let cells = self.cells?;
        let g = &self.grid;
        let aq = q.abs();
        if !((aq <= g.q_max) & (x_r >= g.x_min) & (x_r <= g.x_max)) {
            return None;
        }
        // `x_r >= x_min` makes `fx >= +0`, so `cell`'s clamp is only the upper one here.
        let fx = (x_r - g.x_min) * self.inv_hx;
        let fx = if fx > self.top_x { self.top_x } else { fx };
        let (i, tx) = split(fx, self.last_x);
        let (j, tq) = split(aq * self.inv_hq, self.last_q);
        Some((&cells[i * (g.nq - 1) + j], tx, tq, j == 0))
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
                let (t, k, _) = cell_all(cc, c.tx, c.tq, c.j == 0);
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
        match self.inside(x_r, q) {
            // What the general path gives inside the table (no linear extension).
            Some((cc, tx, tq, first)) => {
                let (t, k, _) = cell_all(cc, tx, tq, first);
                (odd(q.to_bits() & (1 << 63), t), k * self.inv_hq)
            }
            None => self.torque_stiffness_general(x_r, q),
        }
    }

    /// [`torque_stiffness`](Self::torque_stiffness) by the general path.
    #[inline(never)]
    fn torque_stiffness_general(&self, x_r: f64, q: f64) -> (f64, f64) {
        let c = self.cell(x_r, q);
        let (t, k) = self.torque_at(&c);
        (odd(c.sign, extend(t, k, c.beyond)), k)
    }

    /// Spring torque, axial force and `in_range` at `(x_r, q)`: [`lookup`](Self::lookup)'s
    /// values without the stiffness (what the plant's right-hand side needs), bit for bit the
    /// same numbers. The slopes are evaluated only beyond `q_max` (linear extension).
    #[inline(always)]
    pub fn torque_axial(&self, x_r: f64, q: f64) -> (f64, f64, bool) {
        match self.inside(x_r, q) {
            // What the general path gives inside the table, without the slopes.
            Some((cc, tx, tq, first)) => {
                let [t, a] = cell_values(cc, tx, tq, first, q);
                (t, a, true)
            }
            None => self.torque_axial_general(x_r, q),
        }
    }

    /// [`torque_axial`](Self::torque_axial) by the general path.
    #[inline(never)]
    fn torque_axial_general(&self, x_r: f64, q: f64) -> (f64, f64, bool) {
        let c = self.cell(x_r, q);
        let (torque, axial) = match self.cell2(&c) {
            Some(cc) => {
                let (tx, tq) = (c.tx, c.tq);
                let (tx2, tq2) = (tx * tx, tq * tq);
                let first = c.j == 0;
                let p = reduce_x(&cc.regs, tx, tx2);
                let [t, a] = pair_values(&p, tq, tq2, first);
                let (pt, pa) = (lane(&p, 0), lane(&p, 1));
                let (_, k) = torque_q(&pt, tq, tq2);
                let ad = axial_dq(&pa, tq, tq2, first) * self.inv_hq;
                (
                    odd(c.sign, extend(t, k * self.inv_hq, c.beyond)),
                    extend(a, ad, c.beyond),
                )
            }
            None => {
                let (t, k) = self.torque_at(&c);
                let (a, ad) = self.axial_nodes(&c);
                (odd(c.sign, extend(t, k, c.beyond)), extend(a, ad, c.beyond))
            }
        };
        (torque, axial, c.in_range)
    }

    /// [`torque_axial`](Self::torque_axial) with a [`Cursor`]: bit for bit the same numbers,
    /// for a run of lookups that mostly stay in one cell (the plant's RK4 stages). When the point
    /// lies strictly inside the cursor's cell (and inside the table), the local coordinates are
    /// `f - i` with the cell's `i` known beforehand, which is exactly what the full path computes
    /// there (its index rounding gives that `i` for every `f` in `(i, i + 1)`); the tests are
    /// compares beside the arithmetic, so the cell's coefficients load before the point is known
    /// and the rounding to an index leaves the dependency chain. Otherwise (another cell, a node
    /// line, beyond `q_max`, NaN, no cell coefficients in the view) it takes the full path and the
    /// cursor moves to the cell found there.
    #[inline(always)]
    pub fn torque_axial_near(&self, cur: &mut Cursor, x_r: f64, q: f64) -> (f64, f64, bool) {
        let g = &self.grid;
        let fx = (x_r - g.x_min) * self.inv_hx;
        let aq = q.abs();
        let q_in = aq <= g.q_max;
        let (tx, tq) = (fx - cur.fi, aq * self.inv_hq - cur.fj);
        // `i <= last` keeps a cursor made by another view from naming a cell outside this grid.
        let hit = (tx > 0.0)
            & (tx < 1.0)
            & (tq > 0.0)
            & (tq < 1.0)
            & q_in
            & (cur.i <= self.last_x)
            & (cur.j <= self.last_q);
        let cells = match self.cells {
            Some(cells) if hit => cells,
            _ => return self.torque_axial_miss(cur, x_r, q),
        };
        let cc = &cells[cur.i as usize * (g.nq - 1) + cur.j as usize];
        // Inside the table, as `torque_axial` gives it (no linear extension).
        let [t, a] = cell_values(cc, tx, tq, cur.j == 0, q);
        (t, a, (x_r >= g.x_min) & (x_r <= g.x_max))
    }

    /// The full path of [`torque_axial_near`](Self::torque_axial_near); moves the cursor to
    /// the cell of `(x_r, q)`. Out of line: the near path's test is a branch, not a select.
    #[cold]
    #[inline(never)]
    fn torque_axial_miss(&self, cur: &mut Cursor, x_r: f64, q: f64) -> (f64, f64, bool) {
        let c = self.cell(x_r, q);
        *cur = Cursor {
            fi: c.i as f64,
            fj: c.j as f64,
            i: c.i as u32,
            j: c.j as u32,
        };
        self.torque_axial(x_r, q)
    }

    /// Torque, stiffness and motor-2 load at roller position `x_r` (m) and deflection `q` (rad).
    /// Bounded time (no search, no loop over data), no allocation.
    #[inline]
    pub fn lookup(&self, x_r: f64, q: f64) -> Lookup {
        self.lookup_inline(x_r, q)
    }

    /// [`lookup`](Self::lookup), always inlined (the batch's loop body).
    #[inline(always)]
    fn lookup_inline(&self, x_r: f64, q: f64) -> Lookup {
        match self.inside(x_r, q) {
            // What the general path gives inside the table (no linear extension).
            Some((cc, tx, tq, first)) => {
                let (t, k, a) = cell_all(cc, tx, tq, first);
                Lookup {
                    torque: odd(q.to_bits() & (1 << 63), t),
                    stiffness: k * self.inv_hq,
                    axial_force: a,
                    motor2_torque: -self.eta * a,
                    in_range: true,
                }
            }
            None => self.lookup_general(x_r, q),
        }
    }

    /// [`lookup`](Self::lookup) by the general path.
    #[inline(never)]
    fn lookup_general(&self, x_r: f64, q: f64) -> Lookup {
        let c = self.cell(x_r, q);
        let (t, k, a, ad) = match self.cell2(&c) {
            Some(cc) => {
                // One x reduction serves both channels.
                let (tq, tq2) = (c.tq, c.tq * c.tq);
                let p = reduce_x(&cc.regs, c.tx, c.tx * c.tx);
                let (t, k) = torque_q(&lane(&p, 0), tq, tq2);
                let pa = lane(&p, 1);
                let first = c.j == 0;
                let ad = axial_dq(&pa, tq, tq2, first) * self.inv_hq;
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
        // While point `i` is evaluated, the cell of point `i + PREFETCH_AHEAD` is requested
        // from memory, so that scattered points wait for several cells at once rather than for
        // one after the other. Zipped iterators: no per-element bounds checks.
        let head = n.saturating_sub(PREFETCH_AHEAD);
        let (x0, x1) = x_r.split_at(head);
        let (q0, q1) = q.split_at(head);
        let (t0, t1) = torque.split_at_mut(head);
        let (k0, k1) = stiffness.split_at_mut(head);
        let (m0, m1) = motor2.split_at_mut(head);
        let later = x_r.iter().zip(q).skip(PREFETCH_AHEAD);
        // The last cell asked for: ordered points ask for each cell once.
        let mut asked = usize::MAX;
        let mut outside = 0;
        let outs = t0.iter_mut().zip(k0.iter_mut()).zip(m0.iter_mut());
        for (((&x, &q), (&xa, &qa)), ((t, k), m)) in x0.iter().zip(q0).zip(later).zip(outs) {
            asked = self.prefetch(xa, qa, asked);
            outside += self.lookup_one(x, q, t, k, m);
        }
        let outs = t1.iter_mut().zip(k1.iter_mut()).zip(m1.iter_mut());
        for ((&x, &q), ((t, k), m)) in x1.iter().zip(q1).zip(outs) {
            outside += self.lookup_one(x, q, t, k, m);
        }
        outside
    }

    /// One point of [`lookup_into`](Self::lookup_into): 1 if it was outside the grid.
    #[inline(always)]
    fn lookup_one(&self, x: f64, q: f64, t: &mut f64, k: &mut f64, m: &mut f64) -> usize {
        let l = self.lookup_inline(x, q);
        *t = l.torque;
        *k = l.stiffness;
        *m = l.motor2_torque;
        usize::from(!l.in_range)
    }

    /// Ask for the cell coefficients near `(x_r, q)` to be brought into the cache unless that
    /// cell is `asked` (no effect on any result; nothing without the cell table or off
    /// x86_64). Returns the cell's index.
    #[inline(always)]
    fn prefetch(&self, x_r: f64, q: f64, asked: usize) -> usize {
        let Some(cells) = self.cells else {
            return asked;
        };
        // The cell as `split` finds it, from the unclamped coordinates (beyond the table the
        // index may be another edge cell's, or meaningless past 2^51 steps but clamped: a hint).
        let index = |f: f64, last: u32| {
            let r = f - 0.5;
            let r = if r > 0.0 { r } else { 0.0 };
            ((r + ROUND).to_bits() as u32).min(last)
        };
        let i = index((x_r - self.grid.x_min) * self.inv_hx, self.last_x);
        let j = index(q.abs() * self.inv_hq, self.last_q);
        let k = i as usize * (self.grid.nq - 1) + j as usize;
        if k != asked {
            if let Some(cc) = cells.get(k) {
                prefetch_cell(cc);
            }
        }
        k
    }

    /// Batched [`energy`](Self::energy).
    pub fn energy_into(&self, x_r: &[f64], q: &[f64], out: &mut [f64]) {
        assert!(x_r.len() == q.len() && q.len() == out.len());
        for i in 0..out.len() {
            out[i] = self.energy(x_r[i], q[i]);
        }
    }
}

/// The numbers of grid nodes a map may have along each axis, `[4, 4096]` (4096 x 4096 nodes
/// are 1.6 GB of tables).
pub const NODES: (usize, usize) = (4, 4096);

/// The largest deflection a map may tabulate is below this, rad (the model fails at pi/2).
pub const Q_MAX_LIMIT: f64 = 1.5;

/// Check a number of grid nodes (`name` is `nx` or `nq`) against [`NODES`]; the value is an
/// `f64` so that callers can pass what they were given (negative, fractional, huge) and get
/// the error that names it.
#[cfg(feature = "alloc")]
pub fn check_nodes(name: &'static str, value: f64) -> Result<usize, MapError> {
    let range = crate::error::Range::closed(NODES.0 as f64, NODES.1 as f64);
    if range.contains(value) && value == libm::trunc(value) {
        Ok(value as usize)
    } else {
        Err(MapError::OutOfRange { name, value, range })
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
    /// Tabulate the large deflection model of `config` (validated here): the closed form for
    /// uniform leaves, the shooting solver (`mechanism::leaf`) for any other profile, where each
    /// column's solves start from the previous deflection's solution.
    pub fn build(config: &ActuatorConfig, opts: BuildOptions) -> Result<Self, MapError> {
        let vsam = Vsam::new(config)?;
        let cap = config.vsam.deflection_limit;
        let q_max = opts.q_max.unwrap_or(1.1 * cap);
        check_nodes("nx", opts.nx as f64)?;
        check_nodes("nq", opts.nq as f64)?;
        let q_range = crate::error::Range::open(0.0, Q_MAX_LIMIT);
        if !q_range.contains(q_max) {
            return Err(MapError::OutOfRange {
                name: "q_max",
                value: q_max,
                range: q_range,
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
            // Continuation along the column (ignored by the closed form of uniform leaves).
            let mut hint = LdmHint::default();
            for j in 0..grid.nq {
                points.push(vsam.ldm_near(grid.x(i), grid.q(j), &mut hint)?);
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
                    regs: [[[0.0; 2]; 4]; 4],
                };
                for ix in 0..4 {
                    let a3 = if j == 0 {
                        // Even basis: only tq^2 and tq^4 (EVEN_POLY), so the tq^3 slot is free.
                        debug_assert!(a[ix][1] == 0.0 && a[ix][3] == 0.0);
                        a[ix][4]
                    } else {
                        debug_assert!(a[ix][4] == 0.0);
                        a[ix][3]
                    };
                    let (t, a) = (&t[ix], &a[ix]);
                    let r = [[t[0], t[2]], [t[1], t[3]], [a[0], a[2]], [a[1], a3]];
                    for (m, v) in r.into_iter().enumerate() {
                        c.regs[m][ix] = v;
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

    fn rng(seed: u64) -> impl FnMut() -> f64 {
        let mut s = seed;
        move || {
            s = s
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    fn small_map(nx: usize, nq: usize) -> TorqueMap {
        let opts = BuildOptions {
            nx,
            nq,
            q_max: None,
        };
        TorqueMap::build(&ActuatorConfig::paper_prototype(), opts).unwrap()
    }

    fn bits(v: f64) -> u64 {
        if v.is_nan() {
            u64::MAX
        } else {
            v.to_bits()
        }
    }

    /// `torque_axial_near` gives `torque_axial`'s numbers bit for bit whatever the cursor holds:
    /// along slow walks (mostly hits), across cell edges and node lines, on jumps, beyond the
    /// table, for NaN and infinite inputs, and with a cursor last moved by another map's view.
    #[test]
    fn near_lookups_agree_with_torque_axial_bit_for_bit() {
        let (map, other) = (small_map(12, 10), small_map(20, 16));
        let g = map.grid();
        let mut next = rng(0x9e37_79b9);
        let mut pts = Vec::new();
        // Slow walks (steps of ~1/20 of a cell), some leaving the table.
        for _ in 0..40 {
            let (mut x, mut q) = (
                g.x_min + (g.x_max - g.x_min) * next(),
                (2.0 * next() - 1.0) * g.q_max,
            );
            for _ in 0..200 {
                x += (next() - 0.5) * 0.1 * g.hx();
                q += (next() - 0.5) * 0.1 * g.hq();
                pts.push((x, q));
            }
        }
        // Jumps over and beyond the whole table, node lines and special values.
        for _ in 0..5000 {
            let x = g.x_min - 0.002 + (g.x_max - g.x_min + 0.004) * next();
            pts.push((x, (2.4 * next() - 1.2) * g.q_max));
            let (i, j) = ((next() * 12.0) as usize, (next() * 10.0) as usize);
            pts.push((g.x(i.min(11)), g.q(j.min(9))));
            pts.push((g.x(i.min(11)), -g.q(j.min(9))));
        }
        for x in [g.x_min, g.x_max, 0.5 * (g.x_min + g.x_max), f64::NAN] {
            for q in [
                0.0,
                -0.0,
                g.q_max,
                -g.q_max,
                f64::NAN,
                f64::INFINITY,
                -1e300,
            ] {
                pts.push((x, q));
            }
        }
        for view in [map.view(), map.node_view()] {
            let mut cur = Cursor::default();
            for (n, &(x, q)) in pts.iter().enumerate() {
                if n % 997 == 0 {
                    // A cursor moved by a bigger map's view: must not name a cell here.
                    let og = other.grid();
                    other
                        .view()
                        .torque_axial_near(&mut cur, og.x_max - 1e-4, 0.99 * og.q_max);
                }
                let want = view.torque_axial(x, q);
                let got = view.torque_axial_near(&mut cur, x, q);
                let ctx = (x, q, want, got, cur);
                assert_eq!(bits(got.0), bits(want.0), "{ctx:?}");
                assert_eq!(bits(got.1), bits(want.1), "{ctx:?}");
                assert_eq!(got.2, want.2, "{ctx:?}");
            }
        }
    }

    /// The fast paths inside the table (`inside`, SSE2 on x86_64) give the general paths'
    /// numbers bit for bit, at random points, on node lines and at the edges of the table.
    #[test]
    fn fast_paths_agree_with_the_general_paths_bit_for_bit() {
        let map = small_map(12, 10);
        let (view, g) = (map.view(), map.grid());
        let mut next = rng(3);
        let mut pts = Vec::new();
        for _ in 0..20_000 {
            let x = g.x_min - 0.002 + (g.x_max - g.x_min + 0.004) * next();
            pts.push((x, (2.2 * next() - 1.1) * g.q_max));
            let (i, j) = ((next() * 12.0) as usize, (next() * 10.0) as usize);
            pts.push((
                g.x(i.min(11)),
                g.q(j.min(9)) * if j % 2 == 0 { 1.0 } else { -1.0 },
            ));
        }
        for q in [0.0, -0.0, g.q_max, -g.q_max] {
            for x in [g.x_min, g.x_max, g.x(1)] {
                pts.push((x, q));
            }
        }
        for &(x, q) in &pts {
            let (a, b) = (view.lookup(x, q), view.lookup_general(x, q));
            let ctx = (x, q, a, b);
            assert_eq!(bits(a.torque), bits(b.torque), "{ctx:?}");
            assert_eq!(bits(a.stiffness), bits(b.stiffness), "{ctx:?}");
            assert_eq!(bits(a.axial_force), bits(b.axial_force), "{ctx:?}");
            assert_eq!(bits(a.motor2_torque), bits(b.motor2_torque), "{ctx:?}");
            assert_eq!(a.in_range, b.in_range, "{ctx:?}");
            let (t, k) = view.torque_stiffness(x, q);
            let (t2, k2) = view.torque_stiffness_general(x, q);
            assert_eq!((bits(t), bits(k)), (bits(t2), bits(k2)), "{ctx:?}");
            let (t, f, r) = view.torque_axial(x, q);
            let (t2, f2, r2) = view.torque_axial_general(x, q);
            assert_eq!((bits(t), bits(f), r), (bits(t2), bits(f2), r2), "{ctx:?}");
        }
    }

    /// The SSE2 cell evaluation (x86_64) and the portable one give the same bits.
    #[test]
    fn cell_values_match_the_portable_version() {
        let map = small_map(12, 10);
        let mut next = rng(7);
        for (n, cc) in map.cells.iter().enumerate() {
            for _ in 0..50 {
                let (tx, tq, sign_of) = (next(), next(), next() - 0.5);
                let first = n % 9 == 0;
                let (a, b) = (
                    cell_values(cc, tx, tq, first, sign_of),
                    cell_values_portable(cc, tx, tq, first, sign_of),
                );
                assert_eq!(a.map(bits), b.map(bits), "{n} {tx} {tq}");
            }
        }
    }

    /// The SSE2 evaluation of all three numbers (x86_64) and the portable one give the same
    /// bits.
    #[test]
    fn cell_all_matches_the_portable_version() {
        let map = small_map(12, 10);
        let mut next = rng(5);
        for (n, cc) in map.cells.iter().enumerate() {
            for _ in 0..50 {
                let (tx, tq, first) = (next(), next(), n % 9 == 0);
                let (a, b) = (
                    cell_all(cc, tx, tq, first),
                    cell_all_portable(cc, tx, tq, first),
                );
                let b3 = |v: (f64, f64, f64)| (bits(v.0), bits(v.1), bits(v.2));
                assert_eq!(b3(a), b3(b), "{n} {tx} {tq}");
            }
        }
    }

    /// The batch (with its prefetches) gives `lookup`'s numbers bit for bit and counts the
    /// points outside the grid, for lengths below, at and above the prefetch distance.
    #[test]
    fn lookup_into_agrees_with_lookup_bit_for_bit() {
        let map = small_map(12, 10);
        let g = map.grid();
        let mut next = rng(11);
        for view in [map.view(), map.node_view()] {
            for n in [
                0,
                1,
                PREFETCH_AHEAD - 1,
                PREFETCH_AHEAD,
                PREFETCH_AHEAD + 1,
                3000,
            ] {
                let mut x: Vec<f64> = (0..n)
                    .map(|_| g.x_min - 0.002 + (g.x_max - g.x_min + 0.004) * next())
                    .collect();
                let q: Vec<f64> = (0..n).map(|_| (2.4 * next() - 1.2) * g.q_max).collect();
                if n > 2 {
                    x[1] = f64::NAN;
                }
                let (mut t, mut k, mut m) = (
                    alloc::vec![0.0; n],
                    alloc::vec![0.0; n],
                    alloc::vec![0.0; n],
                );
                let outside = view.lookup_into(&x, &q, &mut t, &mut k, &mut m);
                let mut want_outside = 0;
                for i in 0..n {
                    let l = view.lookup(x[i], q[i]);
                    assert_eq!(bits(t[i]), bits(l.torque), "{i}");
                    assert_eq!(bits(k[i]), bits(l.stiffness), "{i}");
                    assert_eq!(bits(m[i]), bits(l.motor2_torque), "{i}");
                    want_outside += usize::from(!l.in_range);
                }
                assert_eq!(outside, want_outside);
            }
        }
    }
}
