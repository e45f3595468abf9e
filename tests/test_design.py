"""vssea.design (the design study's static metrics) against independent references: the small
deflection closed forms of a cantilever leaf under its roller (Eq. 9's stiffness at the ends of
the travel; the yield torque, deflection, stress and axial force), the paper's published range
and the leaves' volume.

Small deflection model (a cantilever of length ``x`` from the clamp, tip load ``F``, lateral
offset ``y = r sin q`` of the roller, ``I = w t^3 / 12``): ``F = 3 E I y / x^3``, the clamp's
bending stress ``sigma = F x t / (2 I) = 3 E y t / (2 x^2)``, the tip slope
``phi = F x^2 / (2 E I) = 3 y / (2 x)``, the torque ``n F r cos q`` and the axial roller force
``n F tan(phi)``. The large deflection model departs from these at second order in the slope, so
each check allows ``phi^2`` of relative difference (measured coefficients 0.33-0.69 over the
example study's space) and must approach the closed form as ``phi -> 0``.
"""

import math

import numpy as np
import pytest

import vssea
from vssea.design import DESIGN_METRICS, design_metrics

BASE = vssea.ActuatorConfig.paper_prototype()
SPACE = {
    "leaf.thickness": (1.0e-3, 2.0e-3),
    "leaf.width": (6e-3, 12e-3),
    "leaf.count": (4, 12),
    "leaf.length": (0.096, 0.120),
    "rollers.min": (0.015, 0.035),
    "rollers.max": (0.070, 0.095),
}


@pytest.fixture(scope="module")
def designs():
    """24 designs of the example study's space (a seeded Latin hypercube), with their metrics."""
    import inspect

    from scipy.stats import qmc

    key = "rng" if "rng" in inspect.signature(qmc.LatinHypercube).parameters else "seed"  # scipy >= 1.15 / older
    u = qmc.LatinHypercube(len(SPACE), **{key: np.random.default_rng(11)}).random(24)
    out = []
    for row in u:
        changes = {k: lo + f * (hi - lo) for f, (k, (lo, hi)) in zip(row, SPACE.items(), strict=True)}
        changes["leaf.count"] = round(changes["leaf.count"])
        c = BASE.replace(changes)
        out.append((c, design_metrics(c)))
    return out


def _geometry(c):
    n, w, t = c["leaf.count"], c["leaf.width"], c["leaf.thickness"]
    E, sy, r = c["leaf.youngs_modulus"], c["leaf.yield_strength"], c["vsam.lever_radius"]
    return n, w, t, E, sy, r, w * t**3 / 12


def test_every_metric_is_in_the_table_with_its_unit(designs):
    for _, row in designs:
        assert list(row) == list(DESIGN_METRICS)
        assert all(math.isfinite(v) for v in row.values())
    assert all(unit for unit, _ in DESIGN_METRICS.values())


def test_stiffness_range_is_eq9_at_the_ends_of_the_travel(designs):
    for c, row in designs:
        n, _, _, E, _, r, I = _geometry(c)
        # Eq. 9 at q = 0 for n leaves: 3 n E I r^2 / x^3 (the paper's 24 E I r^2 / x^3 is n = 8).
        soft, stiff = (3 * n * E * I * r**2 / c[end] ** 3 for end in ("rollers.max", "rollers.min"))
        assert row["stiffness_min"] == pytest.approx(soft, rel=1e-12)
        assert row["stiffness_max"] == pytest.approx(stiff, rel=1e-12)
        assert row["stiffness_ratio"] == pytest.approx((c["rollers.max"] / c["rollers.min"]) ** 3, rel=1e-12)


def test_the_prototype_has_the_papers_range():
    d = design_metrics(BASE)
    # Sec. V (and Figs. 9-14's soft / stiff modes): 21 and 985 Nm/rad; the rollers were placed to 10 um.
    assert d["stiffness_min"] == pytest.approx(21.0, rel=1e-3)
    assert d["stiffness_max"] == pytest.approx(985.0, rel=1e-3)
    # The softest setting keeps the +-25 deg of Table I without yielding.
    assert d["safe_deflection_soft"] == pytest.approx(math.radians(25.0), rel=1e-12) and d["stress_margin"] > 1


def test_yield_limited_stiff_end_against_the_small_deflection_closed_form(designs):
    phis = []
    for c, row in designs:
        n, w, t, E, sy, r, I = _geometry(c)
        x = c["rollers.min"]
        y = 2 * sy * x**2 / (3 * E * t)  # lateral offset at which the clamp reaches yield
        q_y = math.asin(y / r)
        assert q_y < c["vsam.deflection_limit"]  # the stiff end yields before the hard stop in this space
        F = 3 * E * I * y / x**3
        phi = 3 * y / (2 * x)
        phis.append(phi)
        tau_y = n * F * r * math.cos(q_y)
        # The torque peaks at the stiff end (the yield torque grows as 1 / x_r).
        assert row["peak_safe_torque_roller"] == c["rollers.min"]
        assert abs(row["peak_safe_torque"] / tau_y - 1) <= phi**2
        assert abs(row["safe_deflection"] / q_y - 1) <= phi**2
        # Axial force at yield: n F tan(phi) -> n sigma_y^2 w t / (6 E), the same at every yield-limited setting.
        hold = c.eta * n * F * math.tan(phi)
        assert abs(row["motor2_holding_torque"] / hold - 1) <= phi**2
        assert hold == pytest.approx(c.eta * n * sy**2 * w * t / (6 * E), rel=phi**2)
        assert (
            row["motor2_hold_margin"]
            == c["motor2.torque_constant"] * c["motor2.current_continuous"] / row["motor2_holding_torque"]
        )
    # The flattest designs agree to first order: the differences vanish with the slope.
    assert min(phis) < 0.08


def test_closed_forms_are_approached_as_the_slope_vanishes():
    """Thicker leaves yield at a smaller offset (y = 2 sigma_y x^2 / (3 E t)), so at a smaller
    slope: the relative difference falls as phi^2."""
    rel = []
    for t in (1.0e-3, 2.0e-3, 4.0e-3):
        c = BASE.replace({"leaf.thickness": t})
        n, _, _, E, sy, r, I = _geometry(c)
        x = c["rollers.min"]
        y = 2 * sy * x**2 / (3 * E * t)
        tau_y = n * (3 * E * I * y / x**3) * r * math.cos(math.asin(y / r))
        rel.append((abs(design_metrics(c)["peak_safe_torque"] / tau_y - 1), 3 * y / (2 * x)))
    (e1, p1), (e2, p2), (e3, p3) = rel
    assert e1 > e2 > e3
    # Second order: halving the slope quarters the difference (to within 10 %).
    assert e2 / e1 == pytest.approx((p2 / p1) ** 2, rel=0.1) and e3 / e2 == pytest.approx((p3 / p2) ** 2, rel=0.1)


def test_stress_margin_against_the_small_deflection_stress(designs):
    for c, row in designs:
        _, _, t, E, sy, r, _ = _geometry(c)
        x, q = c["rollers.max"], c["vsam.deflection_limit"]
        y = r * math.sin(q)
        sigma = 3 * E * y * t / (2 * x**2)
        phi = 3 * y / (2 * x)
        stress = sy / row["stress_margin"]
        # Large deflection relieves the clamp: a little below the closed form, by second order in the slope.
        assert stress < sigma and 1 - stress / sigma <= phi**2


def test_maxima_over_the_travel_are_not_missed(designs):
    for c, row in designs[:6]:
        v = vssea.Vsam(c)
        xs = np.linspace(c["rollers.min"], c["rollers.max"], 2001)
        p = v.ldm(xs, v.safe_deflection(xs))
        assert row["peak_safe_torque"] >= np.abs(p.torque).max() * (1 - 1e-12)
        assert row["motor2_holding_torque"] >= np.abs(p.motor2_torque).max() * (1 - 1e-12)
        assert row["safe_deflection"] <= v.safe_deflection(xs).min() * (1 + 1e-12)


def test_leaf_mass_is_the_leaves_volume_of_spring_steel(designs):
    for c, row in designs:
        n, w, t, *_ = _geometry(c)
        # 51CrV4, 7.85 t/m^3 (EN 10083-3 data sheet)
        assert row["leaf_mass"] == pytest.approx(n * c["leaf.length"] * w * t * 7850.0, rel=1e-12)
        assert row["mass"] > row["leaf_mass"]
