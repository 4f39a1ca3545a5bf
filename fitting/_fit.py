"""`fit_shape`: least-squares fit of a geometry's parameters to a point cloud.

Residuals (Quilez-style exact SDFs make the first one the geometric distance):

- boundary points x_i: r_i = d(x_i), the signed distance of the shape, reweighted by the
  robust loss (see `fitting.losses`);
- with `normals`: 1 - <n(x_i), n_i>, n the shape's outward normal (normal alignment);
- with `inside` / `outside` labelled points: max(d(y), 0) and max(-d(y), 0) (occupancy hinges).

The solve is compiled ahead of time and cached at module level, keyed by everything static
(the geometry's tree structure, which leaves are fitted and how, solver, loss, max_steps and
the array shapes), so a second fit of the same structure reuses it without retracing, and its
compile time is reported apart from the solve time.
"""

from __future__ import annotations

import time
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, ArrayLike, Float

from opifex.geometry import AbstractGeometry
from opifex.geometry._validation import check_int

from . import _params, _solvers
from ._result import FitResult, identifiability
from .losses import AbstractLoss, as_loss

# Chamfer distance on at most _CHAMFER_POINTS data points (an evenly strided subset) against
# _CHAMFER_SAMPLES boundary samples: the full 10^4 x 2048 version was 95% of a circle fit's
# wall time (70 of 75 ms) for a metric whose Monte-Carlo error is set by the sample count
_CHAMFER_SAMPLES = 1024
_CHAMFER_POINTS = 4096
_CHAMFER_BLOCK = 1024

_COMPILED: dict[Any, Any] = {}
_TRACES = {"solve": 0}  # incremented at trace time: lets tests prove there was no retrace


def _check_cloud(x: ArrayLike | None, dim: int, name: str, allow_empty: bool) -> Array | None:
    if x is None:
        return None
    if isinstance(x, jax.core.Tracer):
        # traced data (`fit_parameters` under jit/grad): static shape checks only; the values
        # cannot be inspected on the host
        if not jnp.issubdtype(x.dtype, jnp.number) or x.ndim != 2 or x.shape[1] != dim:
            raise ValueError(
                f"{name} must have shape (n, {dim}) for a {dim}D geometry, got {x.shape}"
            )
        if x.shape[0] == 0 and not allow_empty:
            raise ValueError(f"{name} is empty: need at least one point")
        return x
    arr = np.asarray(x)
    if not np.issubdtype(arr.dtype, np.number):
        raise ValueError(f"{name} must be a numeric array of shape (n, {dim})")
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise ValueError(
            f"{name} must have shape (n, {dim}) for a {dim}D geometry, got {arr.shape}"
        )
    if arr.shape[0] == 0 and not allow_empty:
        raise ValueError(f"{name} is empty: need at least one point")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite coordinates")
    return jnp.asarray(x)


def _residual_fn(config, dyn):
    loss: AbstractLoss = config["loss"]
    leaves, treedef = jax.tree_util.tree_flatten(dyn["geometry"])

    def residuals(latent, args):
        g = _params.build(treedef, leaves, config["fitted"], dyn["transforms"], latent)
        # the robust loss acts on every group: outliers are as likely among labels and
        # normals as among boundary points (a mislabelled point's hinge is a distance too, so
        # it shares `scale`; normal residuals are dimensionless and get `normal_scale`)
        parts = [loss.reweight(g.distance(dyn["points"]), dyn["scale"])]
        if dyn["normals"] is not None:
            n = g.compute_normal(dyn["points"])
            parts.append(
                loss.reweight(1 - jnp.sum(n * dyn["normals"], axis=-1), dyn["normal_scale"])
            )
        if dyn["inside"] is not None:
            parts.append(loss.reweight(jnp.maximum(g.distance(dyn["inside"]), 0), dyn["scale"]))
        if dyn["outside"] is not None:
            parts.append(loss.reweight(jnp.maximum(-g.distance(dyn["outside"]), 0), dyn["scale"]))
        return jnp.concatenate(parts)

    return residuals, treedef, leaves


def _solve(config, dyn):
    _TRACES["solve"] += 1
    residuals, treedef, leaves = _residual_fn(config, dyn)
    out = _solvers.solve(
        residuals,
        eqx.combine(dyn["solver_arrays"], config["solver"]),
        dyn["latent0"],
        config["max_steps"],
        config["rtol"],
        config["atol"],
    )
    g = _params.build(treedef, leaves, config["fitted"], dyn["transforms"], out.latent)
    r = residuals(out.latent, None)
    return g, out.code, out.steps, 0.5 * jnp.sum(r * r), jnp.all(jnp.isfinite(r))


def _diagnose(config, dyn):
    """Residual Jacobian in natural coordinates at the solution, and the distance metrics."""
    fitted_geometry = dyn["fitted"]
    nat_dyn = dict(dyn, geometry=fitted_geometry)
    nat_dyn["transforms"] = _params.natural_transforms(dyn["transforms"])
    residuals, _, leaves = _residual_fn(config, nat_dyn)
    z0 = _params.initial_latent(
        _params.Resolved(config["fitted"], nat_dyn["transforms"], ()), leaves
    )
    jac = jax.jacfwd(lambda z: residuals(z, None))(z0)
    m = jax.tree_util.tree_leaves(jac)[0].shape[0]
    jac = jnp.concatenate([j.reshape(m, -1) for j in jax.tree_util.tree_leaves(jac)], axis=1)
    d = fitted_geometry.distance(dyn["points"])
    chamfer = jnp.nan
    if config["chamfer"]:
        samples = fitted_geometry.sample_boundary(_CHAMFER_SAMPLES, jax.random.PRNGKey(0))
        n = dyn["points"].shape[0]
        stride = -(-n // _CHAMFER_POINTS)
        chamfer = _chamfer(dyn["points"][::stride], samples)
    iou = jnp.nan
    if dyn["inside"] is not None and dyn["outside"] is not None:
        pin = fitted_geometry.contains(dyn["inside"])
        pout = fitted_geometry.contains(dyn["outside"])
        inter = jnp.sum(pin)
        union = dyn["inside"].shape[0] + jnp.sum(pout)
        iou = inter / union
    return jac, d, jnp.mean(jnp.abs(d)), jnp.max(jnp.abs(d)), chamfer, iou


def _chamfer(x: Float[Array, "n d"], s: Float[Array, "m d"]) -> Array:
    """Symmetric mean nearest-neighbour distance, in blocks of data points (bounded memory)."""
    n = x.shape[0]
    blocks = -(-n // _CHAMFER_BLOCK)
    padded = jnp.concatenate(
        [x, jnp.broadcast_to(x[:1], (blocks * _CHAMFER_BLOCK - n, x.shape[1]))]
    )

    def one(block):
        diff = block[:, None, :] - s[None, :, :]
        dist = jnp.sqrt(jnp.sum(diff * diff, axis=-1))
        return jnp.min(dist, axis=1), jnp.min(dist, axis=0)

    to_s, to_x = jax.lax.map(one, padded.reshape(blocks, _CHAMFER_BLOCK, x.shape[1]))
    return 0.5 * (jnp.mean(to_s.reshape(-1)[:n]) + jnp.mean(jnp.min(to_x, axis=0)))


def _compiled(name: str, fn, config, dyn):
    """AOT-compiled `fn(config, dyn)` from the module-level cache; (callable, compile seconds)."""
    leaves, treedef = jax.tree_util.tree_flatten(dyn)
    # the sharding is part of the key: an executable compiled for one layout of the points
    # (one device, or `shard_points` over a mesh) rejects another
    avals = tuple(
        (np.shape(x), jnp.result_type(x), x.sharding if isinstance(x, jax.Array) else None)
        for x in leaves
    )
    key = (name, tuple(sorted(config.items(), key=lambda kv: kv[0])), treedef, avals)
    hit = _COMPILED.get(key)
    if hit is not None:
        return hit, 0.0
    t0 = time.perf_counter()
    compiled = jax.jit(lambda d: fn(config, d)).lower(dyn).compile()
    elapsed = time.perf_counter() - t0
    _COMPILED[key] = compiled
    return compiled, elapsed


def fit_shape(
    geometry: AbstractGeometry,
    points: Float[ArrayLike, "n dim"],
    *,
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
    """Fit the parameters of `geometry` (the initial guess) to boundary samples `points`.

    Args:
        geometry: any opifex geometry; its inexact array leaves are the candidate parameters.
        points: `(n, dim)` points sampled on the boundary of the shape to recover.
        solver: an optimistix least-squares solver (default `LevenbergMarquardt(rtol, atol)`),
            an optimistix minimiser (BFGS, LBFGS: minimises 0.5 |r|^2), an optax
            `GradientTransformation` (a jitted first-order loop) or a jaxopt solver template.
            Reuse the same solver object to reuse the compiled solve.
        params: which leaves are fitted: a callable leaf -> bool or a pytree of bools with
            the geometry's structure (default: every inexact array leaf).
        constraints: `fitting.constraints` objects (`Positive`, `Bounded`, `Fixed`, `OnSO3`,
            `OnSO2`).  Fitted `Posed` rotations get `OnSO2` / `OnSO3` automatically.
        loss, loss_scale: robust loss ('linear', 'huber', 'soft_l1', 'cauchy', 'arctan' or
            an `AbstractLoss`) applied to every residual group, and its scale for the
            distance-valued ones (boundary distances and the occupancy hinges): the residual
            size where it starts to down-weight.
        normal_scale: the loss's scale for the normal residuals `1 - <n(x), n_i>` (default
            0.1, an angle of about 25 degrees).
        normals: optional `(n, dim)` unit normals at `points` (adds `1 - <n(x), n_i>`).
        inside, outside: optional labelled points (add occupancy hinge residuals; both
            together give the IoU metric).
        max_steps, rtol, atol: solver budget and tolerances.
        throw: raise `RuntimeError` when the solver fails instead of returning the failure.
        identifiability_rtol: relative singular-value threshold of the identifiability report.
        chamfer: compute the Chamfer metric (against 1024 boundary samples, on at most 4096
            evenly strided data points); False skips it (NaN) for the fastest repeated fits.

    Returns:
        A `FitResult`.
    """
    prep = prepare(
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
    solve, compile_time = _compiled("solve", _solve, prep.config, prep.dyn)
    t0 = time.perf_counter()
    fitted, code, steps, cost, finite = jax.block_until_ready(solve(prep.dyn))
    solve_time = time.perf_counter() - t0
    return finish(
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
    )


class Prepared(NamedTuple):
    """A validated fit problem: hashable `config`, array pytree `dyn` (see `_compiled`)."""

    config: dict[str, Any]
    dyn: dict[str, Any]
    resolved: _params.Resolved
    leaves: list[Array]
    labelled: bool  # both inside and outside given: IoU is defined


def prepare(
    geometry: AbstractGeometry,
    points: Any,
    *,
    solver: Any,
    params: Any,
    constraints: Any,
    loss: str | AbstractLoss,
    loss_scale: Any,
    normals: Any,
    inside: Any,
    outside: Any,
    max_steps: int,
    rtol: float,
    atol: float,
    chamfer: bool,
    normal_scale: Any = 0.1,
) -> Prepared:
    """Validate the arguments of a fit (ValueError before any work) and split them into the
    static configuration and the array data.  `points` and `loss_scale` may be tracers."""
    if not isinstance(geometry, AbstractGeometry):
        raise ValueError(f"geometry must be an opifex geometry, got {type(geometry).__name__}")
    dim = geometry.dim
    pts = _check_cloud(points, dim, "points", allow_empty=False)
    nrm = _check_cloud(normals, dim, "normals", allow_empty=True)
    if nrm is not None and nrm.shape != pts.shape:
        raise ValueError(f"normals must have the shape of points {pts.shape}, got {nrm.shape}")
    ins = _check_cloud(inside, dim, "inside", allow_empty=False)
    outs = _check_cloud(outside, dim, "outside", allow_empty=False)
    check_int(max_steps, "max_steps")
    if not isinstance(loss_scale, jax.core.Tracer) and not (
        np.ndim(loss_scale) == 0 and np.isfinite(loss_scale) and loss_scale > 0
    ):
        raise ValueError(f"loss_scale must be a positive number, got {loss_scale!r}")
    if not (np.ndim(normal_scale) == 0 and np.isfinite(normal_scale) and normal_scale > 0):
        raise ValueError(f"normal_scale must be a positive number, got {normal_scale!r}")
    loss_obj = as_loss(loss)
    solver = optx.LevenbergMarquardt(rtol=rtol, atol=atol) if solver is None else solver
    _solvers.kind(solver)  # ValueError for an unknown solver, before any work
    # array fields of a solver (some optimistix solvers carry them) travel as data, the rest
    # is hashed into the cache key
    solver_arrays, solver_static = eqx.partition(solver, eqx.is_array)
    resolved, leaves = _params.resolve(geometry, params, constraints)
    dtype = jnp.result_type(*[leaves[i] for i in resolved.fitted])

    def cast(a):
        return None if a is None else a.astype(dtype)

    config = {
        "fitted": resolved.fitted,
        "solver": solver_static,
        "loss": loss_obj,
        "max_steps": max_steps,
        "rtol": float(rtol),
        "atol": float(atol),
        "chamfer": bool(chamfer),
    }
    dyn = {
        "geometry": geometry,
        "solver_arrays": solver_arrays,
        "transforms": resolved.transforms,
        "latent0": _params.initial_latent(resolved, leaves),
        "points": cast(pts),
        "normals": cast(nrm),
        "inside": cast(ins),
        "outside": cast(outs),
        "scale": jnp.asarray(loss_scale, dtype),
        "normal_scale": jnp.asarray(normal_scale, dtype),
    }
    return Prepared(config, dyn, resolved, leaves, ins is not None and outs is not None)


def finish(
    prep: Prepared,
    fitted: AbstractGeometry,
    code: Any,
    steps: Any,
    cost: Any,
    finite: Any,
    compile_time: float,
    solve_time: float,
    throw: bool,
    identifiability_rtol: float,
    caller: str = "fit_shape",
) -> FitResult:
    """Metrics and identifiability at `fitted` (one more cached compiled call): the result."""
    code, steps = int(code), int(steps)
    success = code == 0 and bool(finite)
    msg = _solvers.message(code) if bool(finite) else "non-finite residuals at the solution"
    if throw and not success:
        raise RuntimeError(f"{caller} failed after {steps} steps: {msg}")
    diag_dyn = dict(prep.dyn, fitted=fitted)
    diagnose, _ = _compiled("diagnose", _diagnose, prep.config, diag_dyn)
    jac, d, mean_d, max_d, chamfer_value, iou = diagnose(diag_dyn)
    report = identifiability(
        _params.component_names(prep.resolved, prep.leaves), jac, float(identifiability_rtol)
    )
    return FitResult(
        geometry=fitted,
        residuals=d,
        success=success,
        message=msg,
        steps=steps,
        cost=float(cost),
        mean_abs_distance=float(mean_d),
        max_abs_distance=float(max_d),
        chamfer=float(chamfer_value),
        iou=float(iou) if prep.labelled else None,
        compile_time=compile_time,
        solve_time=solve_time,
        identifiability=report,
        parameter_names=prep.resolved.names,
    )


def trace_count() -> int:
    """How many times the solve has been traced in this process (for no-retrace tests)."""
    return _TRACES["solve"]
