"""The API reference builds from the docstrings with every Sphinx warning an error, and the
public docstrings say what a user needs: units, how arrays behave, what is raised."""

import html
import pathlib
import pydoc
import re
import subprocess
import sys

import vssea
import vssea.types

ROOT = pathlib.Path(__file__).resolve().parent.parent


def test_the_api_reference_builds_without_a_warning(tmp_path):
    out = tmp_path / "html"
    r = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html", str(ROOT / "docs" / "api"), str(out)],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert r.returncode == 0, r.stdout + r.stderr

    def text(page: str) -> str:
        return html.unescape(re.sub(r"<[^>]+>", "", (out / page).read_text()))

    page = text("mechanics.html")
    for phrase in ("ldm(x_r, q)", '"past the torque peak"', "Nm/rad", "ElasticaError", "paper_prototype", "ArrayLike"):
        assert phrase in page, phrase
    assert "_NestedSequence" not in page  # ArrayLike is shown by its name
    assert "run(mode, duration" in text("simulation.html") and "class vssea.Pid" in text("simulation.html")
    assert "class vssea.DeviceConfig" in text("device.html") and "class vssea.device.Driver" in text("device.html")


def test_help_of_ldm_says_units_arrays_fields_reasons_and_errors():
    text = pydoc.render_doc(vssea.Vsam.ldm, renderer=pydoc.plaintext)
    for phrase in (
        "m from the clamp",
        "rad",
        "Broadcast",
        "Nm/rad",
        "roller off the leaf end",
        "bending stress above yield",
        "past the torque peak",
        "Raises",
        "ElasticaError",
    ):
        assert phrase in text, phrase


FILE_IO = {"load", "save"}  # a path in, no quantity


def test_public_functions_document_their_units_or_say_they_have_none():
    """Each public method of the mechanics classes names a unit (or says it is dimensionless)."""
    units = ("m", "rad", "Nm", "N", "J", "Pa", "dimensionless", "s")
    for cls in (vssea.Vsam, vssea.TorqueMap):
        for name, member in vars(cls).items():
            if name.startswith("_") or name in FILE_IO or not callable(getattr(member, "__func__", member)):
                continue
            doc = re.sub(r"[,;:.()]", " ", getattr(cls, name).__doc__ or "")
            assert any(f" {u} " in f" {doc} " or f" {u}/" in doc for u in units), f"{cls.__name__}.{name}"
    for fn in (vssea.elastica.tip_load, vssea.elastica.load_for_deflection, vssea.elastica.roller_contact):
        assert "Raises" in (fn.__doc__ or ""), fn.__name__


def test_every_public_name_has_a_docstring():
    import inspect

    missing = []
    mods = [vssea, vssea.mechanics, vssea.elastica, vssea.simulation, vssea.results, vssea.experiments, vssea.analysis]
    mods += [vssea.mass, vssea.device, vssea.protocol, vssea.types]
    for m in mods:
        for name in m.__all__:
            obj = getattr(m, name)
            if not (inspect.isfunction(obj) or inspect.isclass(obj)):
                continue
            if not (obj.__doc__ or "").strip():
                missing.append(f"{m.__name__}.{name}")
            for key, member in vars(obj).items() if inspect.isclass(obj) else ():
                f = getattr(member, "__func__", member)
                if not key.startswith("_") and (inspect.isfunction(f) or isinstance(member, property)):
                    if not (member.__doc__ or "").strip():
                        missing.append(f"{m.__name__}.{name}.{key}")
    assert missing == []
