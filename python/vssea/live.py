"""A live view of a device run: a matplotlib figure of the run's telemetry as it arrives.

``vssea run EXPERIMENT --device ADDR|sim --live`` opens it for a run on a device, on ``vssea
emulate`` over UDP or on the in-process simulated actuator; in Python, pass
:meth:`LiveView.update` as the ``telemetry`` callback of :class:`vssea.device.Device`. Without a
display (a headless matplotlib backend such as Agg) every frame is written to a PNG file instead
of a window.

**Off the control loop.** The loop runs in the core, in its own thread; it copies each row into a
queue allocated before the run (never allocating, never waiting on the view). This thread takes
the queued rows every ``telemetry_interval`` s and hands them to :meth:`LiveView.update`, which
copies the last ``window`` seconds into a ring buffer allocated once, so its memory does not grow
with the run. Drawing happens here too, at most once per block of rows: frames are due every
``1 / fps`` s of *run* time, and when a block spans several frame times (the figure drew slowly,
or a stepped-clock run goes faster than real time) only the newest is drawn and the others are
counted in :attr:`LiveView.frames_skipped`. Skipping is for the display only: the run's log keeps
every row, and a run with the view is the run without it, bit for bit (the tests check both).

**Why matplotlib, not a web page.** The package already depends on matplotlib for its figures, so
the view adds no dependency, no server, port or browser to the bench PC, and it is tested here as
it runs, with the Agg backend drawing the real figure. A browser page would need a web server in
the CLI and a headless browser (Chromium and its libraries) to test it: heavy for every CI run.
"""

from __future__ import annotations

import math
import os

import numpy as np

from ._core import VsseaError

__all__ = ["DEFAULT_PANELS", "LiveView", "headless"]

#: The panels of the default view: ``(y label, channels)``; every channel is a run-log channel
#: (:data:`vssea.device.RUN_CHANNELS`), plotted in its own unit.
DEFAULT_PANELS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("reference and link angle", ("ref", "meas_q_l", "meas_deflection")),
    ("motor currents [A]", ("i_m1_cmd", "i_m2_cmd", "meas_i_m1")),
    ("loop timing [s]", ("lateness", "compute")),
)

_HEADLESS = {"agg", "pdf", "ps", "svg", "cairo", "pgf", "template"}


def headless() -> bool:
    """Whether matplotlib's backend draws no window (Agg and the file backends)."""
    import matplotlib

    return matplotlib.get_backend().lower() in _HEADLESS


def _positive(name: str, value: float) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise VsseaError(f"live.{name} = {value!r}: must be a finite number > 0")
    return v


class LiveView:
    """A figure of the last ``window`` s of a run, redrawn from its telemetry blocks.

    - ``dt``: the run's period, s (sets the ring buffer's length, ``window / dt`` rows, and the
      frame times in ticks).
    - ``window``: how much of the run is shown, s (default 5).
    - ``fps``: frames per second of run time (default 10); a block spanning several frame times
      draws the newest only (see :attr:`frames_skipped`).
    - ``panels``: ``(y label, channel names)`` per panel (default :data:`DEFAULT_PANELS`).
    - ``png``: write every frame to this file (atomically: a viewer never sees half a frame)
      instead of showing a window; the default, None, shows a window unless matplotlib is
      :func:`headless`, when a figure is drawn off screen (:attr:`figure`) and not shown.

    Bad values raise :class:`vssea.VsseaError` naming the setting (``live.fps``) and the value;
    an unknown channel names the channels there are.
    """

    def __init__(
        self,
        dt: float = 1e-3,
        window: float = 5.0,
        fps: float = 10.0,
        panels=DEFAULT_PANELS,
        png: str | os.PathLike | None = None,
        title: str = "vssea run",
    ) -> None:
        from .device import RUN_CHANNELS

        self.dt = _positive("dt", dt)
        self.window = _positive("window", window)
        self.fps = _positive("fps", fps)
        index = {name: (i, unit) for i, (name, unit, _) in enumerate(RUN_CHANNELS)}
        names = ["t"] + [c for _, chans in panels for c in chans]
        for c in names:
            if c not in index:
                raise VsseaError(f"live.panels: unknown channel {c!r}; one of {', '.join(index)}")
        self.channels: tuple[str, ...] = tuple(dict.fromkeys(names))
        self._src = [index[c][0] for c in self.channels]
        self._tick = index["tick"][0]
        #: Rows the ring holds: the last ``window`` s.
        self.capacity = max(2, round(self.window / self.dt))
        #: Frame times are every ``frame_ticks`` ticks of the run (``1 / fps`` s, at least one tick).
        self.frame_ticks = max(1, round(1.0 / (self.fps * self.dt)))
        self._ring = np.full((len(self.channels), self.capacity), np.nan)
        self._shown = np.empty_like(self._ring)
        #: Telemetry rows received so far.
        self.rows = 0
        #: Frames drawn so far.
        self.frames_drawn = 0
        #: Frames whose time came while an earlier one was being drawn: not drawn (display only).
        self.frames_skipped = 0
        self._next_frame = 0  # index of the next frame time (tick = index * frame_ticks)
        self._last_tick = -1
        self.png = os.fspath(png) if png is not None else None
        self.title = title
        self.figure, self._lines, self._axes = self._make_figure(panels, index)

    def _make_figure(self, panels, index):
        if self.png is not None or headless():
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            fig = Figure(figsize=(9, 7), layout="constrained")
            FigureCanvasAgg(fig)
        else:
            import matplotlib.pyplot as plt

            fig = plt.figure(figsize=(9, 7), layout="constrained")
            plt.show(block=False)
        axes = fig.subplots(len(panels), 1, sharex=True, squeeze=False)[:, 0]
        lines = []
        for ax, (label, chans) in zip(axes, panels, strict=True):
            for c in chans:
                (line,) = ax.plot([], [], lw=1.0, label=f"{c} [{index[c][1]}]")
                lines.append((line, self.channels.index(c)))
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
            # Beside the axes, never over the data.
            ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, borderaxespad=0.0)
        axes[-1].set_xlabel("run time t [s]")
        return fig, lines, axes

    def update(self, block) -> None:
        """Take a telemetry block (:class:`vssea.device.TelemetryBlock` or its ``(channels, rows)``
        array, rows in tick order) into the window and draw a frame if one is due."""
        data = block if isinstance(block, np.ndarray) else block.data
        n = data.shape[1]
        if n == 0:
            return
        cap = self.capacity
        keep = min(n, cap)
        start = (self.rows + n - keep) % cap  # ring position of the first row kept
        first = min(keep, cap - start)  # rows up to the ring's end, then the rest from 0
        for i, src in enumerate(self._src):
            row = data[src]
            self._ring[i, start : start + first] = row[n - keep : n - keep + first]
            if keep > first:
                self._ring[i, : keep - first] = row[n - keep + first :]
        self.rows += n
        self._last_tick = int(data[self._tick, -1])
        due = self._last_tick // self.frame_ticks  # the newest frame time reached
        if due >= self._next_frame:
            self.frames_skipped += due - self._next_frame
            self._next_frame = due + 1
            self.draw()

    def window_data(self) -> dict[str, np.ndarray]:
        """The rows in the window, oldest first, by channel (copies)."""
        m = min(self.rows, self.capacity)
        start = self.rows % self.capacity if self.rows >= self.capacity else 0
        return {c: np.roll(self._ring[i], -start)[:m].copy() for i, c in enumerate(self.channels)}

    def draw(self) -> None:
        """Draw the window now (also called by :meth:`update` when a frame is due)."""
        m = min(self.rows, self.capacity)
        if m == 0:
            return
        start = self.rows % self.capacity if self.rows >= self.capacity else 0
        # Oldest first, into the buffer allocated once (the lines hold views of it).
        tail = self.capacity - start
        self._shown[:, :tail] = self._ring[:, start:]
        self._shown[:, tail:] = self._ring[:, :start]
        shown = self._shown[:, :m]
        t = shown[0]
        for line, i in self._lines:
            line.set_data(t, shown[i])
        for ax in self._axes:
            ax.relim()
            ax.autoscale_view(scalex=False)
        t_end = float(t[-1])
        self._axes[0].set_xlim(max(0.0, t_end - self.window), max(t_end, self.window))
        self._axes[0].set_title(
            f"{self.title}: t = {t_end:.2f} s; frames drawn {self.frames_drawn + 1}, skipped {self.frames_skipped} "
            "(display only: the log keeps every row)",
            fontsize=9,
        )
        self.frames_drawn += 1
        if self.png is not None:
            tmp = self.png + ".part.png"
            self.figure.savefig(tmp, dpi=80)
            os.replace(tmp, self.png)
        else:
            self.figure.canvas.draw()
            self.figure.canvas.flush_events()

    def summary(self) -> str:
        """One line: rows received, frames drawn and skipped."""
        return (
            f"live view: {self.rows} rows received, {self.frames_drawn} frames drawn, {self.frames_skipped} skipped "
            "(display only; the run's log keeps every row)"
        )
