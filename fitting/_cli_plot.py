"""Plots for the command line: matplotlib (Agg) when installed, else a plain SVG writer.

Two kinds of figure: `scatter` (a point cloud and the boundaries of shapes, as dots; 3D data
are shown in their x-y projection) and `lines` (curves against a step or epoch axis, linear or
logarithmic).  Each returns the path it wrote: ``<stem>.png`` with matplotlib, ``<stem>.svg``
without.  Both write atomically (`write_atomic`).  matplotlib is the optional extra
``opifex[plot]``; nothing else in the package needs it.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ._cli_io import write_atomic, write_text

COLORS = ("#0072b2", "#e69f00", "#009e73", "#cc79a7", "#56b4e9", "#d55e00")


def _pyplot():
    """matplotlib's pyplot on the Agg backend, or None when matplotlib is not installed."""
    try:
        import matplotlib
    except ImportError:
        return None
    matplotlib.use("Agg", force=True)  # files only: never open a window
    import matplotlib.pyplot as plt

    return plt


def _save_figure(fig, plt, path: Path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return write_atomic(path, lambda fh: fh.write(buf.getvalue()))


def scatter(
    stem: Path,
    data: np.ndarray,
    shapes: Sequence[tuple[str, np.ndarray]],
    *,
    title: str = "",
) -> Path:
    """Data points (black, drawn last) and labelled boundary samples of shapes (colours), x-y plane.

    Args:
        stem: output path without extension.
        data: `(n, dim)` points.
        shapes: (label, `(m, dim)` boundary points) per shape.
        title: figure title.

    Returns:
        The file written.
    """
    data = np.asarray(data)[:, :2]
    plt = _pyplot()
    if plt is not None:
        fig, ax = plt.subplots(figsize=(5.5, 5.5))
        for k, (label, pts) in enumerate(shapes):
            pts = np.asarray(pts)[:, :2]
            ax.scatter(pts[:, 0], pts[:, 1], s=3, c=COLORS[(k + 1) % len(COLORS)], label=label)
        # the data on top, small and dark, so a good fit does not hide them
        ax.scatter(data[:, 0], data[:, 1], s=0.6, c="black", label="data", linewidths=0)
        ax.set_aspect("equal")
        ax.set_xlabel("x")
        ax.set_ylabel("y")
        ax.set_title(title)
        ax.legend(loc="upper right", markerscale=4, fontsize=8)
        return _save_figure(fig, plt, Path(f"{stem}.png"))
    return _svg_scatter(Path(f"{stem}.svg"), data, shapes, title)


def lines(
    stem: Path,
    series: dict[str, tuple[Sequence[float], Sequence[float]]],
    *,
    x_label: str,
    y_label: str,
    log_y: bool = False,
    title: str = "",
    hline: tuple[str, float] | None = None,
) -> Path:
    """Curves `series[label] = (x, y)` on shared axes, with an optional dashed level.

    Args:
        stem: output path without extension.
        series: label -> (x values, y values).
        x_label, y_label, title: axis labels and title.
        log_y: logarithmic y axis (non-positive values are dropped from the plot).
        hline: (label, y) of a dashed horizontal reference line.

    Returns:
        The file written.
    """
    plt = _pyplot()
    if plt is not None:
        fig, ax = plt.subplots(figsize=(6.4, 4.0))
        for k, (label, (x, y)) in enumerate(series.items()):
            ax.plot(x, y, color=COLORS[k % len(COLORS)], label=label, lw=1.6)
        if hline is not None:
            ax.axhline(hline[1], color="#555555", ls="--", lw=1, label=hline[0])
        if log_y:
            ax.set_yscale("log")
        ax.set_xlabel(x_label)
        ax.set_ylabel(y_label)
        ax.set_title(title)
        ax.legend(fontsize=8)
        return _save_figure(fig, plt, Path(f"{stem}.png"))
    return _svg_lines(Path(f"{stem}.svg"), series, x_label, y_label, log_y, title, hline)


def loss_curves(stem: Path, history: dict, *, y_label: str, title: str) -> Path:
    """Training and validation loss per epoch of a `train_operator` history, log scale."""
    epochs = list(range(1, len(history["train_loss"]) + 1))
    series = {"train": (epochs, history["train_loss"]), "validation": (epochs, history["val_loss"])}
    return lines(stem, series, x_label="epoch", y_label=y_label, log_y=True, title=title)


# ---------------------------------------------------------------- SVG fallback

_W, _H, _PAD = 640, 420, (70, 20, 30, 50)  # width, height, (left, right, top, bottom)


def _page(elements: list[str], width: int = _W, height: int = _H) -> str:
    return "\n".join(
        [
            f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}">',
            f'<rect width="{width}" height="{height}" fill="white"/>',
            *elements,
            "</svg>\n",
        ]
    )


def _escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def _frame(lo, hi, width, height):
    """Pixel maps for data ranges lo/hi (2 each) inside the padded page."""
    left, right, top, bottom = _PAD

    def px(x):
        return left + (np.asarray(x, float) - lo[0]) / (hi[0] - lo[0]) * (width - left - right)

    def py(y):
        return top + (hi[1] - np.asarray(y, float)) / (hi[1] - lo[1]) * (height - top - bottom)

    return px, py


def _range(values: np.ndarray) -> tuple[float, float]:
    lo, hi = float(np.min(values)), float(np.max(values))
    pad = 0.05 * (hi - lo) if hi > lo else 0.5 * max(abs(lo), 1.0)
    return lo - pad, hi + pad


def _svg_scatter(path: Path, data, shapes, title: str) -> Path:
    everything = np.concatenate([data, *[np.asarray(p)[:, :2] for _, p in shapes]])
    (x0, x1), (y0, y1) = _range(everything[:, 0]), _range(everything[:, 1])
    side = max(x1 - x0, y1 - y0)  # equal aspect: one scale on both axes
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    lo, hi = (cx - side / 2, cy - side / 2), (cx + side / 2, cy + side / 2)
    size = 560
    px, py = _frame(lo, hi, size, size)
    out = [
        f'<text x="{size / 2}" y="18" text-anchor="middle" font-size="14">{_escape(title)}</text>'
    ]
    groups = [
        (label, np.asarray(p)[:, :2], COLORS[(k + 1) % len(COLORS)])
        for k, (label, p) in enumerate(shapes)
    ] + [("data", data, "black")]
    for k, (label, pts, color) in enumerate(groups):
        out += [
            f'<circle cx="{a:.1f}" cy="{b:.1f}" r="1.1" fill="{color}"/>'
            for a, b in zip(px(pts[:, 0]), py(pts[:, 1]), strict=True)
        ]
        out.append(
            f'<text x="{size - 24}" y="{40 + 16 * k}" text-anchor="end" font-size="12" '
            f'fill="{color}">{_escape(label)}</text>'
        )
    return write_text(path, _page(out, size, size))


def _ticks(lo: float, hi: float) -> list[float]:
    step = 10 ** math.floor(math.log10((hi - lo) / 4)) if hi > lo else 1.0
    for factor in (1, 2, 5, 10):
        if (hi - lo) / (step * factor) <= 6:
            step *= factor
            break
    first = math.ceil(lo / step) * step
    return [first + k * step for k in range(int((hi - first) / step) + 1)]


def _svg_lines(path: Path, series, x_label, y_label, log_y, title, hline) -> Path:
    def fy(y):
        y = np.asarray(y, float)
        return np.log10(np.where(y > 0, y, np.nan)) if log_y else y

    xs = np.concatenate([np.asarray(x, float) for x, _ in series.values()])
    ys = np.concatenate([fy(y) for _, y in series.values()] + ([fy([hline[1]])] if hline else []))
    ys = ys[np.isfinite(ys)]
    (x0, x1), (y0, y1) = _range(xs), _range(ys if ys.size else np.zeros(1))
    px, py = _frame((x0, y0), (x1, y1), _W, _H)
    left, right, top, bottom = _PAD
    out = [
        f'<line x1="{left}" y1="{_H - bottom}" x2="{_W - right}" y2="{_H - bottom}" '
        'stroke="black"/>',
        f'<line x1="{left}" y1="{top}" x2="{left}" y2="{_H - bottom}" stroke="black"/>',
        f'<text x="{(left + _W - right) / 2}" y="{_H - 12}" text-anchor="middle" '
        f'font-size="13">{_escape(x_label)}</text>',
        f'<text x="16" y="{(top + _H - bottom) / 2}" text-anchor="middle" font-size="13" '
        f'transform="rotate(-90 16 {(top + _H - bottom) / 2})">'
        f"{_escape(y_label + (' (log10)' if log_y else ''))}</text>",
        f'<text x="{_W / 2}" y="18" text-anchor="middle" font-size="14">{_escape(title)}</text>',
    ]
    for t in _ticks(x0, x1):
        out.append(
            f'<text x="{float(px(t)):.1f}" y="{_H - bottom + 16}" text-anchor="middle" '
            f'font-size="11">{t:g}</text>'
        )
    for t in _ticks(y0, y1):
        out.append(
            f'<text x="{left - 6}" y="{float(py(t)) + 4:.1f}" text-anchor="end" '
            f'font-size="11">{t:g}</text>'
        )
    for k, (label, (x, y)) in enumerate(series.items()):
        color = COLORS[k % len(COLORS)]
        keep = np.isfinite(fy(y))
        pts = " ".join(
            f"{a:.1f},{b:.1f}"
            for a, b in zip(px(np.asarray(x, float)[keep]), py(fy(y)[keep]), strict=True)
        )
        out.append(f'<polyline points="{pts}" fill="none" stroke="{color}" stroke-width="2"/>')
        out.append(
            f'<text x="{_W - right - 8}" y="{top + 16 * (k + 1)}" text-anchor="end" '
            f'font-size="12" fill="{color}">{_escape(label)}</text>'
        )
    if hline is not None and np.isfinite(fy([hline[1]])[0]):
        b = float(py(fy([hline[1]])[0]))
        out.append(
            f'<line x1="{left}" y1="{b:.1f}" x2="{_W - right}" y2="{b:.1f}" stroke="#555" '
            f'stroke-dasharray="4 3"/><text x="{left + 4}" y="{b - 4:.1f}" font-size="11" '
            f'fill="#555">{_escape(hline[0])}</text>'
        )
    return write_text(path, _page(out))
