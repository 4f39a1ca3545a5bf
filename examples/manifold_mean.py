"""The Frechet (Karcher) mean of points on the sphere S^2, checked by brute force.

Data: points about a direction on the unit sphere (exp of a 0.4 rad tangent Gaussian), and
four points symmetric about a known centre.  Method: minimise f(x) = sum_i d(x, y_i)^2 / (2n)
with `SphericalManifold` two ways: Karcher's fixed point x <- exp_x(mean_i log_x(y_i))
(Karcher, Comm. Pure Appl. Math. 30, 509 (1977): Riemannian gradient descent with unit step,
as grad f = -mean_i log_x(y_i)), and `riemannian_sgd` with momentum on `jax.grad` of f.
Truth: (1) brute force, f on a Fibonacci lattice of the sphere (Gonzalez, Math. Geosci. 42,
49 (2010)), then on finer tangent grids about the best node; (2) the symmetric set's centre;
(3) the first-order condition sum_i log_x(y_i) = 0.  Also the geodesic distance against
arccos<x, y> on random pairs and at known angles (where arccos loses digits).  Writes
OUT/results.json atomically.

Run: python examples/manifold_mean.py [--fast] [--out manifold_mean_out]
"""

from __future__ import annotations

import argparse
import functools
import itertools
import math
import pathlib
import sys
import time

import jax
import jax.numpy as jnp
import optax

from opifex.geometry.manifolds import SphericalManifold, riemannian_sgd

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))  # the examples' helpers
from _results import write_json

jax.config.update("jax_enable_x64", True)

SETTINGS = {
    "fast": {"points": 20, "lattice": 40_000, "refine": 61, "rounds": 3, "steps": 100},
    "full": {"points": 200, "lattice": 400_000, "refine": 201, "rounds": 4, "steps": 200},
}
SPHERE = SphericalManifold(dim=2)
KEYS = ("angle", "distance_rel_error", "arccos_rel_error")
ANGLES = [1e-12, 1e-8, 1e-4, 0.5, 2.0, math.pi - 1e-4, math.pi - 1e-8]


def cost(x, y):
    """f(x) = sum_i d(x, y_i)^2 / (2 n) for points x (..., 3) and data y (n, 3)."""
    return 0.5 * jnp.mean(SPHERE.distance(x[..., None, :], y) ** 2, axis=-1)


def karcher(y, x0, steps: int):
    """`steps` Karcher iterations from x0 for data y (n, 3)."""

    def step(x, _):
        return SPHERE.exp(x, jnp.mean(SPHERE.log(x[None, :], y), axis=0)), None

    return jax.lax.scan(step, x0, None, length=steps)[0]


def sgd(y, x0, steps: int):
    """`steps` steps of opifex's Riemannian SGD with momentum on f, from x0."""
    opt = riemannian_sgd(0.5, SPHERE, momentum=0.5)

    def step(carry, _):
        x, state = carry
        updates, state = opt.update(jax.grad(cost)(x, y), state, x)
        return (optax.apply_updates(x, updates), state), None

    return jax.lax.scan(step, (x0, opt.init(x0)), None, length=steps)[0][0]


@functools.partial(jax.jit, static_argnums=(1, 2, 3))
def brute_force(y, lattice: int, refine: int, rounds: int):
    """The Fibonacci-lattice node of least f, refined `rounds` times on `refine`^2 grids
    exp_best(a e_1 + b e_2) about the best node so far; and the last grid spacing."""
    k = jnp.arange(lattice)
    z, phi = 1.0 - (2.0 * k + 1.0) / lattice, k * math.pi * (3.0 - math.sqrt(5.0))
    rho = jnp.sqrt(1.0 - z**2)
    nodes = jnp.stack([rho * jnp.cos(phi), rho * jnp.sin(phi), z], axis=1)
    best, spacing = nodes[jnp.argmin(cost(nodes, y))], math.sqrt(4 * math.pi / lattice)
    for _ in range(rounds):  # half-width 3 spacings: f's Hessian is near I, so it holds the min
        a, b = jnp.meshgrid(*[jnp.linspace(-3 * spacing, 3 * spacing, refine)] * 2, indexing="ij")
        tangent = jnp.stack([a.ravel(), b.ravel()], axis=1) @ SPHERE.tangent_basis(best)
        grid = SPHERE.exp(best[None, :], tangent)
        best, spacing = grid[jnp.argmin(cost(grid, y))], 6 * spacing / (refine - 1)
    return best, spacing


@functools.partial(jax.jit, static_argnums=2)
def means_and_checks(y, reference, steps: int) -> dict:
    """Both means from e_z: distance to `reference`, |sum_i log_x(y_i)|, f - f(reference)."""
    x0, out = jnp.array([0.0, 0.0, 1.0]), {}  # 0.84 rad from the scattered points' centre
    for name, m in (("karcher", karcher(y, x0, steps)), ("riemannian_sgd", sgd(y, x0, steps))):
        stationarity = jnp.linalg.norm(jnp.sum(SPHERE.log(m[None], y), axis=0))
        out[name] = dict(distance=SPHERE.distance(m, reference), stationarity=stationarity)
        out[name]["cost_gap"] = cost(m, y) - cost(reference, y)
    return out


@jax.jit
def distance_checks(key):
    """max |d - arccos<x, y>| on random pairs; relative errors of d and arccos at ANGLES."""
    x, z = SPHERE.sample_uniform(2000, key).reshape(2, 1000, 3)
    diff = SPHERE.distance(x, z) - jnp.arccos(jnp.clip(jnp.sum(x * z, axis=-1), -1.0, 1.0))
    t = jnp.asarray(ANGLES)  # y = (sin t, 0, cos t) is t from x = e_z, to rounding
    d = SPHERE.distance(jnp.array([[0.0, 0.0, 1.0]]), jnp.stack([jnp.sin(t), 0 * t, jnp.cos(t)], 1))
    naive = jnp.arccos(jnp.clip(jnp.cos(t), -1.0, 1.0))
    return jnp.max(jnp.abs(diff)), jnp.abs(d - t) / t, jnp.abs(naive - t) / t


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fast", action="store_true", help="fewer points, coarser grids")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("manifold_mean_out"))
    parser.add_argument("--seed", type=int, default=0)
    args, t0 = parser.parse_args(argv), time.perf_counter()
    s = SETTINGS["fast" if args.fast else "full"]
    k_data, k_pairs = jax.random.split(jax.random.PRNGKey(args.seed))
    centre = SPHERE.project_point(jnp.array([1.0, 2.0, 2.0]))
    tangent = 0.4 * jax.random.normal(k_data, (s["points"], 2)) @ SPHERE.tangent_basis(centre)
    y = SPHERE.exp(centre[None, :], tangent)
    grid_mean, spacing = brute_force(y, s["lattice"], s["refine"], s["rounds"])
    # four points at 0.9 rad along +-e1, +-e2 about mu: their mean is mu by symmetry
    mu = SPHERE.project_point(jnp.array([0.3, -0.4, 0.9]))
    symmetric = SPHERE.exp(mu[None, :], 0.9 * jnp.concatenate([e := SPHERE.tangent_basis(mu), -e]))
    cases = {"scattered": (y, grid_mean), "symmetric": (symmetric, mu)}
    out = {"settings": s, "seed": args.seed, "brute_force_spacing": float(spacing)}
    out |= {c: jax.tree.map(float, means_and_checks(*a, s["steps"])) for c, a in cases.items()}
    print(f"{s['points']} points vs brute force (spacing {spacing:.1e}), 4 vs their centre")
    for case, name in itertools.product(cases, ("karcher", "riemannian_sgd")):
        values = ", ".join(f"{k} {v:+.1e}" for k, v in out[case][name].items())
        print(f"  {case:<9s} {name:<14s} {values}")
    max_diff, rel_d, rel_arccos = distance_checks(k_pairs)
    out["random_pairs_max_abs_diff"] = float(max_diff)  # arccos is accurate away from 0, pi
    columns = (ANGLES, rel_d.tolist(), rel_arccos.tolist())
    out["known_angles"] = dict(zip(KEYS, columns, strict=True))
    print(f"1000 random pairs: max |d - arccos<x, y>| = {float(max_diff):.1e}")
    print(f"{'angle':>22s} {'rel. err d':>11s} {'rel. err arccos':>16s}")
    for a, ed, ea in zip(ANGLES, rel_d, rel_arccos, strict=True):
        print(f"{a:22.17g} {float(ed):11.1e} {float(ea):16.1e}")
    out["total_s"] = time.perf_counter() - t0
    write_json(args.out / "results.json", out)
    print(f"wrote {args.out / 'results.json'}")
    return out


if __name__ == "__main__":
    main()
