"""The build backend (``buildsys/vssea_build.py``): it asks maturin for a manylinux_2_28 wheel
unless the caller chose, and it adds the documentation to the wheel with a correct RECORD. The
real wheel's tag is checked by ``auditwheel show`` in ``.ci/run`` (``buildsys/check_wheel.py``)."""

import base64
import hashlib
import importlib.metadata
import pathlib
import sys
import zipfile

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "buildsys"))
vssea_build = pytest.importorskip("vssea_build", reason="the backend imports maturin (installed with the build)")


def test_the_default_build_is_manylinux_2_28_by_zig(monkeypatch):
    monkeypatch.delenv("MATURIN_PEP517_ARGS", raising=False)
    assert vssea_build._settings(None)["maturin.build-args"] == "--zig --compatibility manylinux_2_28"
    # The caller's own build arguments win, unchanged.
    assert vssea_build._settings({"build-args": "--compatibility off"}) == {"build-args": "--compatibility off"}
    monkeypatch.setenv("MATURIN_PEP517_ARGS", "--compatibility off")
    assert "maturin.build-args" not in vssea_build._settings({})


def _record_ok(z: zipfile.ZipFile) -> list[str]:
    record = next(n for n in z.namelist() if n.endswith(".dist-info/RECORD"))
    rows = [ln.split(",") for ln in z.read(record).decode().splitlines() if ln]
    assert rows[-1] == [record, "", ""]
    listed = {name for name, _, _ in rows}
    assert listed == set(z.namelist())
    for name, digest, size in rows[:-1]:
        data = z.read(name)
        assert digest == "sha256=" + base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode(), name
        assert int(size) == len(data), name
    return sorted(listed)


def test_add_docs_puts_every_doc_in_the_package_with_its_hash(tmp_path):
    wheel = tmp_path / "vssea-0.1.0-cp310-abi3-manylinux_2_28_x86_64.whl"
    with zipfile.ZipFile(wheel, "w") as z:
        z.writestr("vssea/__init__.py", "x = 1\n")
        body = b"x = 1\n"
        digest = base64.urlsafe_b64encode(hashlib.sha256(body).digest()).rstrip(b"=").decode()
        z.writestr("vssea-0.1.0.dist-info/RECORD", f"vssea/__init__.py,sha256={digest},6\nvssea-0.1.0.dist-info/RECORD,,\n")
    added = vssea_build.add_docs(wheel)
    docs = sorted(p.name for p in (ROOT / "docs").glob("*.md"))
    assert added == [f"vssea/docs/{d}" for d in docs]
    with zipfile.ZipFile(wheel) as z:
        names = _record_ok(z)
        assert z.read("vssea/docs/dynamics.md") == (ROOT / "docs" / "dynamics.md").read_bytes()
    assert "vssea/__init__.py" in names
    assert vssea_build.add_docs(wheel) == added  # twice: the same files, not duplicated
    with zipfile.ZipFile(wheel) as z:
        assert _record_ok(z) == names


def test_an_installed_wheel_is_abi3_manylinux_2_28():
    """For a regular install (CI's ``pip install ".[test]"``); an editable install's tag is local."""
    dist = importlib.metadata.distribution("vssea")
    if (dist.read_text("direct_url.json") or "").find('"editable": true') >= 0:
        pytest.skip("editable install: its tag says nothing about the wheel")
    tags = [ln.split(":", 1)[1].strip() for ln in (dist.read_text("WHEEL") or "").splitlines() if ln.startswith("Tag:")]
    assert tags and all(t.startswith("cp310-abi3-manylinux_2_28_") for t in tags), tags
    import vssea._docs

    assert vssea._docs.folder() is not None and "dynamics" in vssea._docs.names()


def test_the_finished_wheel_replaces_maturins_copy(tmp_path, monkeypatch):
    """What .ci/run checks is the wheel pip installed, docs included, not maturin's first copy."""
    monkeypatch.setenv("CARGO_TARGET_DIR", str(tmp_path / "target"))
    (tmp_path / "target" / "wheels").mkdir(parents=True)
    (tmp_path / "target" / "wheels" / "vssea.whl").write_bytes(b"maturin's")
    (tmp_path / "out").mkdir()
    final = tmp_path / "out" / "vssea.whl"
    final.write_bytes(b"with the docs")
    assert vssea_build.keep_copy(final).read_bytes() == b"with the docs"
    monkeypatch.setenv("CARGO_TARGET_DIR", str(tmp_path / "nowhere"))
    assert vssea_build.keep_copy(final) is None
