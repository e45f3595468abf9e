//! Carlson's symmetric elliptic integrals R_F and R_D by the duplication theorem.
//!
//! References: DLMF 19.36 (series to seventh order); B. C. Carlson, "Numerical computation of
//! real or complex elliptic integrals", Numerical Algorithms 10 (1995) 13-26, Eqs. (2.2)-(2.3)
//! and the R_D series of Sec. 4.
//! One duplication loop serves R_F and R_D together because both duplicate the same triple.

use crate::error::{ElasticaError, Range};
use libm::sqrt;

/// Duplication stops once every argument is within this relative distance of the mean; the
/// seventh-order series (DLMF 19.36.1-2) then truncates at about `TOL^8 = 1e-16`, at f64
/// round-off (checked by `series_order::seventh_order_series_is_consistent`).
const TOL: f64 = 1.0e-2;

/// The most duplications any call makes: enough for every argument triple with at most one
/// zero, whatever the ratio of the others, so that a solver built on these integrals runs in
/// bounded time even on inputs outside its domain (NaN, two zeros), which give NaN.
///
/// Why 16 suffice. One step maps `t -> (t + lambda) / 4` for each argument, so every
/// difference of two arguments shrinks by exactly 4, and the mean `A_n` decreases (lambda <=
/// x + y + z by `sqrt(ab) <= (a + b) / 2`) toward the common limit `mu = R_F(x, y, z)^-2`
/// (R_F is invariant under the step and `R_F(mu, mu, mu) = mu^-1/2`). So after `n` steps every
/// `|A_n - t_n| <= 4^-n max(x, y, z) <= 4^-n y_max R_F^2 A_n` with `y_max` the largest argument.
/// R_F decreases in each argument, so with `z` the middle one `R_F(x, y, z) <= R_F(0, y, z) =
/// K(k) / sqrt(y)`, `k^2 = 1 - z/y`, and `K(k) <= pi/2 + ln(1/k') = pi/2 + ln(y/z)/2`. Between
/// [`ARG_MAX`] and the smallest positive f64 `ln(y/z)/2 < 727`, so the stopping test holds once
/// `4^-n (pi/2 + 728)^2 <= TOL`, i.e. at `n = 13`. The elastica's own arguments (all in
/// `[0, 2]`, ratios below `e^1400`) need at most 12; `duplications_stay_within_the_bound`
/// checks the count on random and extreme triples.
pub const MAX_DUPLICATIONS: u32 = 16;

/// The largest argument accepted by the checked functions: `t + lambda <= 4 max(x, y, z)`
/// must not overflow.
pub const ARG_MAX: f64 = 1e300;

/// The smallest nonzero argument accepted by the checked functions: the duplication moves
/// the arguments toward `R_F^-2 >= 4 m / (pi/2 + 727)^2` (`m` the middle argument), which then
/// stays a normal number (subnormal triples lose their bits, and two of them round to zero).
pub const ARG_MIN: f64 = 1e-300;

/// `R_F(x, y, z)` and `R_D(x, y, z)` (the last argument is R_D's distinguished one), checked:
/// every argument 0 or in `[ARG_MIN, ARG_MAX]`, `z > 0` and at most one of `x, y` zero. Returns
/// `(R_F, R_D)`; the error names the first bad argument.
pub fn rf_rd(x: f64, y: f64, z: f64) -> Result<(f64, f64), ElasticaError> {
    check_args(x, y, z)?;
    let (rf, rd, _) = rf_rd_counted(x, y, z);
    Ok((rf, rd))
}

/// `R_F(x, y, z)`, `R_D(x, y, z)` and `R_D(y, z, x)` from one duplication loop, checked: every
/// argument in `[ARG_MIN, ARG_MAX]` except `y`, which may be 0.
///
/// The third value (R_D with `x` distinguished) gives the partial derivative
/// `dR_F/dx = -R_D(y, z, x) / 6`.
pub fn rf_rd_rdx(x: f64, y: f64, z: f64) -> Result<(f64, f64, f64), ElasticaError> {
    check_args(x, y, z)?;
    if x == 0.0 {
        return Err(ElasticaError::OutOfRange {
            name: "x",
            value: x,
            range: Range::closed(ARG_MIN, ARG_MAX),
        });
    }
    let (rf, rd, rdx, _) = rf_rd_rdx_counted(x, y, z);
    Ok((rf, rd, rdx))
}

fn check_args(x: f64, y: f64, z: f64) -> Result<(), ElasticaError> {
    let range = Range::closed(ARG_MIN, ARG_MAX);
    for (name, v) in [("x", x), ("y", y), ("z", z)] {
        if !(range.contains(v) || (v == 0.0 && name != "z")) {
            return Err(ElasticaError::OutOfRange {
                name,
                value: v,
                range,
            });
        }
    }
    if x == 0.0 && y == 0.0 {
        return Err(ElasticaError::OutOfRange {
            name: "y (with x = 0)",
            value: y,
            range,
        });
    }
    Ok(())
}

/// [`rf_rd`] unchecked, with the number of duplications: `(R_F, R_D, duplications)`. Inputs
/// outside the domain give NaN after at most [`MAX_DUPLICATIONS`] steps (never a hang).
#[inline]
pub(crate) fn rf_rd_counted(x: f64, y: f64, z: f64) -> (f64, f64, u32) {
    let d = duplicate::<false>(x, y, z, TOL);
    (
        rf_series(d.x, d.y, d.z) + d.fail,
        3.0 * d.sum_z + d.fac * rd_series(d.x, d.y, d.z) + d.fail,
        d.n,
    )
}

/// [`rf_rd_rdx`] unchecked, with the number of duplications (NaN outside the domain).
#[inline]
pub(crate) fn rf_rd_rdx_counted(x: f64, y: f64, z: f64) -> (f64, f64, f64, u32) {
    let d = duplicate::<true>(x, y, z, TOL);
    (
        rf_series(d.x, d.y, d.z) + d.fail,
        3.0 * d.sum_z + d.fac * rd_series(d.x, d.y, d.z),
        3.0 * d.sum_x + d.fac * rd_series(d.y, d.z, d.x) + d.fail,
        d.n,
    )
}

/// The duplicated triple, the factor `4^-n` and the R_D partial sums (z and, with `WITH_X`,
/// x distinguished); `n` steps; `fail` is 0, or NaN if the bound was reached unconverged.
struct Duplicated {
    x: f64,
    y: f64,
    z: f64,
    fac: f64,
    sum_z: f64,
    sum_x: f64,
    n: u32,
    fail: f64,
}

/// Carlson's duplication `t -> (t + lambda) / 4` until [`converged`] at relative `tol`, at
/// most [`MAX_DUPLICATIONS`] times (see there for why that always suffices in the domain).
#[inline(always)]
fn duplicate<const WITH_X: bool>(mut x: f64, mut y: f64, mut z: f64, tol: f64) -> Duplicated {
    let (mut sum_z, mut sum_x) = (0.0, 0.0);
    let mut fac = 1.0;
    let mut n = 0;
    while n < MAX_DUPLICATIONS {
        let (sx, sy, sz) = (sqrt(x), sqrt(y), sqrt(z));
        let lam = sx * (sy + sz) + sy * sz;
        sum_z += fac / (sz * (z + lam));
        if WITH_X {
            sum_x += fac / (sx * (x + lam));
        }
        fac *= 0.25;
        x = 0.25 * (x + lam);
        y = 0.25 * (y + lam);
        z = 0.25 * (z + lam);
        n += 1;
        if converged(x, y, z, tol) {
            return Duplicated {
                x,
                y,
                z,
                fac,
                sum_z,
                sum_x,
                n,
                fail: 0.0,
            };
        }
    }
    // Outside the domain (NaN, two zero arguments, a negative one): the bound is reached.
    Duplicated {
        x,
        y,
        z,
        fac,
        sum_z,
        sum_x,
        n,
        fail: f64::NAN,
    }
}

#[cfg(test)]
fn rf_rd_tol(x: f64, y: f64, z: f64, tol: f64) -> (f64, f64) {
    let d = duplicate::<false>(x, y, z, tol);
    (
        rf_series(d.x, d.y, d.z),
        3.0 * d.sum_z + d.fac * rd_series(d.x, d.y, d.z),
    )
}

/// Whether every argument is within `tol` of the mean (relative): the stopping test of the
/// duplication. Three compares instead of `abs().max()` chains (whose NaN handling costs
/// five instructions per `max`); the same decision for the non-negative finite arguments here.
#[inline(always)]
fn converged(x: f64, y: f64, z: f64, tol: f64) -> bool {
    let mean = (x + y + z) * (1.0 / 3.0);
    let lim = tol * mean;
    ((mean - x).abs() <= lim) & ((mean - y).abs() <= lim) & ((mean - z).abs() <= lim)
}

#[inline]
fn rf_series(x: f64, y: f64, z: f64) -> f64 {
    let a = (x + y + z) * (1.0 / 3.0);
    let (dx, dy) = ((a - x) / a, (a - y) / a);
    let dz = -(dx + dy);
    let e2 = dx * dy - dz * dz;
    let e3 = dx * dy * dz;
    // DLMF 19.36.1 to seventh order.
    (1.0 - e2 / 10.0 + e3 / 14.0 + e2 * e2 / 24.0
        - 3.0 * e2 * e3 / 44.0
        - 5.0 * e2 * e2 * e2 / 208.0
        + 3.0 * e3 * e3 / 104.0
        + e2 * e2 * e3 / 16.0)
        / sqrt(a)
}

/// Series part of R_D about `(x + y + 3z) / 5`, divided out of the duplication factor.
#[inline]
fn rd_series(x: f64, y: f64, z: f64) -> f64 {
    let ad = (x + y + 3.0 * z) * 0.2;
    let (ex, ey) = ((ad - x) / ad, (ad - y) / ad);
    let ez = -(ex + ey) / 3.0;
    let xy = ex * ey;
    let zz = ez * ez;
    let f2 = xy - 6.0 * zz;
    let f3 = (3.0 * xy - 8.0 * zz) * ez;
    let f4 = 3.0 * (xy - zz) * zz;
    let f5 = xy * zz * ez;
    // DLMF 19.36.2 to seventh order.
    let series = 1.0 - 3.0 * f2 / 14.0 + f3 / 6.0 + 9.0 * f2 * f2 / 88.0
        - 3.0 * f4 / 22.0
        - 9.0 * f2 * f3 / 52.0
        + 3.0 * f5 / 26.0
        - f2 * f2 * f2 / 16.0
        + 3.0 * f3 * f3 / 40.0
        + 3.0 * f2 * f4 / 20.0
        + 45.0 * f2 * f2 * f3 / 272.0
        - 9.0 * (f3 * f4 + f2 * f5) / 68.0;
    series / (ad * sqrt(ad))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rf_rd(x: f64, y: f64, z: f64) -> (f64, f64) {
        super::rf_rd(x, y, z).unwrap()
    }

    fn rf_rd_rdx(x: f64, y: f64, z: f64) -> (f64, f64, f64) {
        super::rf_rd_rdx(x, y, z).unwrap()
    }

    // Published values (14 digits) from Carlson (1995), Sec. 3 and 4 test tables.
    #[test]
    fn carlson_published_values() {
        let (rf, _) = rf_rd(0.0, 1.0, 2.0);
        assert!((rf - 1.311_028_777_146_1).abs() < 1e-13, "{rf}");
        let (rf, rd) = rf_rd(2.0, 3.0, 4.0);
        assert!((rf - 0.584_082_841_677_15).abs() < 1e-13, "{rf}");
        assert!((rd - 0.165_105_272_942_61).abs() < 1e-13, "{rd}");
        let (_, rd) = rf_rd(0.0, 2.0, 1.0);
        assert!((rd - 1.797_210_352_103_4).abs() < 1e-13, "{rd}");
        let (_, rd) = rf_rd(1.0, 1.0, 1.0);
        assert!((rd - 1.0).abs() < 1e-15);
    }

    #[test]
    fn homogeneity() {
        let (rf, rd) = rf_rd(0.3, 0.7, 1.9);
        let (rf4, rd4) = rf_rd(1.2, 2.8, 7.6);
        assert!((rf - 2.0 * rf4).abs() < 1e-15);
        assert!((rd - 8.0 * rd4).abs() < 1e-14);
    }

    #[test]
    fn three_way_identity_and_derivative() {
        // R_D(x,y,z) + R_D(y,z,x) + R_D(z,x,y) = 3 / sqrt(xyz)  (DLMF 19.21.9)
        let (x, y, z) = (0.3, 0.7, 1.9);
        let (rf, rdz, rdx) = rf_rd_rdx(x, y, z);
        let (_, rdy) = rf_rd(z, x, y);
        assert!((rdz + rdx + rdy - 3.0 / sqrt(x * y * z)).abs() < 1e-14);
        // dR_F/dx = -R_D(y,z,x)/6, checked by a central difference.
        let h = 1e-5;
        let fd = (rf_rd(x + h, y, z).0 - rf_rd(x - h, y, z).0) / (2.0 * h);
        assert!((fd + rdx / 6.0).abs() < 1e-9, "{fd} {rdx}");
        assert!((rf - rf_rd(x, y, z).0).abs() < 1e-16);
    }

    /// The bound of `MAX_DUPLICATIONS` (argued at its definition) holds with room on the
    /// extreme triples the argument names, and bad arguments are named errors.
    #[test]
    fn duplications_stay_within_the_bound() {
        let tiny = f64::from_bits(1); // smallest subnormal
        let cases = [
            (0.0, ARG_MAX, tiny),
            (0.0, tiny, ARG_MAX),
            (tiny, ARG_MAX, ARG_MAX),
            (0.0, 1.0, 1e-300),
            (1e-300, 1e-300, 1.0),
            (0.0, 2.0, 1.0),
            (1.0, 1.0, 1.0),
        ];
        let mut worst = 0;
        for (x, y, z) in cases {
            let (rf, rd, n) = rf_rd_counted(x, y, z);
            assert!(rf.is_finite() && rf > 0.0, "{x} {y} {z}: {rf}");
            assert!(!rd.is_nan(), "{x} {y} {z}: {rd}");
            worst = worst.max(n);
        }
        assert!(worst <= 13, "{worst}");
        // Outside the domain: NaN within the bound, never a hang; the checked API names it.
        for (x, y, z) in [(0.0, 0.0, 1.0), (f64::NAN, 1.0, 1.0), (-1.0, 1.0, 1.0)] {
            let (rf, _, n) = rf_rd_counted(x, y, z);
            assert!(
                rf.is_nan() && n <= MAX_DUPLICATIONS,
                "{x} {y} {z}: {rf} {n}"
            );
            assert!(super::rf_rd(x, y, z).is_err());
        }
        let e = super::rf_rd(1.0, 1.0, 0.0).unwrap_err();
        assert_eq!(
            std::format!("{e}"),
            "z = 0 is outside the allowed range [1e-300, 1e300]"
        );
    }
}

#[cfg(test)]
mod series_order {
    /// With the seventh-order series the result must not change (beyond round-off) when the
    /// duplication is stopped early: compare tolerances 2.5e-3 and 1e-2 on random arguments.
    #[test]
    fn seventh_order_series_is_consistent() {
        let mut s = 12345u64;
        let mut r = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut worst = (0.0f64, 0.0f64);
        for _ in 0..20000 {
            let (x, y, z) = (r() * 2.0, r() * 2.0 + 1e-3, r() * 2.0 + 1e-3);
            let (f1, d1) = super::rf_rd_tol(x, y, z, 1e-2);
            let (f2, d2) = super::rf_rd_tol(x, y, z, 1e-4);
            worst.0 = worst.0.max(((f1 - f2) / f2).abs());
            worst.1 = worst.1.max(((d1 - d2) / d2).abs());
        }
        std::println!(
            "worst relative difference RF {:e} RD {:e}",
            worst.0,
            worst.1
        );
        assert!(worst.0 < 2e-15 && worst.1 < 2e-15, "{worst:?}");
    }
}
