//! Carlson's symmetric elliptic integrals R_F and R_D by the duplication theorem.
//!
//! References: DLMF 19.36 (series to seventh order); B. C. Carlson, "Numerical computation of
//! real or complex elliptic integrals", Numerical Algorithms 10 (1995) 13-26, Eqs. (2.2)-(2.3)
//! and the R_D series of Sec. 4.
//! One duplication loop serves R_F and R_D together because both duplicate the same triple.

use libm::sqrt;

/// Duplication stops once every argument is within this relative distance of the mean; the
/// seventh-order series (DLMF 19.36.1-2) then truncates at about `TOL^8 = 1e-16`, at f64
/// round-off (checked by `series_order::seventh_order_series_is_consistent`).
const TOL: f64 = 1.0e-2;

/// `R_F(x, y, z)` and `R_D(x, y, z)` (the last argument is R_D's distinguished one).
///
/// Preconditions (not checked in release builds): `x, y, z >= 0`, at most one of them zero,
/// and `z > 0`. Returns `(R_F, R_D)`.
#[inline]
pub fn rf_rd(x: f64, y: f64, z: f64) -> (f64, f64) {
    debug_assert!(x >= 0.0 && y >= 0.0 && z > 0.0);
    let d = duplicate::<false>(x, y, z, TOL);
    (
        rf_series(d.x, d.y, d.z),
        3.0 * d.sum_z + d.fac * rd_series(d.x, d.y, d.z),
    )
}

/// `R_F(x, y, z)`, `R_D(x, y, z)` and `R_D(y, z, x)` from one duplication loop.
///
/// The third value (R_D with `x` distinguished) gives the partial derivative
/// `dR_F/dx = -R_D(y, z, x) / 6`. Preconditions: all arguments `> 0`.
#[inline]
pub fn rf_rd_rdx(x: f64, y: f64, z: f64) -> (f64, f64, f64) {
    debug_assert!(x > 0.0 && y >= 0.0 && z > 0.0);
    let d = duplicate::<true>(x, y, z, TOL);
    (
        rf_series(d.x, d.y, d.z),
        3.0 * d.sum_z + d.fac * rd_series(d.x, d.y, d.z),
        3.0 * d.sum_x + d.fac * rd_series(d.y, d.z, d.x),
    )
}

/// The duplicated triple, the factor `4^-n` and the R_D partial sums (z and, with `WITH_X`,
/// x distinguished).
struct Duplicated {
    x: f64,
    y: f64,
    z: f64,
    fac: f64,
    sum_z: f64,
    sum_x: f64,
}

/// Carlson's duplication `t -> (t + lambda) / 4` until [`converged`] at relative `tol`.
#[inline(always)]
fn duplicate<const WITH_X: bool>(mut x: f64, mut y: f64, mut z: f64, tol: f64) -> Duplicated {
    let (mut sum_z, mut sum_x) = (0.0, 0.0);
    let mut fac = 1.0;
    loop {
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
        if converged(x, y, z, tol) {
            return Duplicated {
                x,
                y,
                z,
                fac,
                sum_z,
                sum_x,
            };
        }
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
