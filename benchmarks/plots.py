"""Draw the documentation's benchmark plot from `benchmarks/results/summary.json`.

    python benchmarks/plots.py      # run by benchmarks/run.py after it merges the results

One horizontal bar chart, `docs/img/benchmark-speedups.svg`: for each headline comparison
the peer's time divided by opifex's (log scale; right of 1 means opifex is faster), read from
the same numbers as the tables in `benchmarks/results/README.md`.  A comparison whose result
file or field is missing (a peer that was not installed, a benchmark not run) is left out.
Needs matplotlib; writes nothing else.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

BENCH_DIR = Path(__file__).resolve().parent
SUMMARY = BENCH_DIR / "results" / "summary.json"
OUT = BENCH_DIR.parent / "docs" / "img" / "benchmark-speedups.svg"


def _last(rows: list[dict[str, Any]]) -> dict[str, Any]:
    return rows[-1]


def _mean(xs: list[float]) -> float:
    return sum(xs) / len(xs)


# (label, benchmark file stem, function of that file's JSON -> peer time / opifex time)
COMPARISONS: list[tuple[str, str, Callable[[dict[str, Any]], float]]] = [
    (
        "circle fit, 10^4 pts: scipy lm / fit_shape solve",
        "fit",
        lambda d: 1.0 / d["rows"][0]["solve_ratio"],
    ),
    (
        "sphere, 20 % outliers: pyransac3d / ransac_primitives",
        "fit_robust",
        lambda d: 1.0 / d["sphere"]["time_ratio"],
    ),
    (
        "LJ38 relax: ASE LBFGS / opifex LBFGS",
        "relax",
        lambda d: (
            _mean([r["time_s"] for r in d["ase"]["lbfgs"]])
            / _mean([r["time_s"] for r in d["ours"]["lbfgs"]])
        ),
    ),
    (
        "LJ38 relax: ASE FIRE / opifex FIRE",
        "relax",
        lambda d: (
            _mean([r["time_s"] for r in d["ase"]["fire"]])
            / _mean([r["time_s"] for r in d["ours"]["fire"]])
        ),
    ),
    (
        "neighbour list, largest N: matscipy / radius_graph update",
        "neighbors",
        lambda d: _last(d["rows"])["matscipy_s"] / _last(d["rows"])["opifex_update_s"],
    ),
    (
        "SO(3) log, 10^6: scipy / opifex",
        "groups",
        lambda d: _last(d["rows"])["log:scipy (float64)"] / _last(d["rows"])["log:opifex"],
    ),
    (
        "SO(3) log, 10^6: jaxlie quaternions / opifex",
        "groups",
        lambda d: _last(d["rows"])["log:jaxlie (quaternions)"] / _last(d["rows"])["log:opifex"],
    ),
    (
        "slotted annulus SDF, 10^6: numpy / distance",
        "shapes",
        lambda d: next(r for r in d["distance"] if r["geometry"] == "slotted annulus")[
            "speedup_vs_numpy"
        ],
    ),
    (
        "slotted annulus SDF, 10^6: fused jnp / distance",
        "shapes",
        lambda d: (
            1.0
            / next(r for r in d["distance"] if r["geometry"] == "slotted annulus")["ratio_vs_fused"]
        ),
    ),
    (
        "triangle mesh, finest h: gmsh / triangulate",
        "mesh",
        lambda d: _last(d["rows"])["gmsh_s"] / _last(d["rows"])["opifex_s"],
    ),
    (
        "Betti numbers Z/2, largest circle: gudhi / opifex",
        "topology",
        lambda d: (
            max((r for r in d["rows"] if r["cloud"] == "circle"), key=lambda r: r["n_points"])[
                "gudhi_betti_2_s"
            ]
            / max((r for r in d["rows"] if r["cloud"] == "circle"), key=lambda r: r["n_points"])[
                "opifex_betti_2_s"
            ]
        ),
    ),
    (
        "GNO fwd, 1500 nodes: dense / ours",
        "gno",
        lambda d: (
            next(r for r in d["rows"] if r["n_nodes"] == 1500)["dense_fwd_s"]
            / next(r for r in d["rows"] if r["n_nodes"] == 1500)["fwd_s"]
        ),
    ),
    (
        "GNO training, 512 atoms: optax loop / train_operator",
        "train",
        lambda d: _last(d["scaling"])["steps_per_s"] / _last(d["scaling"])["peer_steps_per_s"],
    ),
]


def speedups(summary: dict[str, Any]) -> list[tuple[str, float]]:
    """The comparisons whose numbers are present and finite, as (label, peer / opifex)."""
    out = []
    for label, stem, ratio in COMPARISONS:
        data = summary["benchmarks"].get(stem)
        if data is None:
            continue
        try:
            value = float(ratio(data))
        except (KeyError, IndexError, StopIteration, TypeError, ZeroDivisionError):
            continue  # the peer was not installed or the benchmark's layout changed
        if math.isfinite(value) and value > 0:
            out.append((label, value))
    return out


def draw(rows: list[tuple[str, float]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # fixed ids and no date stamp: the same numbers give the same file, so git diffs of the
    # SVG show only real changes
    matplotlib.rcParams["svg.hashsalt"] = "opifex-benchmarks"
    matplotlib.rcParams["svg.fonttype"] = "none"  # text stays text: a 10x smaller file
    labels = [label for label, _ in rows][::-1]
    values = [value for _, value in rows][::-1]
    fig, ax = plt.subplots(figsize=(8.0, 0.38 * len(rows) + 1.2))
    colours = ["#2b7bba" if v >= 1 else "#d1495b" for v in values]
    ax.barh(range(len(rows)), values, color=colours)
    ax.set_xscale("log")
    ax.axvline(1.0, color="black", linewidth=0.8)
    # room on both sides for the value labels on a log axis
    ax.set_xlim(min(min(values), 1.0) / 2.0, max(max(values), 1.0) * 4.0)
    ax.set_yticks(range(len(rows)), labels, fontsize=8)
    ax.set_xlabel("peer time / opifex time (log scale; > 1: opifex faster)")
    for i, v in enumerate(values):
        ax.text(v, i, f" {v:.3g}x", va="center", fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    fig.savefig(tmp, format="svg", metadata={"Date": None})
    plt.close(fig)
    tmp.replace(path)  # atomic: the docs never see half a plot


def main() -> int:
    summary = json.loads(SUMMARY.read_text(encoding="utf-8"))
    rows = speedups(summary)
    if not rows:
        print(f"no comparisons found in {SUMMARY}")
        return 1
    draw(rows, OUT)
    print(f"wrote {OUT} ({len(rows)} comparisons)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
