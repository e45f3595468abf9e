"""The types a user's checker sees: the extension module's stubs match what it registers
(``mypy.stubtest``), the examples pass ``mypy --strict``, a misspelt mode or experiment is a type
error, and every ``Literal`` alias of :mod:`vssea.types` lists exactly what the core accepts."""

import ast
import json
import pathlib
import re
import subprocess
import sys
import typing

import pytest

import vssea
from vssea import _core
from vssea import types as T

ROOT = pathlib.Path(__file__).resolve().parent.parent
STUB = ROOT / "python" / "vssea" / "_core.pyi"


def _mypy(*args: str, cwd: pathlib.Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", *args], cwd=cwd, capture_output=True, text=True, timeout=900)


def test_stubtest_finds_the_stubs_and_the_module_agree():
    """Every name the module registers is in ``_core.pyi`` with the same parameters, and nothing else."""
    r = _mypy("mypy.stubtest", "vssea._core", "--mypy-config-file", str(ROOT / "pyproject.toml"), cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr


def test_the_stubs_hold_no_docstrings():
    """The documentation is the Rust ``///`` comments (the runtime ``__doc__``), written once."""
    tree = ast.parse(STUB.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef):
            assert ast.get_docstring(node) is None, getattr(node, "name", "module")


def test_the_runtime_docs_of_the_extension_are_not_empty():
    for name in ("ActuatorConfig", "Vsam", "TorqueMap", "Pid", "DeviceConfig", "run_scenario", "tip_load"):
        assert (getattr(_core, name).__doc__ or "").strip(), name


def test_examples_pass_mypy_strict_and_a_misspelt_mode_does_not(tmp_path):
    """One mypy run: the examples are clean under ``--strict``; a file with a misspelt mode, a
    misspelt experiment and a misspelt scenario option gets exactly those three errors."""
    bad = tmp_path / "typo.py"
    bad.write_text(
        "import vssea\n"
        "sim = vssea.Simulator(spring='sdm')\n"
        "sim.run('link_positon', 1.0)\n"
        "sim.experiment('fig9_sfot')\n"
        "sim.run('link_position', 1.0, substep=10)\n"
    )
    r = _mypy("mypy", "--strict", "--follow-imports=silent", "--no-error-summary", str(ROOT / "examples"), str(bad), cwd=ROOT)
    lines = [ln for ln in r.stdout.splitlines() if ": error:" in ln]
    assert [ln for ln in lines if "typo.py" not in ln] == [], r.stdout + r.stderr
    rows = sorted({int(ln.split(":")[1]) for ln in lines})
    assert rows == [3, 4, 5], r.stdout
    assert "link_positon" in r.stdout and "fig9_sfot" in r.stdout and "substep" in r.stdout


# -- every Literal lists exactly what the core takes ----------------------------------------------


def _refused(field: str, value: object, **extra: object) -> list[str]:
    """The variants the core lists when ``field`` of a scenario spec is ``value`` (serde's
    ``unknown variant ..., expected one of ...``)."""
    spec = {"mode": "off", "duration": 0.01, "spring": "sdm", **extra}
    node: dict = spec
    *path, last = field.split(".")
    for key in path:
        node = node.setdefault(key, {})
    node[last] = value
    with pytest.raises(vssea.ScenarioError) as e:
        _core.run_scenario(_core.ActuatorConfig.paper_prototype(), None, json.dumps(spec))
    m = re.search(r"expected (?:one of )?(.+)", str(e.value))
    assert m, str(e.value)
    return re.findall(r"`([^`]+)`", m.group(1))


@pytest.mark.parametrize(
    ("alias", "field", "extra"),
    [
        (T.Mode, "mode", {}),
        (T.Motor2Mode, "motor2_mode", {}),
        (T.Derivative, "derivative", {}),
        (T.CurrentLimit, "plant.current_limit", {}),
        (T.MotorModel, "plant.motor_model", {}),
        (T.ProfileKind, "reference.kind", {}),
        (T.WallSide, "wall.side", {"wall": {"angle": 0.1, "stiffness": 1.0, "damping": 0.0}}),
    ],
)
def test_a_literal_is_what_the_scenario_spec_accepts(alias, field, extra):
    assert sorted(_refused(field, "nope", **extra)) == sorted(typing.get_args(alias))


def test_the_named_springs_are_the_cores():
    names = [n for n in typing.get_args(T.SpringName)]
    for n in names:  # each runs
        _core.run_scenario(
            _core.ActuatorConfig.paper_prototype(),
            vssea.TorqueMap.build(_core.ActuatorConfig.paper_prototype(), 8, 8)._raw if n == "map" else None,
            json.dumps({"mode": "off", "duration": 0.002, "spring": n}),
        )
    assert set(_refused("spring", "nope")) >= set(names)


def test_experiment_names_panels_modes_and_variants_are_the_cores_table():
    table = _core.experiment_table()
    assert [e["name"] for e in table] == list(typing.get_args(T.ExperimentName))
    assert {m for e in table for m in e["modes"]} == set(typing.get_args(T.ExperimentMode))
    assert {v for e in table for v in e["variants"]} == set(typing.get_args(T.ExperimentVariant))
    assert [p[0] for p in _core.experiment_panels()] == list(typing.get_args(T.PanelName))
    assert list(vssea.EXPERIMENTS) == list(typing.get_args(T.PanelName))


def test_validity_reasons_and_modes_are_the_cores():
    assert list(_core.validity_reasons()) == list(typing.get_args(T.ValidityReason))
    assert list(vssea.simulation.MODES) == list(typing.get_args(T.Mode))


def test_leaf_profile_kinds_are_the_cores():
    cfg = _core.ActuatorConfig.paper_prototype()
    with pytest.raises(vssea.ConfigError) as e:
        cfg.with_leaf_profile("nope")  # type: ignore[arg-type]
    for kind in typing.get_args(T.LeafProfileKind):
        assert kind in str(e.value), (kind, str(e.value))


def test_clock_literal_is_what_the_runner_takes():
    for clock in typing.get_args(T.Clock):
        vssea.device.Device("sim", spring="sdm", clock=clock)
    with pytest.raises(ValueError) as e:
        vssea.device.Device("sim", spring="sdm", clock="nope")  # type: ignore[arg-type]
    for clock in typing.get_args(T.Clock):
        assert clock in str(e.value)


@pytest.mark.parametrize(
    ("typed", "field", "extra", "not_in_spec"),
    [
        (T.RunArgs, "nope", {}, {"seed"}),  # seed is the sensors' (Simulator.run puts it there)
        (T.PlantOptions, "plant.nope", {}, set()),
        (T.SensorOptions, "sensors.nope", {}, set()),
        (T.Initial, "initial.nope", {}, set()),
        (T.Wall, "wall.nope", {"wall": {"angle": 0.1, "stiffness": 1.0, "damping": 0.0}}, set()),
    ],
)
def test_a_typed_dict_has_exactly_the_fields_of_the_spec(typed, field, extra, not_in_spec):
    keys = set(typed.__required_keys__) | set(typed.__optional_keys__)
    assert keys - not_in_spec == set(_refused(field, 1.0, **extra))
