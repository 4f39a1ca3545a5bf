"""Inverse design through a trained operator: the hole radius that makes its prediction hit a
target, checked against a brute-force scan of the radius with the same operator.

Domain: a square plate [-1, 1]^2 with a round hole of radius r centred at (0.3, 0.2).
Operator: a `GraphNeuralOperator` trained by `fitting.train_operator` on
`fitting.mesh_field_dataset` pairs (f, u) with -Laplacian(u) = f in the plate and u = 0 on
its boundary (the finite-difference problem on the plate's grid nodes, solved exactly); its
node features are [f, SDF of the plate], so its prediction depends on the hole through the
signed distance.
Quantity: for one held-out forcing f, the mean of the predicted field over the plate,

    q(r) = sum_i w_i(r) u_i(r) / sum_i w_i(r),  w_i = sigmoid(-SDF_r(x_i) / h),

with h the grid spacing: a smoothed indicator of the plate (the smoothed Heaviside of
level-set methods, Osher & Fedkiw, Level Set Methods and Dynamic Implicit Surfaces (2003)),
so q is differentiable in r and nodes inside the hole drop out as it grows.
Design: `fitting.design` solves q(r) = q* for r in (0.15, 0.65) (a `Bounded`
reparameterisation; Levenberg-Marquardt on the one residual) from the training radius 0.4.
The target q* is what the operator predicts for r = 0.3, so the answer is known in advance;
a scan of q over the bounds (200 radii, refined twice around each crossing) shows whether it
is the only radius that hits q* and where the crossing lies.  Beside it, the exact q(r):
the Dirichlet problem with the same forcing solved on each plate's own grid (a coarser scan;
a staircase, since the grid nodes in the plate change by whole nodes).  The gap between the
two curves is the operator's error (it was trained on the r = 0.4 plate only, so away from
0.4 it extrapolates), not the design's: the check of the design is against the same
operator's scan, and holds however good the operator is.  The operator's held-out error is
printed next to the pointwise baseline u = alpha f.

Writes OUT/results.json and OUT/design.svg (q(r) of the operator and of the exact field, the
target, the designed radius), atomically.

Run: python examples/inverse_design.py [--fast] [--out inverse_design_out]
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx

import fitting
from fitting.constraints import Bounded
from opifex.geometry import Circle, Rectangle, difference
from opifex.neural.operators.graph import GraphNeuralOperator

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))  # the examples' helpers
from _results import write_json
from _svg import line_chart

jax.config.update("jax_enable_x64", True)

SETTINGS = {
    "fast": {"resolution": 12, "samples": 64, "hidden": 8, "layers": 3, "epochs": 30, "batch": 8,
             "learning_rate": 1e-2, "exact_radii": 11},
    "full": {"resolution": 16, "samples": 96, "hidden": 16, "layers": 3, "epochs": 60, "batch": 16,
             "learning_rate": 3e-3, "exact_radii": 41},
}  # fmt: skip
TRAINED_RADIUS, KNOWN_RADIUS, BOUNDS = 0.4, 0.3, (0.15, 0.65)


def plate(radius) -> object:
    """The square plate minus the hole of the given radius."""
    square = Rectangle(center=jnp.zeros(2), width=2.0, height=2.0)
    return difference(square, Circle(center=jnp.array([0.3, 0.2]), radius=radius))


def train(s: dict, seed: int):
    """The field dataset on the r = 0.4 plate and a trained operator."""
    fields = fitting.mesh_field_dataset(
        s["samples"], seed, domain=plate(TRAINED_RADIUS), resolution=s["resolution"]
    )
    train_set, val = fields.split(0.2, seed + 1)
    operator = GraphNeuralOperator(
        2, s["hidden"], s["layers"], 3, nnx.Rngs(seed), out_dim=1, kernel_hidden=(s["hidden"],),
        param_dtype=jnp.float64,
    )  # fmt: skip
    result = fitting.train_operator(
        operator, train_set, loss="field", validation=val, epochs=s["epochs"],
        batch_size=s["batch"], learning_rate=s["learning_rate"], key=seed,
        progress=sys.stderr.isatty(),
    )  # fmt: skip
    return fields, val, result


def exact_problem(s: dict, key: int, radius: float):
    """One Dirichlet pair on plate(radius)'s own grid, forcing drawn from `key`."""
    return fitting.mesh_field_dataset(1, key, domain=plate(radius), resolution=s["resolution"])


def crossings(fn, target: float, lo: float, hi: float, n: int = 200, rounds: int = 3):
    """Every r in [lo, hi] where fn(r) - target changes sign, refined by rescanning.

    `fn` maps (n,) radii to (n,) values (one compiled shape for every round); each round
    rescans the bracket of a crossing with n points, so the bracket shrinks n - 1 times per
    round and the root is the linear interpolation in the last one.
    """
    grid = np.linspace(lo, hi, n)
    values = np.asarray(fn(jnp.asarray(grid))) - target
    roots = []
    for k in np.nonzero(np.sign(values[:-1]) != np.sign(values[1:]))[0]:
        a, b = grid[k], grid[k + 1]
        for _ in range(rounds - 1):
            g = np.linspace(a, b, n)
            v = np.asarray(fn(jnp.asarray(g))) - target
            j = int(np.nonzero(np.sign(v[:-1]) != np.sign(v[1:]))[0][0])
            a, b, va, vb = g[j], g[j + 1], v[j], v[j + 1]
        roots.append(float(a - va * (b - a) / (vb - va)))
    return grid, values + target, roots


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fast", action="store_true", help="coarse mesh, short training")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("inverse_design_out"))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    s = SETTINGS["fast" if args.fast else "full"]
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()

    fields, val, result = train(s, args.seed)
    rel = result.history["val_relative_l2"][result.best_epoch]
    # the pointwise baseline u = alpha f (alpha fitted to all pairs): what an operator must beat
    f_all, u_all = np.asarray(fields.inputs[..., 0]), np.asarray(fields.targets[..., 0])
    alpha = float(np.sum(f_all * u_all) / np.sum(f_all * f_all))
    f_val, u_val = np.asarray(val.inputs[..., 0]), np.asarray(val.targets[..., 0])
    baseline = np.linalg.norm(u_val - alpha * f_val, axis=1) / np.linalg.norm(u_val, axis=1)
    print(
        f"operator: {fields.coords.shape[0]} nodes, {len(fields)} samples, "
        f"{result.epochs_run} epochs, held-out relative L2 error {rel:.3f} (the pointwise "
        f"u = {alpha:.3f} f: {baseline.mean():.3f}; compile {result.compile_time:.1f} s, "
        f"train {result.train_time:.1f} s)"
    )
    graphdef, state = nnx.split(result.model)
    # one forcing the operator never saw (its own key); the same key gives the same forcing
    # function on every plate, so each plate's exact solution answers the same question
    star_key = args.seed + 1000
    f_star = exact_problem(s, star_key, TRAINED_RADIUS).inputs[0, :, 0]
    h = 2.0 / (s["resolution"] - 1)

    def plate_mean(u, g, coords=fields.coords):
        sdf = g.distance(coords)
        w = jax.nn.sigmoid(-sdf / h)
        return jnp.sum(w * u) / jnp.sum(w)

    def predicted_mean(g):
        nodes = jnp.stack([f_star, g.distance(fields.coords)], axis=1)[None]
        u = nnx.merge(graphdef, state)(nodes, fields.edges[None], fields.edge_features[None])
        return plate_mean(u[0, :, 0], g)

    target = float(predicted_mean(plate(KNOWN_RADIUS)))

    def residual(g):
        return jnp.atleast_1d(predicted_mean(g) - target)

    start = plate(TRAINED_RADIUS)
    only_radius = eqx.tree_at(lambda g: g.b.radius, jax.tree.map(lambda _: False, start), True)
    bounds = Bounded(lambda g: g.b.radius, *BOUNDS)
    res = fitting.design(start, residual, params=only_radius, constraints=[bounds])
    r_design = float(res.geometry.b.radius)
    print(
        f"design: {res.message} in {res.steps} steps, radius {TRAINED_RADIUS} -> "
        f"{r_design:.8f} (target q* = {target:.6f}, residual {(2 * abs(res.value)) ** 0.5:.1e}; "
        f"compile {res.compile_time:.1f} s, solve {res.solve_time * 1e3:.0f} ms)"
    )

    scan_model = jax.jit(jax.vmap(lambda r: predicted_mean(plate(r))))
    grid, q_model, roots = crossings(scan_model, target, *BOUNDS)

    def exact_mean(r):  # the exact q(r): the Dirichlet problem solved on plate(r)'s own grid
        exact = exact_problem(s, star_key, r)
        return float(plate_mean(exact.targets[0, :, 0], plate(r), exact.coords))

    exact_grid = np.linspace(*BOUNDS, s["exact_radii"])
    q_exact = np.array([exact_mean(r) for r in exact_grid])
    nearest = min(roots, key=lambda r: abs(r - r_design)) if roots else float("nan")
    print(
        f"scan: q(r) = q* at r = {', '.join(f'{r:.8f}' for r in roots) or 'nowhere'} in "
        f"{BOUNDS}; designed - scanned {r_design - nearest:+.1e}, designed - known "
        f"{r_design - KNOWN_RADIUS:+.1e}"
    )
    exact_at_known = exact_mean(KNOWN_RADIUS)
    print(
        f"exact field at r = {KNOWN_RADIUS}: q = {exact_at_known:.6f} (operator {target:.6f}, "
        f"the operator's error {target - exact_at_known:+.2e})"
    )
    line_chart(
        args.out / "design.svg",
        {"operator": (grid, q_model), "exact field": (exact_grid, q_exact)},
        x_label="hole radius r",
        y_label="mean field over the plate",
        title="Designing the hole radius so the predicted mean hits q*",
        vlines={"designed": r_design},
        hlines={"q*": target},
    )
    payload = {
        "settings": s,
        "seed": args.seed,
        "validation_relative_l2": rel,
        "pointwise_baseline_relative_l2": float(baseline.mean()),
        "target": target,
        "known_radius": KNOWN_RADIUS,
        "designed_radius": r_design,
        "design_success": bool(res.success),
        "design_steps": int(res.steps),
        "design_residual": (2 * abs(float(res.value))) ** 0.5,
        "scan_roots": roots,
        "exact_mean_at_known_radius": exact_at_known,
        "scan": {"radius": grid.tolist(), "operator": q_model.tolist()},
        "exact_scan": {"radius": exact_grid.tolist(), "exact": q_exact.tolist()},
        "compile_s": {"train": result.compile_time, "design": res.compile_time},
        "total_s": time.perf_counter() - t0,
    }
    write_json(args.out / "results.json", payload)
    print(f"wrote {args.out / 'results.json'} and {args.out / 'design.svg'}")
    return payload


if __name__ == "__main__":
    main()
