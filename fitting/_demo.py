"""The built-in demonstration: exact distances, CSG set logic and uniform sampling, checked
against closed forms and printed as a short report."""

from __future__ import annotations

import math
import time

import jax
import jax.numpy as jnp
import numpy as np

from opifex.geometry import Circle, Rectangle, difference


def _row(label: str, ours: float, truth: float) -> str:
    return f"  {label:<46s} {ours:>12.6f} {truth:>12.6f} {abs(ours - truth):>10.2e}"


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

    pts = jax.random.uniform(key, (1_000_000, 2), minval=-2.5, maxval=2.5)
    slotted.distance(pts).block_until_ready()
    t0 = time.perf_counter()
    slotted.distance(pts).block_until_ready()
    elapsed = time.perf_counter() - t0
    print(f"  slotted annulus distance on 10^6 points: {elapsed * 1e3:.2f} ms after compile")
    return 0
