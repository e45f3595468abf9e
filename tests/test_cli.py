"""The command line as a user runs it (subprocess): exit codes, files written, files that parse."""

import subprocess
import sys

import numpy as np

import vssea


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "vssea.cli", *args], capture_output=True, text=True, cwd=cwd)


def test_map_build_with_plots(tmp_path):
    r = run("map", "build", "--out", str(tmp_path), "--plots", "--nx", "64", "--nq", "64")
    assert r.returncode == 0, r.stderr
    m = vssea.TorqueMap.load(tmp_path / "torque_map.vsmap", vssea.ActuatorConfig.paper_prototype())
    assert m.grid["nx"] == 64
    import matplotlib.image as mpimg

    for name in ("fig5c_torque_components.png", "fig7_torque_stiffness.png", "fig8_motor2_load.png"):
        img = mpimg.imread(tmp_path / name)
        assert img.shape[0] > 200 and img.shape[1] > 400
        assert np.std(img) > 0.01  # not blank: curves were drawn
    assert "21.00 Nm/rad" in (tmp_path / "summary.md").read_text()


def test_plots_in_a_vector_format(tmp_path):
    r = run("plots", "--out", str(tmp_path), "--format", "pdf", "--dpi", "72")
    assert r.returncode == 0, r.stderr
    names = ("fig5c_torque_components", "fig7_torque_stiffness", "fig8_motor2_load")
    assert r.stdout.split() == [str(tmp_path / f"{n}.pdf") for n in names]
    for n in names:
        assert (tmp_path / f"{n}.pdf").read_bytes().startswith(b"%PDF")
    assert not list(tmp_path.glob("*.png"))
    bad = run("plots", "--out", str(tmp_path), "--dpi", "lots")
    assert bad.returncode == 2 and "'lots' is outside the allowed range [20, 1200] (dots per inch)" in bad.stderr


def test_config_show_validate_and_bad_file(tmp_path):
    r = run("config", "show")
    assert r.returncode == 0 and "[leaf]" in r.stdout
    p = tmp_path / "c.toml"
    p.write_text(r.stdout)
    assert run("config", "validate", str(p)).returncode == 0
    p.write_text(r.stdout.replace("count = 8", "count = 0"))
    bad = run("config", "validate", str(p))
    assert bad.returncode == 2
    assert bad.stderr.strip().count("\n") == 0 and "leaf.count = 0" in bad.stderr
    assert "Traceback" not in bad.stderr
    missing = run("map", "build", "--config", str(tmp_path / "absent.toml"), "--out", str(tmp_path))
    assert missing.returncode == 2 and "Traceback" not in missing.stderr


def test_help_on_every_command():
    for args in (
        ["--help"],
        ["map", "--help"],
        ["map", "build", "--help"],
        ["config", "show", "--help"],
        ["config", "validate", "--help"],
        ["plots", "--help"],
    ):
        r = run(*args)
        assert r.returncode == 0 and "usage" in r.stdout
