"""vssea.datasheet: Grioli et al.'s quantities and the paper's Table I row, computed.

The physics checks use independent references: the closed-form zero-deflection stiffness of eight
cantilevers (Eq. 9 at q = 0), U = integral of tau dq, the rated-speed bound on the change time,
the energy a (1 - cos) roller move must cost at equilibrium (motor-2 inertia, viscous and copper
loss in closed form), and the work-energy bounds at a deflection (the screw efficiencies).
"""

import json
import math

import numpy as np
import pandas as pd
import pytest

import vssea
from vssea import datasheet as D


@pytest.fixture(scope="module")
def sim(config, torque_map):
    return vssea.Simulator(config, torque_map)


@pytest.fixture(scope="module")
def sheet(sim):
    return D.datasheet(simulator=sim)


@pytest.fixture(scope="module")
def written(sheet, sim, tmp_path_factory):
    out = tmp_path_factory.mktemp("datasheet")
    return out, D.write(sheet, out, map=sim.map)


def _steps(sheet, at):
    return [s for s in sheet["stiffness_steps"] if s["at"] == at]


def test_table_i_row_computed(sheet):
    row = sheet["table_i"]
    assert set(row) == set(D.PAPER_TABLE_I)
    soft, stiff = sheet["stiffness_range"]
    assert soft == pytest.approx(21.0, abs=0.5) and stiff == pytest.approx(985.0, abs=5)
    assert row["deflection_range"] == "+-25.0 deg"
    assert row["energy_fixed_stiffness"] == "ZEC" and row["energy_modulation"] == "BEC"
    # Computed from the mass model (tests/test_mass.py checks the model itself).
    assert sheet["torque_density"] == pytest.approx(sheet["peak_output_torque"] / sheet["mass"], rel=1e-12)
    assert row["torque_density"].startswith(f"{sheet['torque_density']:.1f} Nm/kg (")
    assert sheet["torque_density_low"] < sheet["torque_density"] < sheet["torque_density_high"]


def test_change_time_within_paper_and_above_no_load_speed_bound(sheet, config):
    # The paper: softest -> stiffest within 1 s (Sec. V, Fig. 13). It cannot beat the roller travel
    # covered at motor 2's no-load speed at its driver's output voltage: (x_max - x_min) / (eta w_0).
    eta = config["ball_screw.lead"] / (2 * math.pi)
    w0 = config["motor2.output_voltage_ratio"] * config["motor2.supply_voltage"] * config["motor2.speed_constant"]
    bound = (config["rollers.max"] - config["rollers.min"]) / (eta * w0)
    for key in ("change_time_soft_to_stiff", "change_time_stiff_to_soft"):
        assert bound <= sheet[key] <= 1.0, key
    soft, stiff = sheet["stiffness_range"]
    assert sheet["modulation_speed_average"] == pytest.approx((stiff - soft) / sheet["change_time_soft_to_stiff"])
    assert sheet["modulation_speed_peak"] > sheet["modulation_speed_average"]


def test_families_files_parse_with_units_and_physics(written, sheet, config):
    out, _ = written
    tq = pd.read_csv(out / "datasheet_torque_deflection.csv")
    kq = pd.read_csv(out / "datasheet_stiffness_deflection.csv")
    assert list(tq.columns) == ["stiffness_setting [Nm/rad]", "roller_position [m]", "deflection [rad]", "torque [Nm]"]
    assert list(kq.columns) == ["stiffness_setting [Nm/rad]", "roller_position [m]", "deflection [rad]", "stiffness [Nm/rad]"]
    leaf_i = config["leaf.width"] * config["leaf.thickness"] ** 3 / 12
    c = 3 * config["leaf.count"] * config["leaf.youngs_modulus"] * leaf_i * config["vsam.lever_radius"] ** 2
    k0s, xs = [], []
    for (setting, x), g in tq.groupby(["stiffness_setting [Nm/rad]", "roller_position [m]"], sort=False):
        q, tau = g["deflection [rad]"].to_numpy(), g["torque [Nm]"].to_numpy()
        k = kq.loc[g.index, "stiffness [Nm/rad]"].to_numpy()
        assert np.allclose(q, -q[::-1]) and np.all(np.diff(q) > 0)
        np.testing.assert_allclose(tau, -tau[::-1], rtol=0, atol=1e-9 * np.abs(tau).max())  # odd
        np.testing.assert_allclose(k, k[::-1], rtol=1e-9)  # even
        assert np.all(np.diff(tau) > 0) and np.all(k > 0)  # within the safe range: no snap-through
        np.testing.assert_allclose(np.gradient(tau, q)[1:-1], k[1:-1], rtol=0.01)  # stiffness = d tau / dq
        mid = len(q) // 2
        assert q[mid] == 0.0
        # Eq. 9 at q = 0 (large and small deflection models agree there): 8 cantilevers, 3 E I r^2 n / x^3.
        assert k[mid] == pytest.approx(c / x**3, rel=2e-3)
        assert k[mid] == pytest.approx(setting, rel=2e-3)
        k0s.append(k[mid])
        xs.append(x)
    assert len(k0s) == len(sheet["per_stiffness"])
    order = np.argsort(xs)[::-1]  # from the free end toward the clamp
    assert np.all(np.diff(np.asarray(k0s)[order]) > 0)  # stiffer toward the clamp


def test_per_stiffness_limits_energy_and_hold(written, sheet, config):
    out, _ = written
    per = pd.read_csv(out / "datasheet_per_stiffness.csv")
    assert "max_deflection [rad]" in per.columns and "peak_torque [Nm]" in per.columns and "max_energy [J]" in per.columns
    assert per["stiffness [Nm/rad]"].is_monotonic_increasing
    assert per["max_deflection [rad]"].is_monotonic_decreasing  # stress limits the stiff settings
    assert per["max_deflection [rad]"].iloc[0] == pytest.approx(math.radians(25))  # Table I: +-25 deg
    assert per["limited_by"].iloc[0] == "hard stop" and (per["max_deflection [rad]"] <= math.radians(25) + 1e-12).all()
    for fam, p in zip(sheet["families"], sheet["per_stiffness"], strict=True):
        q, tau = fam["deflection"], fam["torque"]
        assert p["peak_torque"] == pytest.approx(tau[-1], rel=1e-6)
        half = q >= 0
        assert p["max_energy"] == pytest.approx(np.trapezoid(tau[half], q[half]), rel=5e-3)  # U = int tau dq
    # Holding: zero load at equilibrium in every setting (ZEC), and a holding power that grows
    # with the deflection at a deflection.
    assert sheet["hold_load_equilibrium"] == 0.0
    assert (per["hold_power_at_energy_deflection [W]"] > 0).all()
    assert (per["hold_power_at_max_deflection [W]"] >= per["hold_power_at_energy_deflection [W]"]).all()
    assert per["hold_power_at_energy_deflection [W]"].is_monotonic_increasing  # same deflection, stiffer: more force
    mx = sheet["max_stored_energy"]
    assert mx["value"] >= per["max_energy [J]"].max() - 1e-12


def _closed_form_move_energy(config, x0, x1, move_time):
    """Motor 2 following a (1 - cos) half cycle from x0 to x1 with no load: the electrical energy is
    the viscous work plus the copper loss of the current (J theta'' + b theta') / kt."""
    eta = config["ball_screw.lead"] / (2 * math.pi)
    d = abs(x1 - x0) / eta
    t = np.linspace(0.0, move_time, 20001)
    w = 0.5 * d * (math.pi / move_time) * np.sin(math.pi * t / move_time)
    a = 0.5 * d * (math.pi / move_time) ** 2 * np.cos(math.pi * t / move_time)
    j, b = config["motor2.inertia"], config["motor2.viscous"]
    kt, r = config["motor2.torque_constant"], config["motor2.resistance"]
    return float(np.trapezoid(b * w**2 + r * ((j * a + b * w) / kt) ** 2, t))


def test_energy_to_change_stiffness_at_equilibrium(sheet, config):
    eq = _steps(sheet, "equilibrium")
    assert len(eq) == len(sheet["per_stiffness"]) - 1
    ups = [s["energy_up"] for s in eq]
    assert all(e > 0 for e in ups) and np.all(np.diff(ups) > 0)  # larger step, longer travel, more energy
    for s in eq:
        assert s["potential_change"] == 0.0  # no energy in the leaves at zero deflection
        expected = _closed_form_move_energy(config, s["roller_from"], s["roller_to"], s["move_time"])
        assert s["energy_up"] == pytest.approx(expected, rel=0.02)
        assert s["energy_back"] == pytest.approx(s["energy_up"], rel=0.01)  # no conservative load: symmetric
        assert s["hold_power_model"] == 0.0 and s["faults"] == ""
    assert sheet["energy_soft_to_stiff"] == eq[-1]["energy_up"]


def test_energy_to_change_stiffness_at_a_deflection(sheet, config, torque_map):
    eq, de = _steps(sheet, "equilibrium"), _steps(sheet, "deflection")
    assert len(de) == len(eq) and sheet["energy_deflection"] > 0
    assert np.all(np.diff([s["potential_change"] for s in de]) > 0)
    eff, eff_b = config["ball_screw.efficiency"], config["ball_screw.backdrive_efficiency"]
    for a, b in zip(eq, de, strict=True):
        assert b["to_stiffness"] == a["to_stiffness"] and b["potential_change"] > 0
        assert b["max_current"] < config["motor2.current_peak"]  # bounded (BEC)
        # Same roller motion as at equilibrium, plus the leaves' energy: driving the screw against
        # the axial force costs between the energy actually stored (the gear yields a little, so
        # the deflection drops) and the nominal dU / efficiency. Softening gets back at most dU and
        # at least eff_b times it. Tolerance: 1 % of the equilibrium work, the part that differs
        # with the loop's tracking under load.
        tol = 0.01 * a["work_up"]
        x0, x1 = b["roller_from"], b["roller_to"]
        du_actual = float(torque_map.energy(x1, b["deflection_held"]) - torque_map.energy(x0, b["deflection"]))
        d_up, d_back = b["work_up"] - a["work_up"], b["work_back"] - a["work_back"]
        assert du_actual - tol <= d_up <= b["potential_change"] / eff + tol
        assert -b["potential_change"] - tol <= d_back <= -eff_b * du_actual + tol
        assert b["energy_back"] < a["energy_back"] < a["energy_up"] * 1.01 < b["energy_up"] * 1.01
    # Holding the stiffest settings: the copper power of eta F_ax at the deflection actually held,
    # plus the loop's hunting seen at equilibrium.
    for a, b in list(zip(eq, de, strict=True))[-2:]:
        tau2 = float(torque_map.motor2_torque(b["roller_to"], b["deflection_held"]))
        model = config["motor2.resistance"] * (tau2 / config["motor2.torque_constant"]) ** 2
        assert b["hold_power"] == pytest.approx(model + a["hold_power"], rel=0.1)


def test_written_files(written, sheet):
    out, paths = written
    names = {p.rsplit("/", 1)[-1] for p in paths}
    assert {
        "datasheet.md",
        "datasheet.json",
        "datasheet_torque_deflection.csv",
        "datasheet_stiffness_deflection.csv",
        "datasheet_per_stiffness.csv",
        "datasheet_stiffness_change.csv",
        "datasheet_families.png",
        "datasheet_energy.png",
        "datasheet_table_i.csv",
        "datasheet_mass.csv",
    } <= names
    # Table I: the paper's eight rows as printed, then the model's.
    t1 = pd.read_csv(out / "datasheet_table_i.csv", keep_default_na=False, dtype=str)
    assert list(t1["actuator"]) == [a["actuator"] for a in D.PAPER_TABLE_I_ACTUATORS] + ["VSSEA"]
    dlr = t1[t1["actuator"] == "DLR-VSJ"].iloc[0]
    assert (dlr["torque_density"], dlr["modulation_speed"], dlr["stiffness_range"]) == ("22.27", "2350", "50 - 820")
    assert t1.iloc[-1]["torque_density"] == sheet["table_i"]["torque_density"]
    mass = pd.read_csv(out / "datasheet_mass.csv")
    assert mass["count"].mul(mass["unit_mass [kg]"]).sum() == pytest.approx(sheet["mass"])
    meta = json.loads((out / "datasheet.json").read_text())
    assert meta["format"] == "vssea-datasheet" and meta["units"]["change_time_soft_to_stiff"] == "s"
    assert meta["paper_table_i"] == D.PAPER_TABLE_I and meta["paper"]["modulation_speed"]["source"].startswith("Table I")
    assert meta["paper_table_i_actuators"] == json.loads(json.dumps(D.PAPER_TABLE_I_ACTUATORS))
    assert meta["units"]["torque_density"] == "Nm/kg" and meta["mass"] == sheet["mass"]
    assert meta["change_time_soft_to_stiff"] == sheet["change_time_soft_to_stiff"]
    steps = pd.read_csv(out / "datasheet_stiffness_change.csv", keep_default_na=False)
    assert list(steps.columns) == [f"{k} [{u}]" if u else k for k, u in D.STEP_UNITS.items()]
    assert len(steps) == len(sheet["stiffness_steps"])
    text = (out / "datasheet.md").read_text()
    assert "| stiffness range | 20 - 1000 Nm/rad | 21.0 - 984.6 Nm/rad |" in text
    assert "Sec. V (Fig. 13)" in text and "Table I" in text  # the paper's numbers are cited
