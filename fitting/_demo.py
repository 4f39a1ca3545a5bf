"""The built-in demonstration: exact distances, CSG set logic, uniform sampling and a CSG
shape fit from noisy samples, checked against closed forms and printed as a short report."""

from __future__ import annotations

import itertools
import math
import time

import jax
import jax.numpy as jnp
import numpy as np

from opifex.geometry import (
    Circle,
    MolecularGeometry,
    PeriodicCell,
    Rectangle,
    create_computational_domain_with_molecular_exclusion,
    difference,
    radius_graph,
)


def _row(label: str, ours: float, truth: float) -> str:
    return f"  {label:<46s} {ours:>12.6f} {truth:>12.6f} {abs(ours - truth):>10.2e}"


def _count_pairs(pos: np.ndarray, lattice: np.ndarray, cutoff: float, reach: int = 4) -> int:
    """Brute force over all images within `reach` cells: the truth for the radius graph."""
    shifts = np.array(list(itertools.product(range(-reach, reach + 1), repeat=3))) @ lattice
    d = pos[None, :, None, :] - pos[:, None, None, :] + shifts[None, None]
    r = np.linalg.norm(d, axis=-1)
    return int(np.sum(r < cutoff) - np.sum(r == 0))


def run_demo(n_points: int = 100_000, seed: int = 0) -> int:
    if n_points < 1000:
        raise SystemExit("--points must be at least 1000")
    key = jax.random.PRNGKey(seed)
    rect = Rectangle(center=jnp.array([0.0, 0.0]), width=2.0, height=1.5)
    outer = Circle(center=jnp.zeros(2), radius=2.0)
    hole = Circle(center=jnp.zeros(2), radius=0.8)
    slot = Rectangle(center=jnp.zeros(2), width=0.4, height=3.0)
    annulus = difference(outer, hole)
    slotted = difference(annulus, slot)

    print("opifex demo: exact geometry checked against closed forms")
    print(f"  {'quantity':<46s} {'opifex':>12s} {'truth':>12s} {'|error|':>10s}")
    print(
        _row(
            "rectangle 2 x 1.5: distance to (2, 2)",
            float(rect.distance(jnp.array([2.0, 2.0]))),
            math.hypot(1.0, 1.25),
        )
    )
    print(
        _row(
            "annulus: distance at (0.3, 0) (inside hole)",
            float(annulus.distance(jnp.array([0.3, 0.0]))),
            0.5,
        )
    )
    q = annulus.boundary_quadrature(n_points, key)
    radii = np.linalg.norm(np.asarray(q.points), axis=1)
    print(_row("annulus: share of boundary points on the hole", float(np.mean(radii < 1.4)), 2 / 7))
    print(
        _row(
            "annulus: boundary length (quadrature weights)",
            float(q.weights.sum()),
            2 * math.pi * 2.8,
        )
    )
    inner_normals = np.asarray(q.normals)[radii < 1.4]
    inner_points = np.asarray(q.points)[radii < 1.4]
    into_hole = np.mean(np.sum(inner_normals * inner_points, axis=1) < 0)
    print(_row("annulus: hole normals pointing into the hole", float(into_hole), 1.0))
    x = slotted.sample_interior(n_points, key)
    print(
        _row("slotted annulus: interior points inside", float(jnp.mean(slotted.contains(x))), 1.0)
    )

    water = MolecularGeometry(
        ["O", "H", "H"],
        jnp.array([[0.0, 0.0, 0.1173], [0.0, 0.7572, -0.4692], [0.0, -0.7572, -0.4692]]),
    )
    print(
        _row(
            "water: O-H distance",
            float(water.compute_distances()[0, 1]),
            math.hypot(0.7572, 0.5865),
        )
    )
    domain = create_computational_domain_with_molecular_exclusion(
        water, jnp.array([10.0, 10.0, 10.0]), exclusion_radius=2.0, buffer_zone=1.0
    )
    # 3 from O along x: 1 from O's sphere, 1.15 from the H spheres, 2 from the x = 5 wall
    probe = water.positions[0] + jnp.array([3.0, 0.0, 0.0])
    print(_row("exclusion domain: distance 3 from O (inside)", float(domain.distance(probe)), -1.0))
    cell = PeriodicCell(jnp.array([[4.0, 0.0, 0.0], [2.5, 4.0, 0.0], [1.0, 1.5, 3.5]]))
    atoms = jax.random.uniform(key, (12, 3)) @ cell.lattice_vectors
    graph = radius_graph(atoms, 5.0, cell=cell)  # cutoff beyond the skewed cell's widths
    brute = _count_pairs(np.asarray(atoms), np.asarray(cell.lattice_vectors), 5.0)
    print(
        _row(
            "skewed cell, cutoff 5: directed pairs (all images)", float(graph.n_edges), float(brute)
        )
    )

    # the main job: recover the slotted annulus from noisy samples of its boundary
    from ._fit import fit_shape

    k_pts, k_noise = jax.random.split(jax.random.fold_in(key, 1))
    n_fit = min(n_points, 10_000)
    data = slotted.sample_boundary(n_fit, k_pts)
    data = data + 1e-3 * jax.random.normal(k_noise, data.shape, data.dtype)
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
        f"fitting: slotted annulus from {n_fit} boundary samples with noise 1e-3, "
        f"{fit.steps} LM steps, {fit.message}; compile {fit.compile_time:.2f} s, "
        f"solve {fit.solve_time * 1e3:.1f} ms"
    )
    print(f"  {'parameter':<46s} {'fitted':>12s} {'truth':>12s} {'|error|':>10s}")
    print(_row("fit: outer radius", float(g.a.a.radius), 2.0))
    print(_row("fit: hole radius", float(g.a.b.radius), 0.8))
    print(_row("fit: slot width", float(g.b.width), 0.4))
    print(_row("fit: slot height", float(g.b.height), 3.0))
    print(_row("fit: outer centre x", float(g.a.a.center[0]), 0.0))
    print(
        _row(
            "fit: mean |distance| of the data", fit.mean_abs_distance, 1e-3 * math.sqrt(2 / math.pi)
        )
    )

    pts = jax.random.uniform(key, (1_000_000, 2), minval=-2.5, maxval=2.5)
    slotted.distance(pts).block_until_ready()
    t0 = time.perf_counter()
    slotted.distance(pts).block_until_ready()
    elapsed = time.perf_counter() - t0
    print(f"  slotted annulus distance on 10^6 points: {elapsed * 1e3:.2f} ms after compile")
    return 0
