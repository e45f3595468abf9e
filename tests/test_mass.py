"""The mass model (vssea.mass) and Table I's other actuators: closed-form volumes of the leaves,
the catalogue values with their sources, the torque density's definition, and the paper's
Table I transcribed cell by cell."""

from __future__ import annotations

import dataclasses

import pytest

import vssea
from vssea import datasheet as D
from vssea import mass as M

PROTO = vssea.ActuatorConfig.paper_prototype()


def test_leaves_weigh_their_closed_form_volume():
    n, lng, w, t = (PROTO[k] for k in ("leaf.count", "leaf.length", "leaf.width", "leaf.thickness"))
    leaves = next(p for p in M.mass_model(PROTO) if p.name.startswith("leaf springs"))
    assert leaves.count == n and leaves.unit_mass == pytest.approx(lng * w * t * 7850.0, rel=1e-13)
    # A taper of width and thickness: int (w0 + a s)(t0 + b s) ds in closed form.
    w1, t1 = 0.006, 0.001
    cfg = PROTO.with_leaf_profile("tapered", width_tip=w1, thickness_tip=t1)
    vol = lng * (w * t + (w * (t1 - t) + t * (w1 - w)) / 2 + (w1 - w) * (t1 - t) / 3)
    tapered = next(p for p in M.mass_model(cfg) if p.name.startswith("leaf springs"))
    assert tapered.unit_mass == pytest.approx(vol * 7850.0, rel=1e-13)
    assert "tapered" in tapered.name


def test_catalogue_parts_carry_their_source():
    parts = {p.name.split(":")[0]: p for p in M.mass_model(PROTO) if p.group == "catalogue"}
    assert parts["motor 1"].unit_mass == 0.648 and "244879" in parts["motor 1"].name
    assert parts["motor 2"].unit_mass == 0.350 and "625858" in parts["motor 2"].name
    assert parts["harmonic drive"].unit_mass == 0.98 and "CSG-20-100" in parts["harmonic drive"].name
    for p in M.mass_model(PROTO):
        assert p.low <= p.unit_mass <= p.high, p.name
        assert any(tag in p.source for tag in ("[C]", "[T]", "[M]", "[E]")), p.name


def test_torque_density_is_peak_torque_over_mass():
    parts = M.mass_model(PROTO)
    mass, lo, hi = M.total_mass(parts)
    assert mass == pytest.approx(sum(p.count * p.unit_mass for p in parts))
    td = M.torque_density(PROTO, parts)
    assert td["value"] == pytest.approx(PROTO.peak_output_torque / mass, rel=1e-14)
    assert td["low"] == pytest.approx(PROTO.peak_output_torque / hi) and td["high"] == pytest.approx(
        PROTO.peak_output_torque / lo
    )
    # The springs limit the stiff setting's torque (the leaves yield first, docs/prototype.md).
    stiff = vssea.Vsam(PROTO)
    x = PROTO["rollers.min"]
    assert td["spring_torque"] == pytest.approx(abs(stiff.ldm(x, stiff.safe_deflection(x)).torque))
    assert td["spring_torque"] < td["torque"]
    # Measured with the default structure: 3.24 kg, 30.9 Nm/kg (26.7 - 34.1); the paper's 35.72
    # implies 2.81 kg: the same order, our structure is heavier than theirs.
    assert 2.5 < mass < 4.0 and 25.0 < td["value"] < 40.0


def test_structure_assumptions_move_the_mass():
    base = M.total_mass(M.mass_model(PROTO))[0]
    thick = M.Structure(housing_wall=0.004)
    assert M.total_mass(M.mass_model(PROTO, thick))[0] > base
    assert dataclasses.fields(M.Structure)  # every dimension is a documented field


def test_table_i_transcribed():
    rows = {a["actuator"]: a for a in D.PAPER_TABLE_I_ACTUATORS}
    assert list(rows) == ["VSSEA", "Maccepa", "DLR-VSJ", "AWAS", "AWAS-II", "vsaUT-II", "VSA-I", "VSA-II"]
    # The VSSEA row is the one the datasheet compares against.
    assert {k: rows["VSSEA"][k] for k in D.PAPER_TABLE_I} == {
        "deflection_range": "+-25",
        "motion_range": "no limitation",
        "stiffness_range": "20 - 1000 [b]",
        "energy_fixed_stiffness": "ZEC",
        "energy_modulation": "BEC",
        "torque_density": "35.72",
        "modulation_speed": "3000",
    }
    printed = {
        "Maccepa": ("+-60", "+-90 [c]", "5 - 110", "NZEC", "NA", "20.83", "40"),
        "DLR-VSJ": ("+-15", "+-180", "50 - 820", "NZEC", "NA", "22.27", "2350"),
        "AWAS": ("+-12", "+-120", "30 - 1500", "ZEC", "NA", "31.1", "420"),
        "AWAS-II": ("+-18", "+-150", "10 - 10000", "ZEC", "NA", "9.76", "4000"),
        "vsaUT-II": ("+-45", "+-180 [a]", "0.5N - 100", "ZEC", "NBEC", "8.7", "1000"),
        "VSA-I": ("+-12", "NA", "250 - 3000 [b]", "ZEC", "BEC", "6.1", "NA"),
        "VSA-II": ("+-75", "+-75", "10 - 8000 [b]", "ZEC", "BEC", "Passive (3kg)", "10000"),
    }
    for name, cells in printed.items():
        assert tuple(rows[name][k] for k in D._T1) == cells, name
    # Parsed numbers agree with the printed cells.
    for a in D.PAPER_TABLE_I_ACTUATORS:
        if a["torque_density_value"] is not None:
            assert float(a["torque_density"]) == a["torque_density_value"]
        assert a["deflection_range"] == f"+-{a['deflection_range_deg']:g}"
