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
//! - axial force and energy (stored in the file as the model gives them, for reference): the
//!   lookups derive both from the torque interpolant, so that the spring is conservative. The
//!   energy is `U(x, q) = int_0^q tau(x, q') dq'` (exact, cell by cell: a column potential at the
//!   nodes, [`TorqueMap`]) and the axial force is `F_ax = -dU/dx = -int_0^q dtau/dx dq'`: the
//!   torque and the axial force are the gradient of one function, and the work they do along any
//!   path is its change (`tests/energy.rs`). In the model `F_ax = -dU/dx` holds exactly, so this
//!   reproduces the model's axial force to the torque interpolant's accuracy.
//!
//! The stiffness a lookup returns is the exact q-derivative of the torque interpolant, so the
//! two are consistent (integrating the looked-up stiffness over q gives the looked-up torque).

#[cfg(feature = "std")]
pub mod io;

#[cfg(feature = "alloc")]
use crate::config::ActuatorConfig;
#[cfg(feature = "alloc")]
use crate::error::MapError;
#[cfg(feature = "alloc")]
use crate::mechanism::vsam::{LdmHint, LdmPoint, Vsam};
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
    safe: &'a [f64],
    /// Per node `[U, dU/dx]`: the torque interpolant's column integral from `q = 0` (see
    /// [`TorqueMap`]); `None`: summed on the fly (the node path, `O(nq)` per lookup).
    potential: Option<&'a [Potential]>,
    /// Per-cell monomial coefficients of the torque and the axial force (see [`Cell2`]),
    /// derived from the nodes by [`TorqueMap`]: the fast path of [`MapView::lookup`].
    cells: Option<&'a [Cell2]>,
    inv_hx: f64,
    inv_hq: f64,
    /// `nx - 1` (the last node, as a float), `nx - 2` and `nq - 2` (the last cells).
    top_x: f64,
    last_x: u32,
    last_q: u32,
}

/// Coefficients of one cell: one aligned block of 384 bytes. In local coordinates `(tx, tq)` in
/// [0, 1]^2, `regs[i][k] = [t_ik, a_ik]` holds the coefficients of `tx^i tq^k` in the torque (the
/// bicubic Hermite interpolant of the torque nodes: `t_ik = 0` for `k > 3`) and in the axial force
/// (`-dU/dx` of the cell's energy `U = U_0(tx) + int_0^tq tau`: quadratic in `tx`, quartic in
/// `tq`, `a_3k = a_i5 = 0`), both in their units (Nm, N). The lookup reduces along x (six two-lane
/// cubics in `tx`) and then evaluates both q polynomials in the two lanes of one register.
///
/// The axial force being minus the x-derivative of the torque's own q-integral is what makes the
/// plant conserve energy with the map spring (`tests/energy.rs`).
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(128))]
pub struct Cell2 {
    /// `regs[i][k]`: `[torque, axial force]` coefficients of `tx^i tq^k`.
    pub regs: [[[f64; 2]; 6]; 4],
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

/// The x reduction of a cell: the `[torque, axial]` coefficients of `tq^k` at `tx`
/// (`tx2 = tx^2`), twelve independent cubics in Estrin's scheme (pairs, then the squared
/// variable: Horner's operation count, half its dependency chain).
#[cfg(any(test, not(all(target_arch = "x86_64", target_feature = "sse2"))))]
#[inline(always)]
fn reduce_x(regs: &[[[f64; 2]; 6]; 4], tx: f64, tx2: f64) -> [[f64; 2]; 6] {
    let mut p = [[0.0; 2]; 6];
    for (k, pk) in p.iter_mut().enumerate() {
        for (l, v) in pk.iter_mut().enumerate() {
            *v = (regs[3][k][l] * tx + regs[2][k][l]) * tx2 + (regs[1][k][l] * tx + regs[0][k][l]);
        }
    }
    p
}

/// `[torque, axial]` values of a reduced cell `p` at `tq` (`tq2 = tq^2`): the quintic
/// `sum p_k tq^k` as `((p5 tq + p4) tq^2 + (p3 tq + p2)) tq^2 + (p1 tq + p0)`, lane by lane.
#[cfg(any(test, not(all(target_arch = "x86_64", target_feature = "sse2"))))]
#[inline(always)]
fn pair_values(p: &[[f64; 2]; 6], tq: f64, tq2: f64) -> [f64; 2] {
    core::array::from_fn(|l| {
        let b0 = p[1][l] * tq + p[0][l];
        let b1 = p[3][l] * tq + p[2][l];
        let b2 = p[5][l] * tq + p[4][l];
        (b2 * tq2 + b1) * tq2 + b0
    })
}

/// `[d torque/dtq, d axial/dtq]` of a reduced cell: `(2 p2 tq + p1) + ((4 p4 tq + 3 p3) + 5 p5
/// tq^2) tq^2`, lane by lane.
#[cfg(any(test, not(all(target_arch = "x86_64", target_feature = "sse2"))))]
#[inline(always)]
fn pair_slopes(p: &[[f64; 2]; 6], tq: f64, tq2: f64) -> [f64; 2] {
    core::array::from_fn(|l| {
        let b0 = (p[2][l] + p[2][l]) * tq + p[1][l];
        let b1 = (4.0 * p[4][l]) * tq + 3.0 * p[3][l];
        (b1 + (5.0 * p[5][l]) * tq2) * tq2 + b0
    })
}

/// The values of a cell's two channels at `(tx, tq)`, `[torque, axial force]`, with the sign
/// bit of `sign_of` applied to the torque: [`reduce_x`], [`pair_values`] and [`odd`], bit for
/// bit. On x86_64 written with SSE2 intrinsics (the x86_64 baseline), which fixes the register
/// use of the plant's inlined lookup (left to itself, the compiler's vectorizer gathered the
/// coefficients lane by lane and moved the torque through an integer register for its sign).
/// The portable version elsewhere, and in tests on x86_64.
#[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
#[allow(unsafe_code)]
#[inline(always)]
fn cell_values(cc: &Cell2, tx: f64, tq: f64, sign_of: f64) -> [f64; 2] {
    use core::arch::x86_64::{_mm_and_pd, _mm_set_sd, _mm_storeu_pd, _mm_xor_pd};
    let mut out = [0.0; 2];
    // SAFETY: the cfg above compiles this only where the target enables SSE2 (the x86_64
    // baseline; a soft-float target such as x86_64-unknown-none takes the portable version);
    // `sse2_values` loads through references into the 128-byte aligned `Cell2` (see there), and
    // `out` is two writable f64 for `_mm_storeu_pd` (no alignment needed).
    unsafe {
        let (v, _) = sse2_reduce_values(cc, tx, tq);
        // `odd`: XOR the torque with `[sign bit of sign_of, 0]`.
        let sign = _mm_and_pd(_mm_set_sd(sign_of), _mm_set_sd(-0.0));
        _mm_storeu_pd(out.as_mut_ptr(), _mm_xor_pd(v, sign));
    }
    out
}

/// The SSE2 x reduction and q values of a cell (see [`reduce_x`], [`pair_values`]): the
/// `[torque, axial]` register and the reduced coefficients.
///
/// # Safety
/// Needs SSE2 (guaranteed by the cfg). Every `[f64; 2]` of `Cell2::regs` is 16-byte aligned
/// (the struct is aligned to 128 bytes and its pairs are 16 bytes), as `_mm_load_pd` requires,
/// and the pointers come from a reference (valid for reads of 16 bytes).
#[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
#[allow(unsafe_code)]
#[inline(always)]
unsafe fn sse2_reduce_values(
    cc: &Cell2,
    tx: f64,
    tq: f64,
) -> (
    core::arch::x86_64::__m128d,
    [core::arch::x86_64::__m128d; 6],
) {
    use core::arch::x86_64::{__m128d, _mm_add_pd, _mm_load_pd, _mm_mul_pd, _mm_set1_pd};
    // SAFETY: see the function's contract.
    unsafe {
        let ld = |i: usize, k: usize| _mm_load_pd(cc.regs[i][k].as_ptr());
        let (vx, vx2) = (_mm_set1_pd(tx), _mm_set1_pd(tx * tx));
        // `(r3 tx + r2) tx^2 + (r1 tx + r0)` per lane, as `reduce_x`.
        let p: [__m128d; 6] = core::array::from_fn(|k| {
            _mm_add_pd(
                _mm_mul_pd(_mm_add_pd(_mm_mul_pd(ld(3, k), vx), ld(2, k)), vx2),
                _mm_add_pd(_mm_mul_pd(ld(1, k), vx), ld(0, k)),
            )
        });
        // As `pair_values`.
        let (vq, vq2) = (_mm_set1_pd(tq), _mm_set1_pd(tq * tq));
        let b0 = _mm_add_pd(_mm_mul_pd(p[1], vq), p[0]);
        let b1 = _mm_add_pd(_mm_mul_pd(p[3], vq), p[2]);
        let b2 = _mm_add_pd(_mm_mul_pd(p[5], vq), p[4]);
        let v = _mm_add_pd(_mm_mul_pd(_mm_add_pd(_mm_mul_pd(b2, vq2), b1), vq2), b0);
        (v, p)
    }
}

/// Torque, its `tq`-derivative, the axial force and its `tq`-derivative in a cell at `(tx, tq)`
/// (all unsigned: the torque's sign is the caller's): [`reduce_x`], [`pair_values`] and
/// [`pair_slopes`], bit for bit, with SSE2 intrinsics on x86_64 like [`cell_values`]. A caller
/// that drops some outputs gets the code without them (the compiler removes it).
#[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
#[allow(unsafe_code)]
#[inline(always)]
fn cell_all(cc: &Cell2, tx: f64, tq: f64) -> (f64, f64, f64, f64) {
    use core::arch::x86_64::{_mm_add_pd, _mm_cvtsd_f64, _mm_mul_pd, _mm_set1_pd, _mm_unpackhi_pd};
    // SAFETY: as in `cell_values` (SSE2 by the cfg; aligned reads through a reference).
    unsafe {
        let (v, p) = sse2_reduce_values(cc, tx, tq);
        let (vq, vq2) = (_mm_set1_pd(tq), _mm_set1_pd(tq * tq));
        // As `pair_slopes`.
        let b0 = _mm_add_pd(_mm_mul_pd(_mm_add_pd(p[2], p[2]), vq), p[1]);
        let b1 = _mm_add_pd(
            _mm_mul_pd(_mm_mul_pd(_mm_set1_pd(4.0), p[4]), vq),
            _mm_mul_pd(_mm_set1_pd(3.0), p[3]),
        );
        let top = _mm_mul_pd(_mm_mul_pd(_mm_set1_pd(5.0), p[5]), vq2);
        let d = _mm_add_pd(_mm_mul_pd(_mm_add_pd(b1, top), vq2), b0);
        (
            _mm_cvtsd_f64(v),
            _mm_cvtsd_f64(d),
            _mm_cvtsd_f64(_mm_unpackhi_pd(v, v)),
            _mm_cvtsd_f64(_mm_unpackhi_pd(d, d)),
        )
    }
}

/// Portable [`cell_all`].
#[cfg(any(test, not(all(target_arch = "x86_64", target_feature = "sse2"))))]
#[inline(always)]
fn cell_all_portable(cc: &Cell2, tx: f64, tq: f64) -> (f64, f64, f64, f64) {
    let p = reduce_x(&cc.regs, tx, tx * tx);
    let tq2 = tq * tq;
    let [t, a] = pair_values(&p, tq, tq2);
    let [dt, da] = pair_slopes(&p, tq, tq2);
    (t, dt, a, da)
}

#[cfg(not(all(target_arch = "x86_64", target_feature = "sse2")))]
use cell_all_portable as cell_all;

/// Portable [`cell_values`] (the same operations in the same order).
#[cfg(any(test, not(all(target_arch = "x86_64", target_feature = "sse2"))))]
#[inline(always)]
fn cell_values_portable(cc: &Cell2, tx: f64, tq: f64, sign_of: f64) -> [f64; 2] {
    let p = reduce_x(&cc.regs, tx, tx * tx);
    let [t, a] = pair_values(&p, tq, tq * tq);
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
const CUBIC: [[f64; 4]; 4] = [
    [1.0, 0.0, -3.0, 2.0],
    [0.0, 1.0, -2.0, 1.0],
    [0.0, 0.0, 3.0, -2.0],
    [0.0, 0.0, -1.0, 1.0],
];
/// Per node `[U, dU/dx]` of the map's energy: the torque interpolant's integral along its column
/// from `q = 0`, J and J/m.
pub type Potential = [f64; 2];

/// The integral of the torque interpolant over one q-cell along a node column `x_i`, and of its
/// x-derivative: the cubic Hermite in q of `(tau, k)` and of `(dtau/dx, dk/dx)` integrates to
/// `h (f_0 + f_1) / 2 + h^2 (f'_0 - f'_1) / 12`.
#[inline(always)]
fn column_step(lo: &Node, hi: &Node, hq: f64) -> Potential {
    let s = |f0: f64, f1: f64, d0: f64, d1: f64| 0.5 * hq * (f0 + f1) + hq * hq * (d0 - d1) / 12.0;
    [s(lo[0], hi[0], lo[2], hi[2]), s(lo[1], hi[1], lo[3], hi[3])]
}

/// `[U, dU/dx]` at node `(i, j)`: the stored column potential, or summed over the cells below.
#[inline(always)]
fn potential_at(
    torque: &[Node],
    potential: Option<&[Potential]>,
    g: &Grid,
    i: usize,
    j: usize,
) -> Potential {
    if let Some(p) = potential {
        return p[i * g.nq + j];
    }
    let mut acc = [0.0; 2];
    for jj in 0..j {
        let st = column_step(&torque[i * g.nq + jj], &torque[i * g.nq + jj + 1], g.hq());
        acc = [acc[0] + st[0], acc[1] + st[1]];
    }
    acc
}

/// Monomial coefficients `t[i][k]` of `tx^i tq^k` of the bicubic Hermite torque patch in cell
/// `(i, j)` (from the torque nodes `[tau, dtau/dx, k, dk/dx]`), and the cubic `b[i]` in `tx` of
/// the energy along the cell's lower edge (the Hermite of `[U, dU/dx]` at its two nodes).
fn torque_patch(
    torque: &[Node],
    potential: Option<&[Potential]>,
    g: &Grid,
    i: usize,
    j: usize,
) -> ([[f64; 4]; 4], [f64; 4]) {
    let (hx, hq) = (g.hx(), g.hq());
    let mut t = [[0.0; 4]; 4];
    for ea in 0..2 {
        for eb in 0..2 {
            let n = &torque[(i + ea) * g.nq + j + eb];
            let terms = [
                (2 * ea, 2 * eb, n[0]),
                (2 * ea + 1, 2 * eb, n[1] * hx),
                (2 * ea, 2 * eb + 1, n[2] * hq),
                (2 * ea + 1, 2 * eb + 1, n[3] * hx * hq),
            ];
            for (bx, bq, w) in terms {
                for (ix, cx) in CUBIC[bx].iter().enumerate() {
                    for (iq, cq) in CUBIC[bq].iter().enumerate() {
                        t[ix][iq] += w * cx * cq;
                    }
                }
            }
        }
    }
    let mut b = [0.0; 4];
    for ea in 0..2 {
        let p = potential_at(torque, potential, g, i + ea, j);
        for (ix, cx) in CUBIC[2 * ea].iter().enumerate() {
            b[ix] += p[0] * cx;
        }
        for (ix, cx) in CUBIC[2 * ea + 1].iter().enumerate() {
            b[ix] += p[1] * hx * cx;
        }
    }
    (t, b)
}

/// The cell coefficients of cell `(i, j)` (see [`Cell2`]): the torque patch, and the axial force
/// `-dU/dx` of `U = b(tx) + hq int_0^tq tau`.
fn make_cell(
    torque: &[Node],
    potential: Option<&[Potential]>,
    g: &Grid,
    i: usize,
    j: usize,
) -> Cell2 {
    let (t, b) = torque_patch(torque, potential, g, i, j);
    let (ihx, hq) = (1.0 / g.hx(), g.hq());
    let mut c = Cell2 {
        regs: [[[0.0; 2]; 6]; 4],
    };
    for (ix, row) in c.regs.iter_mut().enumerate() {
        for (k, pair) in row.iter_mut().enumerate() {
            let tk = if k < 4 { t[ix][k] } else { 0.0 };
            let a = if ix < 3 {
                let d = (ix + 1) as f64 * ihx;
                if k == 0 {
                    -d * b[ix + 1]
                } else if k <= 4 {
                    -d * hq * t[ix + 1][k - 1] / k as f64
                } else {
                    0.0
                }
            } else {
                0.0
            };
            *pair = [tk, a];
        }
    }
    c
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
    /// grid is degenerate. The axial-force and energy tables are checked for their sizes only:
    /// the lookups derive both from the torque interpolant (its q-integral and minus that
    /// integral's x-derivative), so that torque and axial force are the gradient of one function.
    /// Without [`with_cells`](Self::with_cells) the column potential is summed per lookup.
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
            safe,
            potential: None,
            cells: None,
            inv_hx: 1.0 / hx,
            inv_hq: 1.0 / hq,
            top_x: (grid.nx - 1) as f64,
            last_x: (grid.nx - 2) as u32,
            last_q: (grid.nq - 2) as u32,
        })
    }

    /// Cell coefficients and the column potential matching the nodes (see [`TorqueMap`]); `None`
    /// if a size is wrong.
    pub fn with_cells(mut self, cells: &'a [Cell2], potential: &'a [Potential]) -> Option<Self> {
        if cells.len() != (self.grid.nx - 1) * (self.grid.nq - 1)
            || potential.len() != self.grid.len()
        {
            return None;
        }
        self.cells = Some(cells);
        self.potential = Some(potential);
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

    /// The fast path's cell of `(x_r, q)` inside the table: its coefficients, `tx` and `tq` (as
    /// [`cell`](Self::cell) gives them). `None` off the roller travel, beyond `q_max` (NaN
    /// included) or without cell coefficients: the general path then (one branch, so the fast
    /// path carries neither the clamp nor the linear extension's selects, and its `in_range` is
    /// true).
    #[inline(always)]
    fn inside(&self, x_r: f64, q: f64) -> Option<(&'a Cell2, f64, f64)> {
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
        Some((&cells[i * (g.nq - 1) + j], tx, tq))
    }

    /// The coefficients of cell `c`: the view's table, or computed from the nodes (the same
    /// numbers, [`make_cell`]) when the view has none.
    #[inline(always)]
    fn coeffs(&self, c: &Cell) -> Cell2 {
        match self.cells {
            Some(cells) => cells[c.i * (self.grid.nq - 1) + c.j],
            None => make_cell(self.torque, self.potential, &self.grid, c.i, c.j),
        }
    }

    /// Spring torque and stiffness at `(x_r, q)`: [`lookup`](Self::lookup) without the axial
    /// force (what the motor-1 side needs), bit for bit the same two numbers.
    #[inline]
    pub fn torque_stiffness(&self, x_r: f64, q: f64) -> (f64, f64) {
        match self.inside(x_r, q) {
            // What the general path gives inside the table (no linear extension).
            Some((cc, tx, tq)) => {
                let (t, k, _, _) = cell_all(cc, tx, tq);
                (odd(q.to_bits() & (1 << 63), t), k * self.inv_hq)
            }
            None => self.torque_stiffness_general(x_r, q),
        }
    }

    /// [`torque_stiffness`](Self::torque_stiffness) by the general path.
    #[inline(never)]
    fn torque_stiffness_general(&self, x_r: f64, q: f64) -> (f64, f64) {
        let l = self.lookup_general(x_r, q);
        (l.torque, l.stiffness)
    }

    /// Spring torque, axial force and `in_range` at `(x_r, q)`: [`lookup`](Self::lookup)'s
    /// values without the stiffness (what the plant's right-hand side needs), bit for bit the
    /// same numbers. The slopes are evaluated only beyond `q_max` (linear extension).
    #[inline(always)]
    pub fn torque_axial(&self, x_r: f64, q: f64) -> (f64, f64, bool) {
        match self.inside(x_r, q) {
            // What the general path gives inside the table, without the slopes.
            Some((cc, tx, tq)) => {
                let [t, a] = cell_values(cc, tx, tq, q);
                (t, a, true)
            }
            None => self.torque_axial_general(x_r, q),
        }
    }

    /// [`torque_axial`](Self::torque_axial) by the general path.
    #[inline(never)]
    fn torque_axial_general(&self, x_r: f64, q: f64) -> (f64, f64, bool) {
        let l = self.lookup_general(x_r, q);
        (l.torque, l.axial_force, l.in_range)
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
        let [t, a] = cell_values(cc, tx, tq, q);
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
            Some((cc, tx, tq)) => {
                let (t, k, a, _) = cell_all(cc, tx, tq);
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

    /// [`lookup`](Self::lookup) by the general path: any point (the roller position clamped to
    /// the travel, the deflection extended linearly beyond `q_max`), with or without cell
    /// coefficients.
    #[inline(never)]
    fn lookup_general(&self, x_r: f64, q: f64) -> Lookup {
        let c = self.cell(x_r, q);
        let cc = self.coeffs(&c);
        let (t, k, a, ad) = cell_all(&cc, c.tx, c.tq);
        let (k, ad) = (k * self.inv_hq, ad * self.inv_hq);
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

    /// Elastic energy stored in the leaves at `(x_r, q)`, J: the integral from `q = 0` of the
    /// looked-up torque, whose x-derivative is minus the looked-up axial force (beyond `q_max`,
    /// the integral of the linearly extended torque).
    #[inline]
    pub fn energy(&self, x_r: f64, q: f64) -> f64 {
        let c = self.cell(x_r, q);
        let (t, b) = torque_patch(self.torque, self.potential, &self.grid, c.i, c.j);
        let hq = self.grid.hq();
        let mut v = 0.0;
        for ix in (0..4).rev() {
            // b_i + hq (t_i0 tq + t_i1 tq^2 / 2 + t_i2 tq^3 / 3 + t_i3 tq^4 / 4).
            let r = &t[ix];
            let integral =
                (((r[3] * 0.25 * c.tq + r[2] / 3.0) * c.tq + r[1] * 0.5) * c.tq + r[0]) * c.tq;
            v = v * c.tx + (b[ix] + hq * integral);
        }
        if c.beyond > 0.0 {
            let (t, k, _, _) = cell_all(&self.coeffs(&c), c.tx, c.tq);
            v + t * c.beyond + 0.5 * (k * self.inv_hq) * c.beyond * c.beyond
        } else {
            v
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

    /// The roller position whose local stiffness at the deflection `q` (rad) is `k` (Nm/rad):
    /// the inverse of the map in both arguments, `stiffness(x_r, q) = k` solved for `x_r` (at
    /// `q = 0` what [`roller_for_stiffness`](Self::roller_for_stiffness) solves). Safeguarded
    /// Newton in `(ln x_r, ln k)` (the stiffness goes roughly as `x_r^-3`, so the steps are
    /// nearly exact), starting at `guess` (m) when given, kept inside a bracket that falls back to
    /// bisection: at most 64 lookups, typically 2-4 from a nearby guess, to 1e-12 of the
    /// stiffness or of the travel. `k` beyond the stiffness range at `q` gives the end of the
    /// travel. Returns the roller position and `d stiffness / d x_r` there (Nm/rad per m, for a
    /// reference rate); `None` if `k` or `q` is not finite or `k <= 0`.
    pub fn roller_for_stiffness_at(
        &self,
        k: f64,
        q: f64,
        guess: Option<f64>,
    ) -> Option<(f64, f64)> {
        if !(k.is_finite() && q.is_finite() && k > 0.0) {
            return None;
        }
        let g = &self.grid;
        let stiff = |x: f64| self.torque_stiffness(x, q).1;
        let (mut lo, mut hi) = (g.x_min, g.x_max);
        let (k_lo, k_hi) = (stiff(lo), stiff(hi));
        // The end points' slopes in (ln x, ln k), for the rate at the ends.
        let slope_end = |x0: f64, x1: f64, k0: f64, k1: f64| {
            (libm::log(k1 / k0) / libm::log(x1 / x0)) * k0 / x0
        };
        if k >= k_lo {
            let x1 = lo + 1e-3 * (hi - lo);
            return Some((lo, slope_end(lo, x1, k_lo, stiff(x1))));
        }
        if k <= k_hi {
            let x0 = hi - 1e-3 * (hi - lo);
            return Some((hi, slope_end(hi, x0, k_hi, stiff(x0))));
        }
        let ln_k = libm::log(k);
        let mut x = match guess {
            Some(x) if x > lo && x < hi => x,
            // The roller of k at q = 0 in the k ~ x^-3 law through the soft end.
            _ => (hi * libm::cbrt(k_hi / k)).clamp(lo, hi),
        };
        // The local exponent d ln k / d ln x (about -3), refined by secants.
        let mut p = -3.0;
        let mut prev: Option<(f64, f64)> = None;
        let mut dkdx = p * k / x;
        for _ in 0..64 {
            let kx = stiff(x);
            if !(kx > 0.0) {
                // Outside the model's meaningful range: bisect.
                x = 0.5 * (lo + hi);
                continue;
            }
            let (lx, lk) = (libm::log(x), libm::log(kx));
            if let Some((plx, plk)) = prev {
                if lx != plx {
                    let ps = (lk - plk) / (lx - plx);
                    if ps < 0.0 && ps.is_finite() {
                        p = ps;
                    }
                }
            }
            dkdx = p * kx / x;
            let err = lk - ln_k;
            if err.abs() <= 1e-12 {
                break;
            }
            // The stiffness falls with x: too stiff means move out.
            if kx > k {
                lo = x;
            } else {
                hi = x;
            }
            if hi - lo <= 1e-12 * (g.x_max - g.x_min) {
                break;
            }
            prev = Some((lx, lk));
            let step = libm::exp(lx - err / p);
            x = if step > lo && step < hi {
                step
            } else {
                0.5 * (lo + hi)
            };
        }
        Some((x, dkdx))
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

    /// [`lookup_into`](Self::lookup_into) over up to `threads` threads (0: the machine's, asked
    /// once per process, [`crate::par::available_threads`]): contiguous parts of at least
    /// [`MIN_POINTS_PER_THREAD`] points each, so a small batch runs on the calling thread without
    /// asking the OS anything. Each point is a pure function of its own inputs: the results are
    /// bit-identical to the serial call whatever the split. Returns the number of points outside
    /// the grid, or [`MapError::LengthMismatch`] naming the slice whose length differs from `x_r`'s.
    #[cfg(feature = "std")]
    pub fn lookup_par(
        &self,
        x_r: &[f64],
        q: &[f64],
        torque: &mut [f64],
        stiffness: &mut [f64],
        motor2: &mut [f64],
        threads: usize,
    ) -> Result<usize, MapError> {
        let n = x_r.len();
        for (name, len) in [
            ("q", q.len()),
            ("torque", torque.len()),
            ("stiffness", stiffness.len()),
            ("motor2_torque", motor2.len()),
        ] {
            if len != n {
                return Err(MapError::LengthMismatch {
                    name,
                    len,
                    expected: n,
                });
            }
        }
        let threads = crate::par::threads_for(n, MIN_POINTS_PER_THREAD, threads);
        if threads == 1 {
            return Ok(self.lookup_into(x_r, q, torque, stiffness, motor2));
        }
        let chunk = n.div_ceil(threads);
        Ok(std::thread::scope(|s| {
            let parts = x_r
                .chunks(chunk)
                .zip(q.chunks(chunk))
                .zip(torque.chunks_mut(chunk))
                .zip(stiffness.chunks_mut(chunk))
                .zip(motor2.chunks_mut(chunk));
            let handles: Vec<_> = parts
                .map(|((((x, q), t), k), m)| s.spawn(move || self.lookup_into(x, q, t, k, m)))
                .collect();
            // A lookup never panics (bounded arithmetic on slices of checked lengths); a worker
            // that did would re-raise here.
            handles
                .into_iter()
                .map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
                .sum()
        }))
    }

    /// Batched [`energy`](Self::energy).
    pub fn energy_into(&self, x_r: &[f64], q: &[f64], out: &mut [f64]) {
        assert!(x_r.len() == q.len() && q.len() == out.len());
        for i in 0..out.len() {
            out[i] = self.energy(x_r[i], q[i]);
        }
    }
}

/// The fewest points [`MapView::lookup_par`] gives a thread: below ~65k points (~2 ms of
/// lookups) a thread's start-up and the split cost more than they save.
pub const MIN_POINTS_PER_THREAD: usize = 1 << 16;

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
    /// Derived from the torque nodes (not stored in files): the column potential and the
    /// lookup's fast path.
    potential: Vec<Potential>,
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
        // The column potential: the torque interpolant integrated from q = 0 along each column.
        let mut potential = Vec::with_capacity(grid.len());
        for i in 0..grid.nx {
            let mut acc = [0.0; 2];
            for j in 0..grid.nq {
                if j > 0 {
                    let k = i * grid.nq + j;
                    let st = column_step(&torque[k - 1], &torque[k], grid.hq());
                    acc = [acc[0] + st[0], acc[1] + st[1]];
                }
                potential.push(acc);
            }
        }
        let mut cells = Vec::with_capacity((grid.nx - 1) * (grid.nq - 1));
        for i in 0..grid.nx - 1 {
            for j in 0..grid.nq - 1 {
                cells.push(make_cell(&torque, Some(&potential), &grid, i, j));
            }
        }
        TorqueMap {
            config,
            grid,
            torque,
            axial,
            energy,
            safe,
            potential,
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
        .and_then(|v| v.with_cells(&self.cells, &self.potential))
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
                let (a, b) = (
                    cell_values(cc, tx, tq, sign_of),
                    cell_values_portable(cc, tx, tq, sign_of),
                );
                assert_eq!(a.map(bits), b.map(bits), "{n} {tx} {tq}");
            }
        }
    }

    /// The SSE2 evaluation of all four numbers (x86_64) and the portable one give the same
    /// bits.
    #[test]
    fn cell_all_matches_the_portable_version() {
        let map = small_map(12, 10);
        let mut next = rng(5);
        for (n, cc) in map.cells.iter().enumerate() {
            for _ in 0..50 {
                let (tx, tq) = (next(), next());
                let (a, b) = (cell_all(cc, tx, tq), cell_all_portable(cc, tx, tq));
                let b4 = |v: (f64, f64, f64, f64)| (bits(v.0), bits(v.1), bits(v.2), bits(v.3));
                assert_eq!(b4(a), b4(b), "{n} {tx} {tq}");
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
