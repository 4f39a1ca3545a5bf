"""The built-in demonstration (`opifex-fit demo`): every number printed beside its truth.

On generated data only (no download):

1. exact geometry: distances, CSG boundary shares and lengths, molecules, a periodic
   neighbour count, each against a closed form or brute force;
2. a CSG fit: the slotted annulus (disk minus hole minus slot) recovered by `fit_shape` from
   noisy samples of its boundary, fitted against true parameters;
3. a constrained relaxation: a perturbed 13-atom Lennard-Jones cluster relaxed with
   `KeepInside(Sphere)`, once in a sphere too large to touch (it reaches the tabulated global
   minimum -44.326801, Wales & Doye, J. Phys. Chem. A 101, 5111 (1997)) and once in a sphere
   of radius 1 sigma that squeezes it (it ends as the regular icosahedron with its twelve
   outer atoms on the sphere, whose energy is a closed sum over pairs);
4. a learned potential: a graph neural operator (`GNOEnergy`) trained by `train_operator` on
   Lennard-Jones 5-atom clusters (`lj_cluster_dataset`), its held-out force RMSE against the
   trivial F = 0 predictor (whose RMSE is the RMS force).

The report goes to stdout, progress lines to stderr; `results.json` and the plots (PNG with
matplotlib, SVG without) go to the output folder, each written atomically.
"""

from __future__ import annotations

import itertools
import math
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from opifex.geometry import (
    Circle,
    MolecularGeometry,
    PeriodicCell,
    Rectangle,
    Sphere,
    create_computational_domain_with_molecular_exclusion,
    difference,
    radius_graph,
)

from ._cli_io import CliError, progress, write_json
from ._cli_plot import lines, loss_curves, scatter

SETTINGS = {
    "fast": {
        "points": 4000,
        "fit_points": 2000,
        "timing_points": 100_000,
        "configs": 128,
        "hidden": 8,
        "epochs": 60,
        "batch": 16,
    },
    "full": {
        "points": 100_000,
        "fit_points": 10_000,
        "timing_points": 1_000_000,
        "configs": 512,
        "hidden": 16,
        "epochs": 100,
        "batch": 32,
    },
}
LJ13_MINIMUM = -44.326801  # epsilon (Wales & Doye 1997)
SQUEEZE_RADIUS = 1.0  # sigma: below the free cluster's outer radius (about 1.09 sigma)


def _row(label: str, ours: float, truth: float) -> str:
    return f"  {label:<46s} {ours:>12.6f} {truth:>12.6f} {abs(ours - truth):>10.2e}"


class _Table:
    """Rows of (label, value, truth), printed as they come and kept for results.json."""

    def __init__(self):
        self.rows: list[dict] = []

    def add(self, section: str, label: str, value: float, truth: float) -> None:
        value, truth = float(value), float(truth)
        self.rows.append(
            {
                "section": section,
                "quantity": label,
                "value": value,
                "truth": truth,
                "error": abs(value - truth),
            }
        )
        print(_row(label, value, truth))


def _count_pairs(pos: np.ndarray, lattice: np.ndarray, cutoff: float, reach: int = 4) -> int:
    """Brute force over all images within `reach` cells: the truth for the radius graph."""
    shifts = np.array(list(itertools.product(range(-reach, reach + 1), repeat=3))) @ lattice
    d = pos[None, :, None, :] - pos[:, None, None, :] + shifts[None, None]
    r = np.linalg.norm(d, axis=-1)
    return int(np.sum(r < cutoff) - np.sum(r == 0))


def _lj_sum(x: np.ndarray) -> float:
    """Lennard-Jones energy (epsilon = sigma = 1) by an explicit sum over pairs."""
    i, j = np.triu_indices(len(x), 1)
    r = np.linalg.norm(x[i] - x[j], axis=1)
    return float(np.sum(4.0 * (r**-12 - r**-6)))


def _geometry_checks(table: _Table, n_points: int, key) -> dict:
    rect = Rectangle(center=jnp.array([0.0, 0.0]), width=2.0, height=1.5)
    outer = Circle(center=jnp.zeros(2), radius=2.0)
    hole = Circle(center=jnp.zeros(2), radius=0.8)
    slot = Rectangle(center=jnp.zeros(2), width=0.4, height=3.0)
    annulus = difference(outer, hole)
    slotted = difference(annulus, slot)
    s = "geometry"
    print("opifex demo: exact geometry checked against closed forms")
    print(f"  {'quantity':<46s} {'opifex':>12s} {'truth':>12s} {'|error|':>10s}")
    table.add(
        s,
        "rectangle 2 x 1.5: distance to (2, 2)",
        rect.distance(jnp.array([2.0, 2.0])),
        math.hypot(1.0, 1.25),
    )
    table.add(
        s,
        "annulus: distance at (0.3, 0) (inside hole)",
        annulus.distance(jnp.array([0.3, 0.0])),
        0.5,
    )
    q = annulus.boundary_quadrature(n_points, key)
    radii = np.linalg.norm(np.asarray(q.points), axis=1)
    table.add(s, "annulus: share of boundary points on the hole", np.mean(radii < 1.4), 2 / 7)
    table.add(
        s, "annulus: boundary length (quadrature weights)", q.weights.sum(), 2 * math.pi * 2.8
    )
    inner_normals = np.asarray(q.normals)[radii < 1.4]
    inner_points = np.asarray(q.points)[radii < 1.4]
    into_hole = np.mean(np.sum(inner_normals * inner_points, axis=1) < 0)
    table.add(s, "annulus: hole normals pointing into the hole", into_hole, 1.0)
    x = slotted.sample_interior(n_points, key)
    table.add(s, "slotted annulus: interior points inside", jnp.mean(slotted.contains(x)), 1.0)
    water = MolecularGeometry(
        ["O", "H", "H"],
        jnp.array([[0.0, 0.0, 0.1173], [0.0, 0.7572, -0.4692], [0.0, -0.7572, -0.4692]]),
    )
    table.add(s, "water: O-H distance", water.compute_distances()[0, 1], math.hypot(0.7572, 0.5865))
    domain = create_computational_domain_with_molecular_exclusion(
        water, jnp.array([10.0, 10.0, 10.0]), exclusion_radius=2.0, buffer_zone=1.0
    )
    # 3 from O along x: 1 from O's sphere, 1.15 from the H spheres, 2 from the x = 5 wall
    probe = water.positions[0] + jnp.array([3.0, 0.0, 0.0])
    table.add(s, "exclusion domain: distance 3 from O (inside)", domain.distance(probe), -1.0)
    cell = PeriodicCell(jnp.array([[4.0, 0.0, 0.0], [2.5, 4.0, 0.0], [1.0, 1.5, 3.5]]))
    atoms = jax.random.uniform(key, (12, 3)) @ cell.lattice_vectors
    graph = radius_graph(atoms, 5.0, cell=cell)  # cutoff beyond the skewed cell's widths
    brute = _count_pairs(np.asarray(atoms), np.asarray(cell.lattice_vectors), 5.0)
    table.add(s, "skewed cell, cutoff 5: pairs over all images", graph.n_edges, brute)
    return {"slotted": slotted}


def _fit(table: _Table, slotted, n_fit: int, key, out: Path, plots: bool) -> dict:
    from ._fit import fit_shape

    progress(f"fitting the slotted annulus to {n_fit} noisy boundary samples")
    k_pts, k_noise = jax.random.split(jax.random.fold_in(key, 1))
    noise = 1e-3
    data = slotted.sample_boundary(n_fit, k_pts)
    data = data + noise * jax.random.normal(k_noise, data.shape, data.dtype)
    guess = difference(
        difference(
            Circle(center=jnp.array([0.1, -0.1]), radius=1.7),
            Circle(center=jnp.array([-0.05, 0.05]), radius=1.0),
        ),
        Rectangle(center=jnp.array([0.05, 0.0]), width=0.6, height=2.6),
    )
    fit = fit_shape(guess, data)
    g = fit.geometry
    print(
        f"\nCSG fit: slotted annulus from {n_fit} boundary samples with noise {noise:g}, "
        f"{fit.steps} LM steps, {fit.message}; compile {fit.compile_time:.2f} s, "
        f"solve {fit.solve_time * 1e3:.1f} ms"
    )
    print(f"  {'parameter':<46s} {'fitted':>12s} {'truth':>12s} {'|error|':>10s}")
    s = "fit"
    fitted = {
        "fit: outer radius": (g.a.a.radius, 2.0),
        "fit: hole radius": (g.a.b.radius, 0.8),
        "fit: slot width": (g.b.width, 0.4),
        "fit: slot height": (g.b.height, 3.0),
        "fit: outer centre x": (g.a.a.center[0], 0.0),
        "fit: hole centre y": (g.a.b.center[1], 0.0),
    }
    for label, (value, truth) in fitted.items():
        table.add(s, label, value, truth)
    # E|n| for n ~ N(0, noise^2) is noise sqrt(2 / pi): the fit cannot beat the noise
    table.add(
        s, "fit: mean |distance| of the data", fit.mean_abs_distance, noise * math.sqrt(2 / math.pi)
    )
    result = {
        "n_points": n_fit,
        "noise": noise,
        "success": bool(fit.success),
        "message": fit.message,
        "steps": int(fit.steps),
        "mean_abs_distance": float(fit.mean_abs_distance),
        "compile_s": float(fit.compile_time),
        "solve_s": float(fit.solve_time),
        "parameters": {k: {"fitted": float(v), "truth": t} for k, (v, t) in fitted.items()},
    }
    if plots:
        b_key = jax.random.PRNGKey(7)
        result["plot"] = str(
            scatter(
                out / "fit_slotted_annulus",
                np.asarray(data),
                [
                    ("initial guess", np.asarray(guess.sample_boundary(3000, b_key))),
                    ("fit", np.asarray(g.sample_boundary(3000, b_key))),
                ],
                title="slotted annulus: data, guess and fit",
            )
        )
    return result


def _relax(table: _Table, seed: int, out: Path, plots: bool) -> dict:
    from ._relax import relax
    from ._relax_solvers import FIRE
    from .constraints import KeepInside
    from .energies import LennardJones, lj_cluster

    ico = np.asarray(lj_cluster(13), dtype=np.float64)
    ico = ico - ico.mean(axis=0)
    start = ico + 0.05 * np.random.default_rng(seed).standard_normal(ico.shape)
    molecule = MolecularGeometry(["Ar"] * 13, jnp.asarray(start))
    # the squeezed truth: the regular icosahedron with its 12 outer atoms at the radius
    radii = np.linalg.norm(ico, axis=1)
    squeezed = ico.copy()
    squeezed[radii > 0.5] *= (SQUEEZE_RADIUS / radii[radii > 0.5])[:, None]
    truths = {1.5: LJ13_MINIMUM, SQUEEZE_RADIUS: _lj_sum(squeezed)}
    solver, energy = FIRE(), LennardJones()  # one solver object: the second run is cached
    print(
        "\nrelaxation: LJ13 (epsilon = sigma = 1) from a 0.05 sigma perturbation, kept "
        "inside a sphere (KeepInside, FIRE, fmax 1e-6)"
    )
    print(f"  {'quantity':<46s} {'opifex':>12s} {'truth':>12s} {'|error|':>10s}")
    runs, series = {}, {}
    for radius, truth in truths.items():
        progress(f"relaxing LJ13 inside a sphere of radius {radius:g}")
        sphere = Sphere(center=jnp.zeros(3), radius=radius)
        res = relax(
            molecule,
            energy,
            constraints=[KeepInside(sphere)],
            solver=solver,
            fmax=1e-6,
            max_steps=3000,
            trajectory=True,
        )
        energies = np.asarray(res.trajectory.energies)
        x = np.asarray(res.positions)
        largest = float(np.linalg.norm(x, axis=1).max())
        violation = max(res.violations.values())
        name = "free" if truth == LJ13_MINIMUM else "squeezed"
        table.add("relax", f"LJ13 in sphere R={radius:g}: energy ({name})", res.energy, truth)
        if name == "squeezed":  # the twelve outer atoms sit on the wall
            table.add("relax", f"LJ13 in sphere R={radius:g}: largest atom radius", largest, radius)
        print(
            f"    largest atom radius {largest:.6f} <= {radius:g}; "
            f"start energy {energies[0]:.6f} -> {res.energy:.6f} in {res.steps} steps; "
            f"constraint violation {violation:.2e} <= {res.constraint_tol:.0e}: "
            f"{violation <= res.constraint_tol}; {res.message}"
        )
        runs[f"R={radius:g}"] = {
            "radius": radius,
            "truth": truth,
            "success": bool(res.success),
            "message": res.message,
            "steps": int(res.steps),
            "start_energy": float(energies[0]),
            "energy": float(res.energy),
            "largest_atom_radius": largest,
            "max_violation": float(violation),
            "constraint_tol": float(res.constraint_tol),
            "compile_s": float(res.compile_time),
            "solve_s": float(res.solve_time),
        }
        series[f"R = {radius:g} ({name})"] = (np.arange(len(energies)), energies)
    result = {"runs": runs}
    if plots:
        result["plot"] = str(
            lines(
                out / "relax_lj13_in_sphere",
                series,
                x_label="FIRE step",
                y_label="energy (epsilon)",
                title="LJ13 relaxed inside a sphere",
                hline=("global minimum", LJ13_MINIMUM),
            )
        )
    return result


def _train(s: dict, seed: int, out: Path, plots: bool) -> dict:
    import optax
    from flax import nnx

    from opifex.neural.operators.graph import GraphNeuralOperator

    from ._datasets import lj_cluster_dataset
    from ._train import train_operator

    progress(f"building {s['configs']} LJ5 clusters")
    data = lj_cluster_dataset(s["configs"], 5, seed)
    train_set, val = data.split(0.25, seed + 1)
    dtype = jnp.float64 if jax.config.jax_enable_x64 else jnp.float32
    operator = GraphNeuralOperator(
        1,
        s["hidden"],
        2,
        8,
        nnx.Rngs(seed),
        out_dim=1,
        kernel_hidden=(s["hidden"],),
        param_dtype=dtype,
    )
    steps = s["epochs"] * (len(train_set) // s["batch"])
    optimizer = optax.adam(optax.cosine_decay_schedule(5e-3, steps, alpha=0.01))
    progress(f"training a GNO potential for {s['epochs']} epochs")
    res = train_operator(
        operator,
        train_set,
        validation=val,
        optimizer=optimizer,
        epochs=s["epochs"],
        batch_size=s["batch"],
        key=seed,
        progress=True,
    )
    h = res.history
    rmse = float(h["val_force_rmse"][res.best_epoch])
    trivial = float(jnp.sqrt(jnp.mean(val.forces**2)))  # the F = 0 predictor's RMSE
    e_mae = float(h["val_energy_mae"][res.best_epoch]) if "val_energy_mae" in h else math.nan
    print(
        f"\nlearned potential: GNO (hidden {s['hidden']}, 2 layers) on {len(train_set)} LJ5 "
        f"clusters, {res.epochs_run} epochs; compile {res.compile_time:.1f} s, "
        f"train {res.train_time:.1f} s"
    )
    print(
        f"  held-out force RMSE {rmse:.4f} vs F = 0 baseline {trivial:.4f} "
        f"(ratio {rmse / trivial:.3f}); held-out energy MAE {e_mae:.4f}"
    )
    result = {
        "n_train": len(train_set),
        "n_validation": len(val),
        "epochs": res.epochs_run,
        "best_epoch": res.best_epoch,
        "val_force_rmse": rmse,
        "trivial_force_rmse": trivial,
        "force_rmse_ratio": rmse / trivial,
        "val_energy_mae": e_mae,
        "compile_s": float(res.compile_time),
        "train_s": float(res.train_time),
        "history": h,
    }
    if plots:
        result["plot"] = str(
            loss_curves(
                out / "train_lj5_loss", h, y_label="energy + force loss",
                title="GNO potential on LJ5 clusters",
            )
        )  # fmt: skip
    return result


def run_demo(
    n_points: int | None = None,
    seed: int = 0,
    *,
    fast: bool = False,
    out: Path | str = "opifex_demo_out",
    plots: bool = True,
) -> int:
    """Run the demonstration; return 0 when every solver succeeded, 1 otherwise.

    Args:
        n_points: points per sampling measurement (default 100 000, 4000 with `fast`).
        seed: seed of every random draw.
        fast: small sizes (the test suite's setting).
        out: output folder for `results.json` and the plots.
        plots: also write the plots.
    """
    s = dict(SETTINGS["fast" if fast else "full"])
    if n_points is not None:
        if n_points < 1000:
            raise CliError("--points: expected at least 1000")
        s["points"] = n_points
    out = Path(out)
    started = time.perf_counter()
    key = jax.random.PRNGKey(seed)
    table = _Table()
    timings = {}
    t0 = time.perf_counter()
    shapes = _geometry_checks(table, s["points"], key)
    timings["geometry_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    fit = _fit(table, shapes["slotted"], min(s["points"], s["fit_points"]), key, out, plots)
    timings["fit_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    relaxation = _relax(table, seed, out, plots)
    timings["relax_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    training = _train(s, seed, out, plots)
    timings["train_s"] = time.perf_counter() - t0

    slotted = shapes["slotted"]
    n = s["timing_points"]
    pts = jax.random.uniform(key, (n, 2), minval=-2.5, maxval=2.5)
    slotted.distance(pts).block_until_ready()
    t0 = time.perf_counter()
    slotted.distance(pts).block_until_ready()
    elapsed = time.perf_counter() - t0
    print(f"\nslotted annulus distance on {n} points: {elapsed * 1e3:.2f} ms after compile")
    timings["distance_ms"] = elapsed * 1e3
    timings["total_s"] = time.perf_counter() - started

    ok = fit["success"] and all(r["success"] for r in relaxation["runs"].values())
    payload = {
        "settings": {
            **s,
            "seed": seed,
            "fast": fast,
            "dtype": "float64" if jax.config.jax_enable_x64 else "float32",
        },
        "success": ok,
        "checks": table.rows,
        "fit": fit,
        "relax": relaxation,
        "train": training,
        "timings": timings,
    }
    path = write_json(out / "results.json", payload)
    written = [str(path)] + [d["plot"] for d in (fit, relaxation, training) if "plot" in d]
    print(f"total {timings['total_s']:.1f} s; wrote {', '.join(written)}")
    return 0 if ok else 1
