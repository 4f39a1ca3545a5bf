"""Robust and CSG fitting benchmarks, float64, in one run.

(b) Sphere with 20 % uniform outliers, 10^5 points: `fitting.ransac_primitives` (preemptive
    RANSAC + LO refit + Cauchy-loss Levenberg-Marquardt via `fit_shape`) against pyransac3d's
    `Sphere.fit` (when installed; it is not a dependency), centre error and time for both,
    opifex compile time apart.
(c) A 5-primitive 2D CSG tree (rectangle minus two circles, union a posed rectangle and a
    circle) fitted by `fit_shape` to 10^5 boundary samples of the true tree with noise
    1e-4 x the bounding-box diagonal, from a perturbed guess: mean |distance| / diagonal and
    the solve time after compile.

Run: python benchmarks/bench_fit_robust.py [--points 100000]
"""

from __future__ import annotations

import argparse
import json
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from _common import RESULTS_DIR, atomic_write_text, machine_info  # noqa: E402

import fitting  # noqa: E402
from fitting._ransac import ransac_primitives  # noqa: E402
from opifex.geometry import Circle, Rectangle, Sphere, difference, posed, union  # noqa: E402


def sphere_cloud(n: int):
    truth = Sphere(center=jnp.array([0.3, -0.2, 0.1]), radius=1.0)
    n_in = int(0.8 * n)
    q = truth.sample_boundary(n_in, jax.random.PRNGKey(1))
    q = q + 1e-3 * jax.random.normal(jax.random.PRNGKey(2), q.shape)
    out = jax.random.uniform(jax.random.PRNGKey(3), (n - n_in, 3), minval=-1.5, maxval=1.5)
    return truth, jnp.concatenate([q, out])


def bench_sphere(n: int) -> dict:
    truth, cloud = sphere_cloud(n)
    x = np.asarray(cloud)
    c_true = np.asarray(truth.center)
    t0 = time.perf_counter()
    ransac_primitives(cloud, jax.random.PRNGKey(0), kinds=("sphere",), threshold=5e-3)
    first = time.perf_counter() - t0
    times, errs = [], []
    for seed in range(5):
        t0 = time.perf_counter()
        res = ransac_primitives(cloud, jax.random.PRNGKey(seed), kinds=("sphere",), threshold=5e-3)
        jax.block_until_ready(res.geometries[0].center)
        times.append(time.perf_counter() - t0)
        errs.append(float(np.linalg.norm(np.asarray(res.geometries[0].center) - c_true)))
    row = {
        "n_points": n,
        "opifex_first_call_s": first,
        "opifex_s": min(times),
        "opifex_center_error": max(errs),
        "opifex_radius": float(res.geometries[0].radius),
    }
    try:
        import pyransac3d
    except ImportError:
        row["pyransac3d"] = "not installed"
        return row
    ptimes, perrs = [], []
    for seed in range(2):
        np.random.seed(seed)  # noqa: NPY002 (pyransac3d draws from the global generator)
        t0 = time.perf_counter()
        out = pyransac3d.Sphere().fit(x, thresh=5e-3, maxIteration=1000)
        ptimes.append(time.perf_counter() - t0)
        perrs.append(float(np.linalg.norm(np.asarray(out.center) - c_true)))
    row.update(
        {
            "pyransac3d_version": getattr(pyransac3d, "__version__", "?"),
            "pyransac3d_s": min(ptimes),
            "pyransac3d_center_error": max(perrs),
            "time_ratio": min(times) / min(ptimes),
            "error_ratio": max(errs) / max(perrs),
        }
    )
    return row


def csg_tree(p):
    """Rectangle minus two circles, union a posed rectangle and a circle (5 primitives)."""
    plate = difference(
        Rectangle(center=p["rc"], width=p["rw"], height=p["rh"]),
        Circle(center=p["h1"], radius=p["r1"]),
        Circle(center=p["h2"], radius=p["r2"]),
    )
    arm = posed(Rectangle(center=jnp.zeros(2), width=p["aw"], height=p["ah"]), p["aa"], p["at"])
    return union(plate, arm, Circle(center=p["bc"], radius=p["br"]))


TRUE = {
    "rc": jnp.array([0.0, 0.0]),
    "rw": 4.0,
    "rh": 2.0,
    "h1": jnp.array([-1.0, 0.1]),
    "r1": 0.5,
    "h2": jnp.array([0.9, -0.2]),
    "r2": 0.4,
    "aw": 3.0,
    "ah": 0.6,
    "aa": 0.5,
    "at": jnp.array([2.2, 1.3]),
    "bc": jnp.array([-2.0, -1.0]),
    "br": 0.7,
}


def bench_csg(n: int) -> dict:
    truth = csg_tree(TRUE)
    b = np.asarray(truth.bounds)
    diag = float(np.linalg.norm(b[:, 1] - b[:, 0]))
    pts = truth.sample_boundary(n, jax.random.PRNGKey(0))
    pts = pts + 1e-4 * diag * jax.random.normal(jax.random.PRNGKey(1), pts.shape)
    rng = np.random.default_rng(0)
    guess_p = {
        k: jnp.asarray(v) + 0.01 * diag * rng.standard_normal(np.shape(v))
        if k != "aa"
        else jnp.asarray(v) + 0.05
        for k, v in TRUE.items()
    }
    guess_p["rc"] = TRUE["rc"]  # the plate's centre is fitted; keep it from overlapping the pose
    guess = csg_tree(guess_p)
    first = fitting.fit_shape(guess, pts, chamfer=False, max_steps=100)
    again = [fitting.fit_shape(guess, pts, chamfer=False, max_steps=100) for _ in range(3)]
    d0 = np.abs(np.asarray(guess.distance(pts)))
    return {
        "n_points": n,
        "diagonal": diag,
        "noise": 1e-4 * diag,
        "guess_mean_abs_over_diag": float(d0.mean() / diag),
        "mean_abs_over_diag": first.mean_abs_distance / diag,
        "max_abs_over_diag": first.max_abs_distance / diag,
        "success": first.success,
        "steps": first.steps,
        "compile_s": first.compile_time,
        "solve_s": min(r.solve_time for r in again),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=100_000)
    args = parser.parse_args()
    sphere = bench_sphere(args.points)
    csg = bench_csg(args.points)
    lines = [
        "## (b) Sphere, 20 % outliers (float64)",
        "",
        "| N | opifex s | opifex centre err | pyransac3d s | pyransac3d centre err | "
        "time ratio | opifex first call s |",
        "|---|---|---|---|---|---|---|",
        f"| {sphere['n_points']} | {sphere['opifex_s']:.3f} | "
        f"{sphere['opifex_center_error']:.1e} | {sphere.get('pyransac3d_s', float('nan')):.3f} | "
        f"{sphere.get('pyransac3d_center_error', float('nan')):.1e} | "
        f"{sphere.get('time_ratio', float('nan')):.3f} | {sphere['opifex_first_call_s']:.2f} |",
        "",
        "opifex: ransac_primitives (512 hypotheses scored on 4096 points, LO refit, Cauchy LM "
        "refinement on all points), whole call after compile, best of 5 keys (error: worst). "
        "pyransac3d: Sphere.fit(thresh=5e-3, maxIteration=1000), best of 2.",
        "",
        "## (c) 5-primitive CSG fit (float64)",
        "",
        "| N | mean abs dist / diag | max / diag | guess mean / diag | steps | compile s | "
        "solve s |",
        "|---|---|---|---|---|---|---|",
        f"| {csg['n_points']} | {csg['mean_abs_over_diag']:.1e} | "
        f"{csg['max_abs_over_diag']:.1e} | {csg['guess_mean_abs_over_diag']:.1e} | "
        f"{csg['steps']} | {csg['compile_s']:.2f} | {csg['solve_s']:.3f} |",
        "",
        "Targets: (b) better centre error at < 5 % of pyransac3d's time; (c) mean |distance| "
        "< 1e-3 x diagonal in < 1 s after compile.",
        "",
    ]
    print("\n".join(lines))
    atomic_write_text(
        RESULTS_DIR / "fit_robust.json",
        json.dumps({"machine": machine_info(), "sphere": sphere, "csg": csg}, indent=2),
    )
    atomic_write_text(RESULTS_DIR / "fit_robust.md", "\n".join(lines))


if __name__ == "__main__":
    main()
