"""Poisson problem on a CSG domain with tagged boundaries, solved two ways.

Domain: the guide's slotted annulus (unit disk minus a disk of radius 0.5 minus a vertical
slot), with its boundary parts named by tags that survive the CSG operations:
"wall" (outer circle), "hole" (inner circle) and "symmetry" (the slot's edges).

Problem: -Laplace(u) = f with the manufactured solution u* = x^2 - y^2 + x y + 0.5 (x^2 + y^2),
so f = -2; Dirichlet u = u* on "wall" and "symmetry", Neumann du/dn = grad(u*) . n on "hole".

1. Collocation least squares in a polynomial basis (degree <= 4): the residuals are linear in
   the coefficients, so one `lstsq` solves the problem; u* lies in the basis, so the error is
   at rounding level.  This checks the problem set-up end to end.
2. A physics-informed network (an MLP trained with optax Adam on `PDEProblem.loss`), the way a
   PINN user would, reporting the relative L2 error against u* on fresh interior points.

Run: python examples/poisson_tagged_domain.py [--steps 3000]
"""

from __future__ import annotations

import argparse
import itertools
import time

import jax
import jax.numpy as jnp
import optax

from opifex.core import DirichletBC, NeumannBC, PDEProblem
from opifex.geometry import Circle, Rectangle, tag

jax.config.update("jax_enable_x64", True)


def exact(x):
    return x[0] ** 2 - x[1] ** 2 + x[0] * x[1] + 0.5 * (x[0] ** 2 + x[1] ** 2)


def exact_flux_on_hole(x):
    # the domain's outward normal on the hole points to the centre: n = -x / |x|
    n = -x / jnp.linalg.norm(x)
    return jnp.dot(jax.grad(exact)(x), n)


def build_problem() -> PDEProblem:
    c = jnp.array([0.0, 0.0])
    outer = tag(Circle(center=c, radius=1.0), "wall")
    hole = tag(Circle(center=c, radius=0.5), "hole")
    slot = tag(Rectangle(center=c, width=0.2, height=1.5), "symmetry")
    domain = outer - hole - slot

    def poisson(x, u, d):
        return -d["laplacian"] - (-2.0)

    return PDEProblem(
        geometry=domain,
        equation=poisson,
        boundary_conditions=[
            DirichletBC(boundary="wall", value=exact),
            DirichletBC(boundary="symmetry", value=exact),
            NeumannBC(boundary="hole", value=exact_flux_on_hole),
        ],
    )


def least_squares(problem: PDEProblem, key) -> float:
    powers = [(i, j) for i, j in itertools.product(range(5), repeat=2) if i + j <= 4]

    def u_of(coef):
        return lambda x: sum(
            c * x[0] ** i * x[1] ** j for c, (i, j) in zip(coef, powers, strict=True)
        )

    # every residual is affine in the coefficients: its Jacobian at 0 is the system matrix
    def residuals(coef):
        r_pde = problem.residual(u_of(coef), problem.generate_collocation_points(400, key))
        r_bc = problem.boundary_residuals(u_of(coef), 200, key)
        return jnp.concatenate([r_pde, *r_bc])

    zero = jnp.zeros(len(powers))
    a = jax.jit(jax.jacfwd(residuals))(zero)
    coef = jnp.linalg.lstsq(a, -jax.jit(residuals)(zero))[0]
    test = problem.generate_collocation_points(2000, jax.random.fold_in(key, 1))
    err = jax.vmap(u_of(coef))(test) - jax.vmap(exact)(test)
    return float(jnp.max(jnp.abs(err)))


def pinn(problem: PDEProblem, key, steps: int) -> float:
    sizes = [2, 32, 32, 1]
    keys = jax.random.split(key, len(sizes))
    params = [
        (jax.random.normal(k, (m, n)) * jnp.sqrt(2.0 / m), jnp.zeros(n))
        for k, m, n in zip(keys, sizes[:-1], sizes[1:], strict=False)
    ]

    def net(params, x):
        h = x
        for w, b in params[:-1]:
            h = jnp.tanh(h @ w + b)
        w, b = params[-1]
        return (h @ w + b)[0]

    opt = optax.adam(optax.cosine_decay_schedule(3e-3, steps))
    state = opt.init(params)

    @jax.jit
    def step(params, state, k):
        loss, g = jax.value_and_grad(
            lambda p: problem.loss(lambda x: net(p, x), k, n_interior=256, n_boundary=128)
        )(params)
        updates, state = opt.update(g, state, params)
        return optax.apply_updates(params, updates), state, loss

    t0 = time.perf_counter()
    for i in range(steps):
        params, state, loss = step(params, state, jax.random.fold_in(key, i))
        if i % max(steps // 10, 1) == 0 or i == steps - 1:
            print(f"  step {i:5d}  loss {float(loss):.3e}  ({time.perf_counter() - t0:.1f} s)")
    test = problem.generate_collocation_points(2000, jax.random.fold_in(key, 10**6))
    u = jax.vmap(lambda x: net(params, x))(test)
    ref = jax.vmap(exact)(test)
    return float(jnp.linalg.norm(u - ref) / jnp.linalg.norm(ref))


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000, help="PINN training steps")
    args = parser.parse_args(argv)
    problem = build_problem()
    key = jax.random.PRNGKey(0)
    for bc in problem.boundary_conditions:
        s = problem.sample_boundary(bc, 2000, key)
        print(f"boundary {bc.boundary!r}: measure {float(s.weights.sum()):.4f}")
    ls_err = least_squares(problem, key)
    print(f"least squares in the degree-4 polynomial basis: max error {ls_err:.2e}")
    pinn_err = pinn(problem, key, args.steps) if args.steps > 0 else float("nan")
    print(f"PINN ({args.steps} Adam steps): relative L2 error {pinn_err:.2e}")
    return {"least_squares_max_error": ls_err, "pinn_relative_l2": pinn_err}


if __name__ == "__main__":
    main()
