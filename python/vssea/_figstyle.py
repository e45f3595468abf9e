"""The rules every figure of vssea follows, in one place (used by :mod:`vssea.figures` and
:mod:`vssea.plots`).

- **No legend over data.** Each figure has one legend, below its axes (matplotlib's
  ``outside lower center``, which constrained layout keeps clear of every axes), naming every
  series once; a quantity keeps its colour and line style across the panels of a figure.
- **References on top.** A reference is black and dashed, drawn over the curve that tracks it,
  so where the tracking is exact both stay visible.
- **No twin axes.** A second quantity with another unit gets its own panel with its own labelled
  axis, so no curve can lie on another only because two autoscaled axes happen to line up.
- **Panel letters.** The paper's letters where the paper has the figure (a, b, c in order
  otherwise), read row by row: left to right, then top to bottom. A paper panel drawn on more than
  one axes (its angles and its torques) takes one row and keeps its letter on each axes, followed
  by what that axes shows.
- **Raw and filtered** where quantization dominates a trace (a loop hunting one encoder count):
  the raw trace light and thin, the filtered one over it, its legend entry naming the filter.
- **Safe ranges marked**: solid inside the safe deflection (the leaves below yield, the roller on
  the leaf, before the torque peak), dotted past it, the end marked per setting.
- **Files**: PNG (default, 150 dpi), SVG or PDF; point clouds and raw traces are rasterized in the
  vector formats (so a file stays small) at the same dpi; no timestamps in the files, so the same
  figure gives the same bytes.
"""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")  # headless by default; callers with a GUI can switch backends first
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

#: The figure file formats (``--format``).
FORMATS = ("png", "svg", "pdf")
#: The default resolution, dots per inch (``--dpi``).
DEFAULT_DPI = 150.0
#: Width of the centred moving average drawn over quantized traces, s.
FILTER_WINDOW = 0.05

#: One colour per quantity, the same in every figure.
COLOURS = {
    "ref": "k",
    "q_g": "C0",
    "q_l": "C1",
    "tau_l": "C2",
    "tau_s": "C3",
    "deflection": "C0",
    "stiffness_zero": "C0",
    "stiffness": "C1",
    "i_m2": "C2",
}

# Metadata keys whose default is the time of writing: left out, so the files are reproducible.
_NO_DATES = {"png": None, "svg": {"Date": None}, "pdf": {"CreationDate": None, "ModDate": None}}


def grid(nrows: int, ncols: int, title: str, figsize=None, **kw):
    """A figure of ``nrows x ncols`` axes (constrained layout), with a grid on each."""
    fig, axes = plt.subplots(
        nrows, ncols, figsize=figsize or (5.2 * ncols, 3.0 * nrows), constrained_layout=True, squeeze=False, **kw
    )
    fig.suptitle(title)
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    return fig, axes


def legend(fig, extra=(), ncols: int | None = None, fontsize: float = 8.0):
    """The figure's one legend, below its axes: every labelled artist of every axes once (by label,
    in the order they were drawn), then ``extra`` ``(handle, label)`` pairs."""
    seen: dict[str, object] = {}
    for ax in fig.axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab and not lab.startswith("_") and lab not in seen:
                seen[lab] = h
    for h, lab in extra:
        seen.setdefault(lab, h)
    n = len(seen)
    if n == 0:
        return None
    cols = ncols or min(n, 4)
    return fig.legend(list(seen.values()), list(seen), loc="outside lower center", ncols=cols, fontsize=fontsize, frameon=False)


def proxy(**style):
    """A legend handle for a line style that stands for several curves (``proxy(color="k", ls=":")``)."""
    from matplotlib.lines import Line2D

    return Line2D([], [], **style)


def raw_and_filtered(ax, t, x, *, colour: str, name: str, window: float = FILTER_WINDOW):
    """``x(t)`` raw (light, thin) and as a centred moving average over ``window`` s (the filter in
    its label); returns ``(raw line, filtered line)``."""
    from .analysis import moving_average

    t, x = np.asarray(t, dtype=float), np.asarray(x, dtype=float)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    n = max(1, int(round(window / dt)))
    n += 1 - n % 2  # odd: centred
    (raw,) = ax.plot(t, x, color=colour, lw=0.5, alpha=0.3, label=f"{name}, raw (every tick)", rasterized=True)
    (filt,) = ax.plot(
        t, moving_average(x, n), color=colour, lw=1.4, label=f"{name}, centred {1e3 * n * dt:.0f} ms moving average"
    )
    return raw, filt


def save(fig, base: str | os.PathLike, fmt: str = "png", dpi: float | None = None, previews: dict | None = None) -> str:
    """Save ``fig`` as ``base.<fmt>`` (``fmt`` one of :data:`FORMATS`) at ``dpi`` (default
    :data:`DEFAULT_DPI`), close it, return the path. A PDF has no browser view of its own: with
    ``previews`` (a dict) its PNG at the same dpi goes into ``previews[path]`` for the HTML report."""
    if fmt not in FORMATS:
        plt.close(fig)
        raise ValueError(f"figure format {fmt!r}: expected one of {', '.join(FORMATS)}")
    path = f"{os.fspath(base)}.{fmt}"
    dpi = dpi or DEFAULT_DPI
    try:
        # A fixed salt for the SVG's element ids (random otherwise), so the same figure gives the same bytes.
        with matplotlib.rc_context({"svg.hashsalt": "vssea"}):
            fig.savefig(path, dpi=dpi, metadata=_NO_DATES[fmt])
        if fmt == "pdf" and previews is not None:
            import io

            buf = io.BytesIO()
            fig.savefig(buf, format="png", dpi=dpi)
            previews[path] = buf.getvalue()
    finally:
        plt.close(fig)
    return path
