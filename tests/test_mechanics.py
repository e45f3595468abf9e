"""The VSAM model and its torque maps from Python."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import vssea


def test_ldm_assembles_the_independent_contact_reference(reference, vsam, config):
    """Torque, axial force and energy from the 30-digit roller-contact reference, assembled by
    hand with tau = n F_y r cos q (virtual work), F_ax = n F_n sin(phi_c), U = n EI/x * U_hat."""
    n, r = config["leaf.count"], config["vsam.lever_radius"]
    ei = config.leaf_rigidity
    x = 0.06
    for p in reference["roller_contact"]["points"]:
        u = float(p["u"])
        if u * x >= r:
            continue
        q = np.arcsin(u * x / r)
        f, phi = float(p["force"]), float(p["angle"])
        tau = n * r * np.cos(q) * ei / x**2 * f * np.cos(phi)
        fax = n * ei / x**2 * f * np.sin(phi)
        energy = n * ei / x * float(p["energy"])
        got = vsam.ldm(x, q)
        assert abs(got.torque / tau - 1) < 1e-11
        assert abs(got.axial_force / fax - 1) < 1e-10
        assert abs(got.energy / energy - 1) < 1e-10
        assert abs(got.arc_length / (x * float(p["arc_length"])) - 1) < 1e-12


def test_ldm_tends_to_sdm(vsam):
    lo, hi = vsam.roller_limits
    x = np.linspace(lo, hi, 50)
    got = vsam.ldm(x, 1e-4)
    assert np.all(np.abs(got.torque / vsam.sdm_torque(x, 1e-4) - 1) < 1e-6)
    assert np.all(np.abs(got.stiffness / vsam.sdm_stiffness(x, 1e-4) - 1) < 1e-6)


def test_maxwell_reciprocity(vsam):
    """tau = dU/dq and F_ax = -dU/dx_r, so d F_ax/dq = -d tau/dx_r: an invariant of a
    conservative mechanism that the code does not impose (computed separately)."""
    x = np.linspace(0.03, 0.085, 12)
    q = np.linspace(-0.3, 0.3, 12)
    p = vsam.ldm(x, q)
    np.testing.assert_allclose(p.daxial_dq, -p.dtorque_dx, rtol=1e-9)


@settings(max_examples=300, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(-0.43, 0.43))
def test_torque_odd_motor2_even(vsam, t, q):
    lo, hi = vsam.roller_limits
    x = lo + (hi - lo) * t
    a, b = vsam.ldm(x, q), vsam.ldm(x, -q)
    assert a.torque == -b.torque and a.motor2_torque == b.motor2_torque and a.stiffness == b.stiffness


@settings(max_examples=300, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(0.0, 1.0), st.floats(0.0, 1.0))
def test_stiffness_monotone_in_roller_position(vsam, t1, t2, s):
    """In the valid region, moving the rollers toward the clamp stiffens the actuator."""
    lo, hi = vsam.roller_limits
    x1, x2 = sorted((lo + (hi - lo) * t1, lo + (hi - lo) * t2))
    q = s * min(vsam.safe_deflection(x1), vsam.safe_deflection(x2))
    k1, k2 = vsam.ldm(x1, q).stiffness, vsam.ldm(x2, q).stiffness
    assert k1 >= k2


def test_map_lookups_match_ldm(torque_map, vsam):
    rng = np.random.default_rng(5)
    lo, hi = vsam.roller_limits
    x = rng.uniform(lo, hi, 20000)
    q = rng.uniform(-1, 1, x.size) * vsam.safe_deflection(x)
    p = vsam.ldm(x, q)
    keep = np.asarray(p.valid) & (q != 0)
    assert keep.sum() >= 10000
    lk = torque_map.lookup(x[keep], q[keep])
    assert lk.n_outside == 0
    np.testing.assert_allclose(lk.torque, p.torque[keep], rtol=1e-5)
    np.testing.assert_allclose(lk.stiffness, p.stiffness[keep], rtol=1e-5)
    np.testing.assert_allclose(lk.motor2_torque, p.motor2_torque[keep], rtol=1e-5)


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 1.0))
def test_inverse_map_round_trip(torque_map, vsam, t):
    soft, stiff = vsam.stiffness_range()
    k = soft * (stiff / soft) ** t
    x = torque_map.roller_for_stiffness(k)
    assert abs(torque_map.zero_deflection_stiffness(x) / k - 1) < 1e-9


def test_inverse_map_rejects_out_of_range(torque_map):
    with pytest.raises(vssea.MapError, match=r"k = 5000"):
        torque_map.roller_for_stiffness([100.0, 5000.0])


def test_save_load_bit_identical_and_damage_detected(tmp_path, config):
    m = vssea.TorqueMap.build(config, nx=24, nq=20)
    p = tmp_path / "m.vsmap"
    m.save(p)
    data = p.read_bytes()
    back = vssea.TorqueMap.load(p, config)
    back.save(tmp_path / "m2.vsmap")
    assert (tmp_path / "m2.vsmap").read_bytes() == data
    x, q = np.linspace(0.03, 0.08, 7), np.linspace(-0.3, 0.3, 7)
    assert np.array_equal(back.torque(x, q), m.torque(x, q))
    (tmp_path / "t.vsmap").write_bytes(data[: len(data) // 2])
    with pytest.raises(vssea.MapError, match="truncated"):
        vssea.TorqueMap.load(tmp_path / "t.vsmap")
    bad = bytearray(data)
    bad[len(bad) // 2] ^= 1
    (tmp_path / "c.vsmap").write_bytes(bytes(bad))
    with pytest.raises(vssea.MapError, match="corrupt"):
        vssea.TorqueMap.load(tmp_path / "c.vsmap")
    other = config.replace({"leaf.thickness": 0.0014})
    with pytest.raises(vssea.MapError, match="different actuator configuration"):
        vssea.TorqueMap.load(p, other)
    with pytest.raises(OSError):
        vssea.TorqueMap.load(tmp_path / "absent.vsmap")


def test_validity_reasons(vsam, config):
    lo, hi = vsam.roller_limits
    assert vsam.ldm(hi, 0.3).reason == "valid"
    assert vsam.ldm(lo, 0.3).reason == "bending stress above yield"
    short = config.replace({"leaf.length": 0.0905})
    assert vssea.Vsam(short).ldm(hi, 0.43).reason == "roller off the leaf end"


def test_one_point_lookups_take_floats_and_equal_the_array_path(torque_map):
    (x0, x1, _, qmax, _) = torque_map._raw.grid
    points = [(0.5 * (x0 + x1), 0.01), (x0, -0.02), (x1 + 1.0, 0.5 * qmax), (0.5 * (x0 + x1), 2.0 * qmax)]
    points += [(math.nan, 0.01), (0.5 * (x0 + x1), math.inf)]
    for x, q in points:
        one = torque_map.lookup(x, q)
        arr = torque_map.lookup(np.array([x]), np.array([q]))
        for name in ("torque", "stiffness", "motor2_torque"):
            a, b = getattr(one, name), getattr(arr, name)[0]
            assert type(a) is float
            assert np.array_equal(np.float64(a), b, equal_nan=True), (x, q, name)
        assert one.n_outside == arr.n_outside, (x, q)
        assert np.array_equal(torque_map.torque(x, q), arr.torque[0], equal_nan=True)
        assert np.array_equal(torque_map.stiffness(x, q), arr.stiffness[0], equal_nan=True)
        assert np.array_equal(torque_map.motor2_torque(x, q), arr.motor2_torque[0], equal_nan=True)
