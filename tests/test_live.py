"""The live view of a device run (``vssea.live``, ``vssea run ... --live``), drawn by matplotlib's
headless Agg backend: the real figure, off screen.

Asserted exactly, on the stepped clock (virtual time, the same under any load): the view shows
the last ``window`` s of the run's own log, bit for bit; a run with the view is the run without
it, bit for bit, in process and through the sockets to ``vssea emulate``; every frame time is
either drawn or counted as skipped; the loop goes on while the view is still drawing (a view
held until the run has passed a later tick would deadlock a loop that waited for it); the view's
memory does not grow with the run."""

import json
import os
import subprocess
import sys
import threading
import tracemalloc

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest
from test_cli import run as cli
from test_device import Recorder
from test_device_udp import _device, _emulator, _in_process, _same, _stop

import vssea
from vssea import device as D
from vssea.live import LiveView

SPRING = "sdm"


def _block(ticks, dt=1e-3):
    """A telemetry block of rows ``ticks``: ``t = tick dt``, every other channel a known function of the tick."""
    ticks = np.asarray(ticks, dtype=float)
    data = np.empty((len(D.RUN_CHANNELS), len(ticks)))
    for i, (name, _, _) in enumerate(D.RUN_CHANNELS):
        data[i] = ticks * dt if name == "t" else ticks if name == "tick" else np.sin(ticks * 1e-3 + i)
    return data


def _bits_equal(a, b):
    a, b = np.ascontiguousarray(a), np.ascontiguousarray(b)
    return a.shape == b.shape and bool((a.view(np.uint64) == b.view(np.uint64)).all())


def test_window_is_the_last_rows_in_order_across_the_ring_end():
    view = LiveView(dt=1e-3, window=0.1, fps=10.0)  # 100 rows, a frame every 100 ticks
    assert view.capacity == 100 and view.frame_ticks == 100
    # Blocks of 7, 130 (more than the ring), 1 and 55 rows: the ring wraps at every size.
    k = 0
    for n in (7, 130, 1, 55):
        view.update(_block(range(k, k + n)))
        k += n
        w = view.window_data()
        expected = _block(range(max(0, k - 100), k))
        for c in view.channels:
            j = [n for n, _, _ in D.RUN_CHANNELS].index(c)
            assert _bits_equal(w[c], expected[j]), (c, k)
    assert view.rows == k == 193


def test_every_frame_time_is_drawn_or_counted_skipped():
    view = LiveView(dt=1e-3, window=1.0, fps=10.0)
    view.update(_block(range(0, 50)))  # frame 0 (tick 0) due: drawn
    assert (view.frames_drawn, view.frames_skipped) == (1, 0)
    view.update(_block(range(50, 99)))  # no frame time crossed
    assert (view.frames_drawn, view.frames_skipped) == (1, 0)
    view.update(_block(range(99, 420)))  # frames 1, 2, 3, 4 due: the newest drawn, three skipped
    assert (view.frames_drawn, view.frames_skipped) == (2, 3)
    view.update(_block(range(420, 500)))  # frame 5 (tick 500) not yet
    view.update(_block([500]))
    assert (view.frames_drawn, view.frames_skipped) == (3, 3)
    assert view.frames_drawn + view.frames_skipped == 500 // view.frame_ticks + 1
    assert "3 frames drawn, 3 skipped (display only" in view.summary()


def test_the_figure_shows_the_window():
    view = LiveView(dt=1e-3, window=0.5, fps=10.0)
    view.update(_block(range(0, 800)))
    w = view.window_data()
    fig = view.figure
    fig.canvas.draw()
    img = np.asarray(fig.canvas.buffer_rgba())
    assert img.shape[0] > 300 and np.std(img[..., :3]) > 5, "curves were drawn"
    lines = [ln for ax in fig.axes for ln in ax.get_lines()]
    assert len(lines) == sum(len(c) for _, c in vssea.live.DEFAULT_PANELS)
    for line in lines:
        name = line.get_label().split(" [")[0]
        assert _bits_equal(np.asarray(line.get_xdata()), w["t"])
        assert _bits_equal(np.asarray(line.get_ydata()), w[name])
    assert fig.axes[0].get_xlim() == pytest.approx((0.799 - 0.5, 0.799))  # the last window s
    # Legends sit beside the axes, not on the data.
    for ax in fig.axes:
        box, leg = ax.get_window_extent(), ax.get_legend().get_window_extent()
        assert leg.x0 >= box.x1


def test_png_frames_are_written_whole(tmp_path):
    png = tmp_path / "live.png"
    view = LiveView(dt=1e-3, window=0.2, fps=20.0, png=png)
    view.update(_block(range(0, 120)))
    img = matplotlib.image.imread(png)
    assert img.shape[0] > 300 and np.std(img) > 0.01
    assert list(tmp_path.iterdir()) == [png], "no partial file left"


def test_bad_settings_are_named():
    for kw, says in (
        ({"fps": 0}, "live.fps = 0"),
        ({"window": float("nan")}, "live.window = nan"),
        ({"dt": -1e-3}, "live.dt = -0.001"),
        ({"panels": (("x", ("q_typo",)),)}, "unknown channel 'q_typo'"),
    ):
        with pytest.raises(vssea.VsseaError, match=says):
            LiveView(**kw)


def test_memory_does_not_grow_with_the_run():
    """What a block costs, frames aside (one frame every 200 s of run time: the first only)."""
    view = LiveView(dt=1e-3, window=0.5, fps=0.005)
    block = _block(range(0, 50))
    tick = [n for n, _, _ in D.RUN_CHANNELS].index("tick")

    def feed(blocks):
        for k in blocks:
            block[tick] = np.arange(k * 50, k * 50 + 50)
            view.update(block)

    feed(range(20))  # the first frame drawn
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    feed(range(20, 2020))  # 100 000 rows more
    grown = tracemalloc.get_traced_memory()[0] - before
    tracemalloc.stop()
    # 100 000 rows of the shown channels would be 7 MB; the ring holds 500 rows, allocated once.
    assert view.rows == 101_000 and view.frames_drawn == 1 and grown < 16 * 1024, grown


def test_a_run_with_the_view_is_the_run_without_and_the_view_is_its_tail():
    spec_args = ("gear_position", 1.5)
    spec_kw = {"reference": 0.2, "stiffness": 985.0}
    plain = D.Device("sim", spring=SPRING, clock="stepped").run(*spec_args, **spec_kw)
    view = LiveView(dt=1e-3, window=0.5, fps=10.0)
    dev = D.Device("sim", spring=SPRING, clock="stepped", telemetry=view.update, telemetry_interval=0.005)
    r = dev.run(*spec_args, **spec_kw)
    assert r.completed and r.summary["telemetry_dropped"] == 0
    _same(r, plain)
    assert view.rows == r.rows == 1500
    w = view.window_data()
    for c in view.channels:
        assert _bits_equal(w[c], r[c][-500:]), c
    assert view.frames_drawn >= 1
    assert view.frames_drawn + view.frames_skipped == (r.rows - 1) // view.frame_ticks + 1


def test_the_loop_goes_on_while_the_view_draws():
    """The view's first frame waits until the driver has been read at tick 300: were the loop
    waiting for the view, the driver would never get there and the wait would end unfulfilled."""
    reached = threading.Event()

    class Counting(Recorder):
        def read(self, counts, currents):
            if self.reads == 300:
                reached.set()
            return super().read(counts, currents)

    view = LiveView(dt=1e-3, window=0.2, fps=10.0)
    draw = view.draw
    waited = []

    def slow_draw():
        if not waited:
            waited.append(reached.wait(60.0))  # a dead test bound, not a timing
        draw()

    view.draw = slow_draw
    dev = D.Device(Counting(), spring=SPRING, clock="stepped", telemetry=view.update, telemetry_interval=0.001)
    r = dev.run("gear_position", 0.5, reference=0.0, stiffness=100.0)
    assert waited == [True], "the loop passed tick 300 while the first frame was being drawn"
    assert r.completed and view.rows == r.rows == 500
    assert view.frames_drawn + view.frames_skipped == 499 // view.frame_ticks + 1


def test_live_view_of_a_run_on_the_emulator_over_loopback(tmp_path):
    """``vssea emulate`` in a second process on the stepped link clock: the view of the run over
    the sockets is the tail of its log, and the run is the in-process run bit for bit."""
    sim = vssea.Simulator(spring=SPRING)
    spec = D.experiment_spec(sim, "fig11_stiff_slow", duration=1.0)
    view = LiveView(dt=1e-3, window=0.4, fps=20.0, title="fig11 on vssea emulate")
    world = tmp_path / "world.json"
    world.write_text(json.dumps(spec))
    with _emulator("--spec", str(world)) as emu:
        r = _device(emu.address, telemetry=view.update, telemetry_interval=0.005).run_spec(spec)
        _stop(emu)
    assert r.completed, r.summary["stop_reason"]
    _same(r, _in_process().run_spec(spec))
    assert view.rows == r.rows == 1000
    w = view.window_data()
    for c in view.channels:
        assert _bits_equal(w[c], r[c][-400:]), c
    assert view.frames_drawn + view.frames_skipped == 999 // view.frame_ticks + 1


def test_cli_live_without_a_display_writes_frames(tmp_path):
    args = ["run", "fig11_stiff_slow", "--device", "sim", "--clock", "stepped", "--live", "--quiet"]
    env = {**os.environ, "MPLBACKEND": "Agg"}  # headless even where a display is set
    r = subprocess.run(
        [sys.executable, "-m", "vssea.cli", *args, "--set", "duration=0.6", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        env=env,
    )
    assert r.returncode == 0, r.stderr
    png = tmp_path / "live.png"
    assert f"each frame is written to {png}" in r.stdout
    assert "- live view: 600 rows received" in r.stdout and "skipped (display only" in r.stdout
    img = matplotlib.image.imread(png)
    assert img.shape[0] > 300 and np.std(img) > 0.01
    bad = cli("run", "fig11", "--live", "--out", str(tmp_path))
    assert bad.returncode == 2 and "--live shows a device run" in bad.stderr
