"""`fit_multistart`: one compiled, vmapped solve from many perturbed initial guesses.

Local least-squares solvers converge to the minimum of the basin they start in; a rectangle
guessed at the wrong orientation, or an annulus with its radii swapped, lands in a wrong local
minimum.  Multi-start is the standard remedy (Nocedal & Wright, *Numerical Optimization*,
2nd ed., sec. 2.1, "global minimizers"; Gyorgy & Kocsis 2011 for its analysis): solve from
several starts and keep the lowest cost.  Here the starts are a batch dimension: the solve is
`vmap`-ed over them and compiled once (no Python loop over starts), and the whole batch
runs as one XLA program, whose while-loop stops when the slowest start has converged.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, PRNGKeyArray

from opifex.geometry import AbstractGeometry
from opifex.geometry._validation import check_int

from . import _fit, _params
from ._result import FitResult, StartsReport
from .losses import AbstractLoss

Perturbation = float | Callable[[PRNGKeyArray, AbstractGeometry], AbstractGeometry]


def _solve_all(config: dict[str, Any], dyn: dict[str, Any]):
    """`_fit._solve` over the leading axis of the starts, then the lowest finite cost."""
    axes = {k: None for k in dyn}
    axes["latent0"] = 0
    axes["feasible"] = 0
    axes["geometry"] = 0 if config["batched_geometry"] else None
    fitted, code, steps, cost, finite = jax.vmap(lambda d: _fit._solve(config, d), in_axes=(axes,))(
        dyn
    )
    # a start whose residuals went non-finite, or that broke a constraint, never wins,
    # whatever its cost reads
    ranked = jnp.where(finite & dyn["feasible"], cost, jnp.inf)
    best = jnp.argmin(ranked)
    pick = jax.tree_util.tree_map(lambda x: x[best], (fitted, code, steps, cost, finite))
    return pick, best, (ranked, steps, (code == 0) & finite)


def fit_multistart(
    geometry: AbstractGeometry,
    points: Float[ArrayLike, "n dim"],
    key: PRNGKeyArray,
    *,
    n_starts: int = 8,
    perturbation: Perturbation = 0.1,
    solver: Any = None,
    params: Any = None,
    constraints: Any = (),
    loss: str | AbstractLoss = "linear",
    loss_scale: float = 1.0,
    normals: Float[ArrayLike, "n dim"] | None = None,
    inside: Float[ArrayLike, "n_in dim"] | None = None,
    outside: Float[ArrayLike, "n_out dim"] | None = None,
    max_steps: int = 200,
    rtol: float = 1e-8,
    atol: float = 1e-8,
    throw: bool = False,
    identifiability_rtol: float = 1e-6,
    chamfer: bool = True,
    normal_scale: float = 0.1,
) -> FitResult:
    """`fit_shape` from `n_starts` initial guesses at once; the lowest-cost fit is returned.

    Start 0 is `geometry` itself, so the result is never worse than a single `fit_shape`.
    The other starts are perturbed copies:

    - `perturbation` a float s: every fitted parameter's unconstrained coordinate (the
      latent of its constraint: softplus^-1 of a `Positive` radius, a rotation's tangent
      angle/vector, the value of a free leaf) gets s * N(0, 1) noise;
    - `perturbation` a function `(key, geometry) -> geometry`: the starts are its images
      (vmapped over `n_starts - 1` keys, so it must be traceable), e.g. a random rotation.

    Args:
        geometry: the initial guess.
        points: `(n, dim)` boundary samples.
        key: PRNG key of the perturbations.
        n_starts: number of starts (>= 1, static: changing it recompiles).
        perturbation: float scale or function, see above.

    The other keyword arguments (`solver`, `params`, `constraints`, `loss`, `loss_scale`,
    `normals`, `inside`, `outside`, `max_steps`, `rtol`, `atol`, `throw`,
    `identifiability_rtol`, `chamfer`, `normal_scale`) are as in `fit_shape`.

    A perturbed start that breaks a constraint (a `Positive` leaf <= 0, a rotation off the
    group, a non-finite value) is not solved from: it is reported in `starts.feasible` and in
    the message, and cannot win.

    Returns:
        The `FitResult` of the best start (its `steps` are that start's; `solve_time` is the
        whole batch's), with `starts` (a `StartsReport`) holding every start's cost, steps
        and outcome.
    """
    check_int(n_starts, "n_starts")
    if not callable(perturbation) and not (
        np.ndim(perturbation) == 0 and np.isfinite(perturbation) and perturbation >= 0
    ):
        raise ValueError(
            "perturbation must be a non-negative float or a function (key, geometry) -> "
            f"geometry, got {perturbation!r}"
        )
    prep = _fit.prepare(
        geometry,
        points,
        solver=solver,
        params=params,
        constraints=constraints,
        loss=loss,
        loss_scale=loss_scale,
        normals=normals,
        inside=inside,
        outside=outside,
        max_steps=max_steps,
        rtol=rtol,
        atol=atol,
        chamfer=chamfer,
        normal_scale=normal_scale,
    )
    keys = jax.random.split(key, n_starts - 1) if n_starts > 1 else None
    latent0 = prep.dyn["latent0"]
    dyn = dict(prep.dyn)
    feasible = np.ones(n_starts, bool)
    if callable(perturbation):
        starts = _perturbed_geometries(perturbation, geometry, keys)
        feasible = _feasible(prep, starts)
        # an infeasible start is replaced by start 0 (so it costs no extra solver steps) and
        # masked out of the ranking
        starts = jax.tree_util.tree_map(
            lambda s: jnp.where(
                jnp.asarray(feasible).reshape((-1,) + (1,) * (s.ndim - 1)), s, s[:1]
            ),
            starts,
        )
        dyn["geometry"] = starts
        dyn["latent0"] = _latents_of(prep, starts)
    else:
        # noise on the unconstrained latents keeps every start feasible by construction
        dyn["latent0"] = _jittered(latent0, keys, float(perturbation))
    dyn["feasible"] = jnp.asarray(feasible)
    config = dict(prep.config, batched_geometry=callable(perturbation), n_starts=n_starts)
    solve, compile_time = _fit._compiled("multistart", _solve_all, config, dyn)
    t0 = time.perf_counter()
    (fitted, code, steps, cost, finite), best, (ranked, all_steps, converged) = (
        jax.block_until_ready(solve(dyn))
    )
    solve_time = time.perf_counter() - t0
    result = _fit.finish(
        prep,
        fitted,
        code,
        steps,
        cost,
        finite,
        compile_time,
        solve_time,
        throw,
        identifiability_rtol,
        caller="fit_multistart",
    )
    report = StartsReport(
        costs=ranked,
        steps=all_steps,
        converged=converged,
        feasible=jnp.asarray(feasible),
        best=int(best),
    )
    message = result.message
    if not feasible.all():
        bad = np.flatnonzero(~feasible).tolist()
        message += f"; {len(bad)} of {n_starts} starts broke a constraint and were skipped {bad}"
    return eqx.tree_at(
        lambda r: (r.starts, r.message), result, (report, message), is_leaf=lambda x: x is None
    )


def _perturbed_geometries(
    perturbation: Callable, geometry: AbstractGeometry, keys: Array | None
) -> AbstractGeometry:
    """`geometry` stacked with `vmap(perturbation)(keys)`: leading axis of n_starts."""
    one = jax.tree_util.tree_map(lambda x: jnp.asarray(x)[None], geometry)
    if keys is None:
        return one
    others = jax.vmap(lambda k: perturbation(k, geometry))(keys)
    try:
        return jax.tree_util.tree_map(
            lambda a, b: jnp.concatenate([a, jnp.asarray(b).astype(a.dtype)]), one, others
        )
    except ValueError as err:
        raise ValueError(
            f"perturbation must return a geometry with the structure of geometry ({err})"
        ) from err


def _feasible(prep: _fit.Prepared, starts: AbstractGeometry) -> np.ndarray:
    """Host-side check of every start against the constraints (each `check` raises
    ValueError for an invalid start leaf) and for finite values; start 0 is the user's."""
    stacked = jax.tree_util.tree_leaves(starts)
    n = stacked[0].shape[0]
    ok = np.ones(n, bool)
    for s in range(1, n):
        for i, t, name in zip(
            prep.resolved.fitted, prep.resolved.transforms, prep.resolved.names, strict=True
        ):
            leaf = stacked[i][s]
            if not bool(jnp.all(jnp.isfinite(leaf))):
                ok[s] = False
                break
            if t is not None:
                try:
                    t.check(leaf, name)
                except ValueError:
                    ok[s] = False
                    break
    return ok


def _latents_of(prep: _fit.Prepared, starts: AbstractGeometry) -> tuple[Array, ...]:
    """Each start's unconstrained coordinates (its constraints' inverses), batched."""

    def one(g):
        leaves = jax.tree_util.tree_leaves(g)
        return _params.initial_latent(prep.resolved, leaves)

    return jax.vmap(one)(starts)


def _jittered(latent0: tuple[Array, ...], keys: Array | None, scale: float) -> tuple[Array, ...]:
    """latent0 stacked with latent0 + scale * N(0, 1) for each key."""
    if keys is None:
        return tuple(z[None] for z in latent0)
    out = []
    for i, z in enumerate(latent0):  # over the few fitted leaves, not over points
        noise = jax.vmap(lambda k, i=i, z=z: jax.random.normal(jax.random.fold_in(k, i), z.shape))(
            keys
        )
        out.append(jnp.concatenate([z[None], z[None] + scale * noise.astype(z.dtype)]))
    return tuple(out)
