"""Which solver to pass: every backend of `fit_shape`, the robust losses, and `relax`'s
solvers on the same problems, in one run (the numbers behind docs/solvers.md).

- (a) `fit_shape` solvers on two float64 problems: a circle from 10^4 noisy boundary points
  (well conditioned) and an annulus (difference of two circles) from 5000 points started
  0.1 off-centre with both radii 25 % off.  Steps, compile time, best-of-15 solve time
  (the solvers taking turns), and the largest parameter difference from the
  Levenberg-Marquardt solution.
- (b) robust losses: the circle with 20 % uniform outliers, each loss at scale 0.01; the
  centre and radius errors against the truth.
- (c) `relax` solvers on LJ38 from the global minimum + 0.1 sigma noise (one seed, fmax
  1e-3; whole `relax` calls, best of 5 taken in turns): fitting.LBFGS, fitting.FIRE and
  optimistix BFGS / LBFGS, with jaxopt's ProjectedGradient (no constraints: a plain
  gradient method) when jaxopt is installed.

Run: python benchmarks/bench_solvers.py
"""

from __future__ import annotations

import json
import warnings

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import optax  # noqa: E402
import optimistix as optx  # noqa: E402
from _common import RESULTS_DIR, atomic_write_text, machine_info, time_interleaved  # noqa: E402

import fitting  # noqa: E402
from fitting.energies import LJ_GLOBAL_MINIMA, LennardJones, lj_cluster  # noqa: E402
from opifex.geometry import Circle, MolecularGeometry, difference  # noqa: E402

REPS = 15  # interleaved rounds (see _interleaved_min)


def _jaxopt():
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            import jaxopt
    except ImportError:
        return None
    return jaxopt


def _fit_solvers() -> dict:
    solvers = {
        "optimistix LevenbergMarquardt (default)": None,
        "optimistix GaussNewton": optx.GaussNewton(rtol=1e-8, atol=1e-8),
        "optimistix Dogleg": optx.Dogleg(rtol=1e-8, atol=1e-8),
        "optimistix BFGS": optx.BFGS(rtol=1e-8, atol=1e-8),
        "optax adam(1e-2), 2000 steps": optax.adam(1e-2),
    }
    jaxopt = _jaxopt()
    if jaxopt is not None:
        solvers["jaxopt LevenbergMarquardt"] = jaxopt.LevenbergMarquardt(
            residual_fun=None, tol=1e-8
        )
    return solvers


def _params(g) -> np.ndarray:
    return np.concatenate([np.ravel(np.asarray(x)) for x in jax.tree_util.tree_leaves(g)])


def _problems() -> dict:
    key = jax.random.PRNGKey(0)
    circle = Circle(center=jnp.array([0.3, -0.2]), radius=1.2)
    pts = circle.sample_boundary(10_000, key)
    pts = pts + 1e-3 * jax.random.normal(jax.random.PRNGKey(1), pts.shape)
    ring = difference(
        Circle(center=jnp.zeros(2), radius=2.0), Circle(center=jnp.zeros(2), radius=0.8)
    )
    ring_pts = ring.sample_boundary(5000, jax.random.PRNGKey(2))
    ring_pts = ring_pts + 1e-3 * jax.random.normal(jax.random.PRNGKey(3), ring_pts.shape)
    ring_guess = difference(
        Circle(center=jnp.array([0.1, 0.0]), radius=1.5),
        Circle(center=jnp.array([0.0, 0.1]), radius=1.0),
    )
    return {
        "circle, 10^4 points": (Circle(center=jnp.zeros(2), radius=1.0), pts),
        "annulus, 5000 points": (ring_guess, ring_pts),
    }


def _interleaved_min(runs: dict, reps: int) -> dict:
    """Best `solve_time` of each zero-argument fit, the fits taking turns call by call.

    The machine is shared: a burst of load lasting a few hundred ms would otherwise land on
    every repeat of one solver and none of the next (seen: a 10x swing between two runs).
    """
    best = {name: float("inf") for name in runs}
    for _ in range(reps):
        for name, run in runs.items():
            best[name] = min(best[name], run().solve_time)
    return best


def _solver_rows() -> list[dict]:
    rows = []
    for problem, (guess, pts) in _problems().items():
        runs, firsts = {}, {}
        for name, solver in _fit_solvers().items():
            steps = 2000 if "optax" in name else 200

            def run(solver=solver, steps=steps, guess=guess, pts=pts):
                return fitting.fit_shape(guess, pts, solver=solver, max_steps=steps, chamfer=False)

            runs[name], firsts[name] = run, run()
        best = _interleaved_min(runs, REPS)
        reference = _params(next(iter(firsts.values())).geometry)
        for name, first in firsts.items():
            rows.append(
                {
                    "problem": problem,
                    "solver": name,
                    "success": bool(first.success),
                    "steps": int(first.steps),
                    "compile_s": first.compile_time,
                    "solve_s": best[name],
                    "mean_abs_distance": float(first.mean_abs_distance),
                    "max_param_diff_vs_lm": float(
                        np.max(np.abs(_params(first.geometry) - reference))
                    ),
                }
            )
            print(rows[-1], flush=True)
    return rows


def _loss_rows() -> list[dict]:
    truth = Circle(center=jnp.array([0.3, -0.2]), radius=1.2)
    pts = truth.sample_boundary(4000, jax.random.PRNGKey(0))
    pts = pts + 1e-3 * jax.random.normal(jax.random.PRNGKey(1), pts.shape)
    outliers = jax.random.uniform(jax.random.PRNGKey(7), (1000, 2), minval=-2.0, maxval=2.0)
    dirty = jnp.concatenate([pts, outliers])
    guess = Circle(center=jnp.zeros(2), radius=1.0)
    losses = ("linear", "huber", "soft_l1", "cauchy", "arctan")
    runs = {
        loss: (
            lambda loss=loss: fitting.fit_shape(
                guess, dirty, loss=loss, loss_scale=0.01, chamfer=False
            )
        )
        for loss in losses
    }
    firsts = {loss: run() for loss, run in runs.items()}
    best = _interleaved_min(runs, REPS)
    rows = []
    for loss, first in firsts.items():
        g = first.geometry
        rows.append(
            {
                "loss": loss,
                "success": bool(first.success),
                "steps": int(first.steps),
                "solve_s": best[loss],
                "center_error": float(jnp.linalg.norm(g.center - truth.center)),
                "radius_error": float(jnp.abs(g.radius - truth.radius)),
            }
        )
        print(rows[-1], flush=True)
    return rows


def _relax_rows() -> list[dict]:
    energy = LennardJones()
    e_star = LJ_GLOBAL_MINIMA[38]
    ref = fitting.relax(
        MolecularGeometry(["Ar"] * 38, jnp.asarray(lj_cluster(38))), energy, fmax=1e-6
    )
    x_star = np.asarray(ref.molecule.positions)
    x0 = x_star + 0.1 * np.random.default_rng(0).standard_normal(x_star.shape)
    mol = MolecularGeometry(["Ar"] * 38, jnp.asarray(x0))
    solvers = {
        "fitting.LBFGS (default)": fitting.LBFGS(),
        "fitting.FIRE": fitting.FIRE(),
        "optimistix BFGS": optx.BFGS(rtol=1e-10, atol=1e-10),
        "optimistix LBFGS": optx.LBFGS(rtol=1e-10, atol=1e-10),
    }
    jaxopt = _jaxopt()
    if jaxopt is not None:
        solvers["jaxopt ProjectedGradient"] = jaxopt.ProjectedGradient(
            fun=lambda x: 0.0, projection=lambda x, hp=None: x, tol=1e-10
        )
    runs = {
        name: (
            lambda solver=solver: fitting.relax(
                mol, energy, solver=solver, fmax=1e-3, max_steps=5000
            )
        )
        for name, solver in solvers.items()
    }
    firsts = {name: run() for name, run in runs.items()}
    times = time_interleaved(runs, 5)
    rows = []
    for name, first in firsts.items():
        rows.append(
            {
                "solver": name,
                "success": bool(first.success),
                "at_global_minimum": bool(abs(float(first.energy) - e_star) < 1e-6),
                "steps": int(first.steps),
                "compile_s": first.compile_time,
                "time_s": times[name]["best_s"],
                "fmax_reached": float(first.fmax),
            }
        )
        print(rows[-1], flush=True)
    return rows


def main() -> None:
    solver_rows = _solver_rows()
    loss_rows = _loss_rows()
    relax_rows = _relax_rows()
    lines = [
        "## Choosing a solver (`bench_solvers.py`, float64)",
        "",
        "### (a) `fit_shape` backends",
        "",
        "Best of 15 solves after compile, the solvers taking turns; Chamfer metric off.  "
        "Difference = largest absolute parameter difference from the Levenberg-Marquardt "
        "fit of the same problem.",
        "",
        "| problem | solver | success | steps | compile s | solve ms | mean abs SDF "
        "| difference from LM |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in solver_rows:
        lines.append(
            f"| {r['problem']} | {r['solver']} | {'yes' if r['success'] else 'no'} "
            f"| {r['steps']} | {r['compile_s']:.2f} | {r['solve_s'] * 1e3:.2f} "
            f"| {r['mean_abs_distance']:.2e} | {r['max_param_diff_vs_lm']:.1e} |"
        )
    lines += [
        "",
        "### (b) Robust losses: circle, 4000 points + 1000 uniform outliers (20 %), scale 0.01",
        "",
        "| loss | success | steps | solve ms | centre error | radius error |",
        "|---|---|---|---|---|---|",
    ]
    for r in loss_rows:
        lines.append(
            f"| {r['loss']} | {'yes' if r['success'] else 'no'} | {r['steps']} "
            f"| {r['solve_s'] * 1e3:.2f} | {r['center_error']:.1e} | {r['radius_error']:.1e} |"
        )
    lines += [
        "",
        "### (c) `relax` solvers: LJ38 from the global minimum + 0.1 sigma noise, fmax 1e-3",
        "",
        "| solver | success | at global minimum | steps | compile s | time ms | final fmax |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in relax_rows:
        lines.append(
            f"| {r['solver']} | {'yes' if r['success'] else 'no'} "
            f"| {'yes' if r['at_global_minimum'] else 'no'} | {r['steps']} "
            f"| {r['compile_s']:.2f} | {r['time_s'] * 1e3:.2f} | {r['fmax_reached']:.1e} |"
        )
    info = machine_info()
    lines += [
        "",
        f"Machine: {info['platform']}, {info['cpu_count']} CPUs, load {info['load_avg_1m']}.",
        "",
    ]
    print("\n".join(lines))
    payload = {"machine": info, "fit": solver_rows, "losses": loss_rows, "relax": relax_rows}
    atomic_write_text(RESULTS_DIR / "solvers.json", json.dumps(payload, indent=2))
    atomic_write_text(RESULTS_DIR / "solvers.md", "\n".join(lines))


if __name__ == "__main__":
    main()
