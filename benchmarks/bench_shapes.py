"""Benchmark: opifex signed distances and samplers against hand-written NumPy and fused jnp.

Run from the repository root:

    python benchmarks/bench_shapes.py

Everything runs in float32 (JAX's default; x64 is not enabled) in one process, in well under
two minutes on a 2-core CPU.  Results go to `benchmarks/results/shapes.json` and
`benchmarks/results/shapes.md`.

What is measured
----------------
Signed distance, on 10^6 points drawn uniformly from [-2.5, 2.5]^2, for two primitives and the
two composite shapes of the guide (the slotted annulus and the four-hole plate):

* opifex ms: the public call `geometry.distance(points).block_until_ready()` after
  compilation, best of `DIST_REPS`.  This includes opifex's Python-side dispatch
  (`equinox.filter_jit`, argument checks).  `opifex exe ms` is the same computation through an
  ahead-of-time compiled executable, i.e. without that dispatch.  The opifex, opifex-exe and
  fused calls are timed in turns so that load from other processes hits all three alike.
* compile s: `jax.jit(lambda g, p: g.distance(p)).lower(g, p).compile()` on a fresh function,
  timed before the geometry is ever evaluated: tracing + lowering + XLA compilation.  The
  JSON also records `first_call_overhead_s`, the first public call minus a steady-state one
  (it can reuse the trace cached by the ahead-of-time step, so it is a lower bound).
* numpy ms: the same formulas as vectorised NumPy, written per coordinate as a user would
  (circle |p - c| - r; Quilez box |max(q, 0)| + min(max(q_x, q_y), 0) with q = |p - c| - h;
  difference max(a, -b)), best of `NUMPY_REPS`.  NumPy runs on one thread.
* fused-jnp ms: the same formulas as one `jax.jit`-ed jnp expression on x = p[:, 0] and
  y = p[:, 1] with the shape constants baked in: the floor any SDF library on XLA can reach.
* speed-up = numpy / opifex; ratio vs fused = opifex / fused (1.0 is the floor).
* The opifex, NumPy and fused results are checked to agree to < 1e-5 (max abs difference).

Sampling throughput, n = 10^5, best of `SAMPLE_REPS` with a fresh key per call, after compile:
`sample_boundary` on a Circle (radius 2) and on the slotted annulus, with a NumPy peer for the
circle (uniform angle, points only; opifex also computes normals and weights), and
`sample_interior` on the slotted annulus (and the circle, for reference).  Compile time is
again the ahead-of-time lower + compile of a fresh `jax.jit` wrapper.

Targets from the issue (informational; the exit status ignores them): speed-up over NumPy
>= 5x after compile, compile < 2 s.  The script exits 1 only if the implementations disagree,
because then the timings compare different computations.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from _common import (
    RESULTS_DIR,
    atomic_write_text,
    machine_info,
    time_calls,
    time_interleaved,
)

from opifex.geometry import AbstractGeometry, Circle, Rectangle, difference

N_POINTS = 1_000_000
BOX_HALF_WIDTH = 2.5
DIST_REPS = 20
NUMPY_REPS = 5
SAMPLE_N = 100_000
SAMPLE_REPS = 10
AGREE_TOL = 1e-5
TARGET_SPEEDUP = 5.0
TARGET_COMPILE_S = 2.0

HOLE_CENTRES = ((0.8, 0.8), (-0.8, 0.8), (-0.8, -0.8), (0.8, -0.8))
HOLE_RADIUS = 0.2

# `xp` is `numpy` or `jax.numpy`: one source for both peers guarantees identical formulas.
Formula = Callable[[Any, Any, Any], Any]


def circle_sdf(xp: Any, x: Any, y: Any, cx: float, cy: float, r: float) -> Any:
    return xp.sqrt((x - cx) ** 2 + (y - cy) ** 2) - r


def box_sdf(xp: Any, x: Any, y: Any, cx: float, cy: float, hx: float, hy: float) -> Any:
    # Quilez: outside, distance to the nearest face/corner; inside, the largest face gap
    qx = xp.abs(x - cx) - hx
    qy = xp.abs(y - cy) - hy
    ox = xp.maximum(qx, 0.0)
    oy = xp.maximum(qy, 0.0)
    return xp.sqrt(ox * ox + oy * oy) + xp.minimum(xp.maximum(qx, qy), 0.0)


def circle_formula(xp: Any, x: Any, y: Any) -> Any:
    return circle_sdf(xp, x, y, 0.0, 0.0, 2.0)


def rectangle_formula(xp: Any, x: Any, y: Any) -> Any:
    return box_sdf(xp, x, y, 0.0, 0.0, 1.0, 1.0)


def slotted_annulus_formula(xp: Any, x: Any, y: Any) -> Any:
    ring = xp.maximum(circle_sdf(xp, x, y, 0.0, 0.0, 2.0), -circle_sdf(xp, x, y, 0.0, 0.0, 0.8))
    return xp.maximum(ring, -box_sdf(xp, x, y, 0.0, 0.0, 0.2, 1.5))


def four_hole_plate_formula(xp: Any, x: Any, y: Any) -> Any:
    d = box_sdf(xp, x, y, 0.0, 0.0, 1.0, 1.0)
    for cx, cy in HOLE_CENTRES:
        d = xp.maximum(d, -circle_sdf(xp, x, y, cx, cy, HOLE_RADIUS))
    return d


def slotted_annulus() -> AbstractGeometry:
    z = jnp.zeros(2)
    ring = difference(Circle(z, 2.0), Circle(z, 0.8))
    return difference(ring, Rectangle(z, width=0.4, height=3.0))


def four_hole_plate() -> AbstractGeometry:
    holes = [Circle(jnp.array(c), HOLE_RADIUS) for c in HOLE_CENTRES]
    return difference(Rectangle(jnp.zeros(2), 2.0, 2.0), *holes)


@dataclass(frozen=True)
class Case:
    name: str
    geometry: AbstractGeometry
    formula: Formula


def distance_cases() -> list[Case]:
    return [
        Case("circle", Circle(jnp.zeros(2), 2.0), circle_formula),
        Case("rectangle", Rectangle(jnp.zeros(2), 2.0, 2.0), rectangle_formula),
        Case("slotted annulus", slotted_annulus(), slotted_annulus_formula),
        Case("four-hole plate", four_hole_plate(), four_hole_plate_formula),
    ]


def aot_compile(fn: Callable[..., Any], *args: Any) -> tuple[Any, float, float]:
    """Compile `fn` ahead of time; return the executable, trace+lower s and XLA compile s."""
    t0 = time.perf_counter()
    lowered = jax.jit(fn).lower(*args)
    t1 = time.perf_counter()
    compiled = lowered.compile()
    t2 = time.perf_counter()
    return compiled, t1 - t0, t2 - t1


def bench_distance(case: Case, pts: jax.Array, pts_np: np.ndarray) -> dict[str, Any]:
    g = case.geometry
    # AOT first, while nothing about this geometry has been traced or compiled yet
    exe, trace_s, xla_s = aot_compile(lambda g, p: g.distance(p), g, pts)

    t0 = time.perf_counter()
    first = g.distance(pts).block_until_ready()
    first_s = time.perf_counter() - t0
    assert first.dtype == jnp.float32, first.dtype

    fused_fn = jax.jit(lambda p: case.formula(jnp, p[:, 0], p[:, 1]))
    _, f_trace_s, f_xla_s = aot_compile(fused_fn, pts)
    fused_out = fused_fn(pts).block_until_ready()

    timed = time_interleaved(
        {
            "opifex": lambda: g.distance(pts).block_until_ready(),
            "opifex_exe": lambda: exe(g, pts).block_until_ready(),
            "fused_jnp": lambda: fused_fn(pts).block_until_ready(),
        },
        DIST_REPS,
    )
    opx, opx_exe, fused = timed["opifex"], timed["opifex_exe"], timed["fused_jnp"]

    x_np, y_np = pts_np[:, 0], pts_np[:, 1]
    numpy_out = case.formula(np, x_np, y_np)
    assert numpy_out.dtype == np.float32, numpy_out.dtype
    npy = time_calls(lambda: case.formula(np, x_np, y_np), NUMPY_REPS)

    diff_opx = float(np.max(np.abs(np.asarray(first) - numpy_out)))
    diff_fused = float(np.max(np.abs(np.asarray(fused_out) - numpy_out)))
    return {
        "geometry": case.name,
        "n_points": int(pts.shape[0]),
        "opifex": opx,
        "opifex_exe": opx_exe,
        "numpy": npy,
        "fused_jnp": fused,
        "compile": {"trace_lower_s": trace_s, "xla_compile_s": xla_s, "total_s": trace_s + xla_s},
        "fused_compile": {"trace_lower_s": f_trace_s, "xla_compile_s": f_xla_s},
        "first_call_s": first_s,
        "first_call_overhead_s": first_s - opx["best_s"],
        "speedup_vs_numpy": npy["best_s"] / opx["best_s"],
        "ratio_vs_fused": opx["best_s"] / fused["best_s"],
        "exe_ratio_vs_fused": opx_exe["best_s"] / fused["best_s"],
        "max_abs_diff_opifex_numpy": diff_opx,
        "max_abs_diff_fused_numpy": diff_fused,
        "agree": diff_opx < AGREE_TOL and diff_fused < AGREE_TOL,
    }


def bench_sampler(
    name: str, kind: str, g: AbstractGeometry, key: jax.Array, numpy_peer: Callable | None
) -> dict[str, Any]:
    n = SAMPLE_N
    method = f"sample_{kind}"
    _, trace_s, xla_s = aot_compile(lambda g, k: getattr(g, method)(n, k), g, key)

    k_first, k_reps = jax.random.split(key)
    # keys are sliced out beforehand so the timed loop only contains the sampler call
    keys = list(jax.random.split(k_reps, SAMPLE_REPS))
    t0 = time.perf_counter()
    sample = getattr(g, method)(n, k_first).block_until_ready()
    first_s = time.perf_counter() - t0
    it = iter(keys)
    opx = time_calls(lambda: getattr(g, method)(n, next(it)).block_until_ready(), SAMPLE_REPS)

    # sanity: boundary samples lie on the boundary, interior ones inside
    d = np.asarray(g.distance(sample))
    check = float(np.max(np.abs(d))) if kind == "boundary" else float(np.max(d))

    out: dict[str, Any] = {
        "sampler": method,
        "geometry": name,
        "n_points": n,
        "opifex": opx,
        "points_per_s": n / opx["best_s"],
        "compile": {"trace_lower_s": trace_s, "xla_compile_s": xla_s, "total_s": trace_s + xla_s},
        "first_call_overhead_s": first_s - opx["best_s"],
        "check": {"max_abs_sdf" if kind == "boundary" else "max_sdf": check},
    }
    if numpy_peer is not None:
        npy = time_calls(numpy_peer, SAMPLE_REPS)
        out["numpy"] = npy
        out["numpy_points_per_s"] = n / npy["best_s"]
        out["ratio_vs_numpy"] = out["points_per_s"] / out["numpy_points_per_s"]
    return out


def numpy_circle_boundary(rng: np.random.Generator, r: float) -> Callable[[], np.ndarray]:
    two_pi = np.float32(2 * math.pi)

    def sample() -> np.ndarray:
        theta = rng.random(SAMPLE_N, dtype=np.float32) * two_pi
        return np.stack([r * np.cos(theta), r * np.sin(theta)], axis=-1)

    return sample


def render_table(headers: list[str], rows: list[list[str]]) -> str:
    """A Markdown table with padded columns, so the same text reads well in a terminal."""
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(headers)]

    def line(cells: list[str]) -> str:
        return "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)) + " |"

    sep = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    return "\n".join([line(headers), sep, *(line(r) for r in rows)])


def distance_table(rows: list[dict[str, Any]]) -> str:
    headers = [
        "geometry",
        "opifex ms",
        "opifex exe ms",
        "numpy ms",
        "fused-jnp ms",
        "speed-up vs numpy",
        "ratio vs fused",
        "compile s",
        "max |opifex-numpy|",
    ]
    body = [
        [
            r["geometry"],
            f"{1e3 * r['opifex']['best_s']:.3f}",
            f"{1e3 * r['opifex_exe']['best_s']:.3f}",
            f"{1e3 * r['numpy']['best_s']:.2f}",
            f"{1e3 * r['fused_jnp']['best_s']:.3f}",
            f"{r['speedup_vs_numpy']:.1f}x",
            f"{r['ratio_vs_fused']:.2f}",
            f"{r['compile']['total_s']:.3f}",
            f"{r['max_abs_diff_opifex_numpy']:.1e}",
        ]
        for r in rows
    ]
    return render_table(headers, body)


def targets(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    out = []
    for r in rows:
        out.append(
            {
                "geometry": r["geometry"],
                "speedup_pass": r["speedup_vs_numpy"] >= TARGET_SPEEDUP,
                "compile_pass": r["compile"]["total_s"] < TARGET_COMPILE_S,
                "agree_pass": r["agree"],
            }
        )
    return out


def targets_text(rows: list[dict[str, Any]], marks: list[dict[str, Any]]) -> str:
    def word(ok: bool) -> str:
        return "PASS" if ok else "FAIL"

    lines = []
    for r, t in zip(rows, marks, strict=True):
        lines.append(
            f"- {r['geometry']}: speed-up {r['speedup_vs_numpy']:.1f}x >= {TARGET_SPEEDUP:g}x "
            f"{word(t['speedup_pass'])}; compile {r['compile']['total_s']:.3f} s < "
            f"{TARGET_COMPILE_S:g} s {word(t['compile_pass'])}; agreement "
            f"{r['max_abs_diff_opifex_numpy']:.1e} (fused {r['max_abs_diff_fused_numpy']:.1e}) "
            f"< {AGREE_TOL:g} {word(t['agree_pass'])}"
        )
    return "\n".join(lines)


def sampling_table(rows: list[dict[str, Any]]) -> str:
    headers = [
        "sampler",
        "geometry",
        "n",
        "opifex Mpts/s",
        "opifex ms",
        "numpy Mpts/s",
        "opifex / numpy",
        "compile s",
        "check",
    ]
    body = []
    for r in rows:
        ((check_name, check_val),) = r["check"].items()
        body.append(
            [
                r["sampler"],
                r["geometry"],
                f"{r['n_points']:,}",
                f"{r['points_per_s'] / 1e6:.2f}",
                f"{1e3 * r['opifex']['best_s']:.2f}",
                f"{r['numpy_points_per_s'] / 1e6:.2f}" if "numpy" in r else "-",
                f"{r['ratio_vs_numpy']:.2f}" if "numpy" in r else "-",
                f"{r['compile']['total_s']:.3f}",
                f"{check_name}={check_val:.1e}",
            ]
        )
    return render_table(headers, body)


def markdown_report(
    info: dict[str, Any], dist: list[dict[str, Any]], marks: list[dict[str, Any]], samp: list
) -> str:
    machine = ", ".join(
        [
            info["platform"],
            f"{info['cpu_count']} CPUs",
            f"Python {info['python']}",
            f"jax {info['jax']} / jaxlib {info['jaxlib']}",
            f"NumPy {info['numpy']}",
            f"devices {', '.join(info['jax_devices'])}",
            f"1-min load average {info['load_avg_1m']}",
        ]
    )
    return "\n".join(
        [
            "## Shapes: signed distance and sampling (`bench_shapes.py`)",
            "",
            f"Machine: {machine}.  float32 throughout.",
            "",
            f"### Signed distance, {N_POINTS:,} points uniform in "
            f"[-{BOX_HALF_WIDTH}, {BOX_HALF_WIDTH}]^2",
            "",
            f"Best of {DIST_REPS} (opifex, fused jnp; taken in turns) and {NUMPY_REPS} (NumPy) "
            "calls after compilation.  `opifex ms` is the public `geometry.distance(points)` call; "
            "`opifex exe ms` the same computation through an AOT-compiled executable (no "
            "Python dispatch).  Speed-up = numpy / opifex; ratio vs fused = opifex / fused "
            "(fused = hand-written per-coordinate jnp under one `jax.jit`).  Compile s = "
            "trace + lower + XLA compile of a fresh `jax.jit(lambda g, p: g.distance(p))`.",
            "",
            distance_table(dist),
            "",
            "Targets (informational):",
            "",
            targets_text(dist, marks),
            "",
            f"### Sampling throughput, n = {SAMPLE_N:,}",
            "",
            f"Best of {SAMPLE_REPS} calls after compilation, a fresh key per call.  The NumPy "
            "peer draws a uniform angle and returns points only (opifex also returns normals "
            "and weights internally).  `check` is max |sdf| of boundary samples or max sdf of "
            "interior samples.",
            "",
            sampling_table(samp),
            "",
        ]
    )


def main() -> int:
    t_start = time.perf_counter()
    info = machine_info()
    print(f"bench_shapes: jax {info['jax']} on {info['jax_devices']}, {info['cpu_count']} CPUs")
    assert not info["x64"], "this benchmark is float32; do not enable jax_enable_x64"

    rng = np.random.default_rng(0)
    pts_np = rng.uniform(-BOX_HALF_WIDTH, BOX_HALF_WIDTH, (N_POINTS, 2)).astype(np.float32)
    pts = jax.device_put(pts_np).block_until_ready()

    dist = []
    for case in distance_cases():
        print(f"  distance: {case.name} ...", flush=True)
        dist.append(bench_distance(case, pts, pts_np))

    circle = Circle(jnp.zeros(2), 2.0)
    annulus = slotted_annulus()
    np_peer = numpy_circle_boundary(np.random.default_rng(1), 2.0)
    key = jax.random.PRNGKey(0)
    plan = [
        ("circle", "boundary", circle, np_peer),
        ("slotted annulus", "boundary", annulus, None),
        ("circle", "interior", circle, None),
        ("slotted annulus", "interior", annulus, None),
    ]
    samp = []
    for i, (name, kind, g, peer) in enumerate(plan):
        print(f"  sample_{kind}: {name} ...", flush=True)
        samp.append(bench_sampler(name, kind, g, jax.random.fold_in(key, i), peer))

    marks = targets(dist)
    elapsed = time.perf_counter() - t_start
    results = {
        "benchmark": "shapes",
        "machine": info,
        "config": {
            "n_points": N_POINTS,
            "domain": [-BOX_HALF_WIDTH, BOX_HALF_WIDTH],
            "dtype": "float32",
            "dist_reps": DIST_REPS,
            "numpy_reps": NUMPY_REPS,
            "sample_n": SAMPLE_N,
            "sample_reps": SAMPLE_REPS,
            "targets": {"speedup_vs_numpy": TARGET_SPEEDUP, "compile_s": TARGET_COMPILE_S},
        },
        "distance": dist,
        "targets": marks,
        "sampling": samp,
        "elapsed_s": elapsed,
    }
    atomic_write_text(RESULTS_DIR / "shapes.json", json.dumps(results, indent=2) + "\n")
    report = markdown_report(info, dist, marks, samp)
    atomic_write_text(RESULTS_DIR / "shapes.md", report)

    print()
    print(report)
    print(f"wrote {RESULTS_DIR / 'shapes.json'} and {RESULTS_DIR / 'shapes.md'}")
    print(f"total {elapsed:.1f} s")
    return 0 if all(m["agree_pass"] for m in marks) else 1


if __name__ == "__main__":
    sys.exit(main())
