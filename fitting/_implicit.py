"""`fit_parameters`: a fit you can differentiate, by the implicit function theorem.

At a least-squares optimum y*(theta) of C(y, theta) = 0.5 |r(y, theta)|^2 the optimality
condition g(y*, theta) = J^T r = grad_y C = 0 holds for every data/hyperparameter value theta
(the points, the normals, `loss_scale`, the leaves held fixed).  Differentiating it,

    H dy*/dtheta = - d(J^T r)/dtheta,    H = d(J^T r)/dy = J^T J + sum_i r_i Hess r_i,

so the tangent of the solution costs one p x p linear solve and no backpropagation through the
solver's iterations (Griewank & Walther, *Evaluating Derivatives*, 2nd ed., sec. 15.1 (implicit
function theorem); Blondel et al. 2022, "Efficient and modular implicit differentiation",
eq. (2) with F = grad_y C).  optimistix implements this as `optx.ImplicitAdjoint`.

When the data do not determine a parameter (a posed circle's rotation, a shape center that
trades off with a pose translation) H is singular and the system has many solutions.  The
linear solver here defaults to `lineax.SVD()`, whose pseudo-inverse picks the minimum-norm
one (Golub & Van Loan, *Matrix Computations*, 4th ed., sec. 5.5.4): the tangent of an
undetermined direction is zero and the tangents of the determined parameters are the ones of
the fit restricted to them -- finite instead of the NaN/inf a LU solve gives.

The gradient is that of the exact optimum: it is as accurate as the solve has converged, hence
the tighter default tolerances.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import lineax as lx
import optimistix as optx
from jaxtyping import Array, ArrayLike, Float

from opifex.geometry import AbstractGeometry

from . import _fit, _params, _solvers
from .losses import AbstractLoss


def _fit_traced(config: dict[str, Any], dyn: dict[str, Any]) -> AbstractGeometry:
    residuals, treedef, leaves = _fit._residual_fn(config, dyn)
    out = _solvers.solve(
        residuals,
        eqx.combine(dyn["solver_arrays"], config["solver"]),
        dyn["latent0"],
        config["max_steps"],
        config["rtol"],
        config["atol"],
        adjoint=optx.ImplicitAdjoint(linear_solver=config["linear_solver"]),
    )
    return _params.build(treedef, leaves, config["fitted"], dyn["transforms"], out.latent)


# filter_jit: the static config (hashable) and the array data are told apart by type, so a
# second fit of the same structure reuses the trace, inside or outside a user's jit/grad
_fit_jit = eqx.filter_jit(_fit_traced)


def fit_parameters(
    geometry: AbstractGeometry,
    points: Float[ArrayLike, "n dim"],
    *,
    solver: Any = None,
    params: Any = None,
    constraints: Any = (),
    loss: str | AbstractLoss = "linear",
    loss_scale: float | Float[Array, ""] = 1.0,
    normals: Float[ArrayLike, "n dim"] | None = None,
    inside: Float[ArrayLike, "n_in dim"] | None = None,
    outside: Float[ArrayLike, "n_out dim"] | None = None,
    max_steps: int = 200,
    rtol: float = 1e-10,
    atol: float = 1e-10,
    linear_solver: lx.AbstractLinearSolver | None = None,
) -> AbstractGeometry:
    """The fitted geometry of `fit_shape`, differentiable with respect to the data.

    A pure JAX function (usable under `jax.jit`, `jax.grad`, `jax.jacfwd`, `jax.vmap`):
    `jax.grad(lambda x: f(fit_parameters(guess, x)))(points)` is the gradient of any scalar
    `f` of the fitted parameters with respect to the points, through the implicit function
    theorem on J^T r = 0 (see the module docstring).  `points`, `normals`, `inside`,
    `outside` and `loss_scale` may be traced; `geometry` (the initial guess) must be concrete
    (its constraints are checked on the host).

    Args:
        geometry: the initial guess; its structure and fixed leaves define the model.
        points: `(n, dim)` boundary samples.
        solver: an optimistix least-squares solver (default `LevenbergMarquardt(rtol, atol)`)
            or minimiser; optax and jaxopt loops are not differentiable this way (ValueError).
        params, constraints, loss, loss_scale, normals, inside, outside, max_steps: as in
            `fit_shape`.
        rtol, atol: solver tolerances (tighter than `fit_shape`'s: the gradient is exact only
            at the exact optimum).
        linear_solver: the lineax solver of the adjoint system H v = b (default `lx.SVD()`,
            minimum-norm for rank-deficient fits; `lx.QR()` is a full-rank alternative).

    Returns:
        The fitted geometry (same structure as `geometry`).  Solver failure is not reported
        here; use `fit_shape` for the diagnostics.
    """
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
        chamfer=False,
    )
    if _solvers.kind(solver if solver is not None else optx.LevenbergMarquardt(rtol, atol)) not in (
        "least_squares",
        "minimise",
    ):
        raise ValueError(
            "fit_parameters needs an optimistix least-squares solver or minimiser (implicit "
            f"adjoint), got {type(solver).__name__}"
        )
    config = dict(prep.config, linear_solver=lx.SVD() if linear_solver is None else linear_solver)
    if not isinstance(config["linear_solver"], lx.AbstractLinearSolver):
        raise ValueError(
            "linear_solver must be a lineax solver (e.g. lineax.SVD()), got "
            f"{type(linear_solver).__name__}"
        )
    return _fit_jit(config, prep.dyn)
