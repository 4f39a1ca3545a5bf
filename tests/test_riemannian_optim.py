"""Riemannian SGD / Adam as optax transformations: fixed points against independent truths."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
import scipy.optimize
from conftest import tree_allclose

from opifex.geometry.manifolds import (
    AbstractManifold,
    EuclideanManifold,
    HyperbolicManifold,
    SphericalManifold,
    riemannian_adam,
    riemannian_sgd,
)

SPHERE = SphericalManifold(dim=2)


def run(opt, loss, params, steps, manifolds):
    """The standard optax loop under one `lax.scan`; also returns the worst constraint
    violation of every manifold leaf over all iterates."""

    def step(carry, _):
        p, state = carry
        grads = jax.grad(loss)(p)
        updates, state = opt.update(grads, state, p)
        p = optax.apply_updates(p, updates)
        ms, treedef = jax.tree_util.tree_flatten(
            manifolds, is_leaf=lambda m: m is None or isinstance(m, AbstractManifold)
        )
        xs = treedef.flatten_up_to(p)
        viol = [
            jnp.max(m.constraint_violation(x)) for m, x in zip(ms, xs, strict=True) if m is not None
        ]
        return (p, state), jnp.max(jnp.stack(viol)) if viol else jnp.zeros(())

    @jax.jit
    def go(params):
        (p, _), viol = jax.lax.scan(step, (params, opt.init(params)), None, length=steps)
        return p, jnp.max(viol)

    return go(params)


def np_arc(x, y):
    return 2 * np.arctan2(np.linalg.norm(x - y, axis=-1), np.linalg.norm(x + y, axis=-1))


def cluster(key, n, centre, spread):
    """Points scattered about `centre` on the unit sphere."""
    v = SPHERE.random_tangent(jnp.broadcast_to(centre, (n, 3)), key, scale=spread)
    return SPHERE.exp(jnp.broadcast_to(centre, (n, 3)), v)


def karcher_truth(pts):
    """Minimiser of sum_i arc(x, p_i)^2 by scipy over spherical angles (independent code)."""

    def f(ang):
        t, p = ang
        x = np.array([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)])
        return np.sum(np_arc(x[None], pts) ** 2)

    m = pts.mean(0)
    m /= np.linalg.norm(m)
    x0 = [np.arccos(m[2]), np.arctan2(m[1], m[0])]
    res = scipy.optimize.minimize(
        f, x0, method="Nelder-Mead", options={"xatol": 1e-12, "fatol": 1e-16}
    )
    t, p = res.x
    return np.array([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)])


@pytest.mark.parametrize(
    "make",
    [
        lambda m: riemannian_sgd(0.1, m),
        lambda m: riemannian_sgd(0.05, m, momentum=0.5),
        lambda m: riemannian_adam(0.05, m),
        lambda m: riemannian_sgd(0.1, m, retraction=True),
    ],
    ids=["sgd", "sgd-momentum", "adam", "sgd-retraction"],
)
def test_karcher_mean_on_the_sphere(make):
    pts = cluster(jax.random.PRNGKey(1), 12, jnp.array([0.0, 0.6, 0.8]), 0.3)
    truth = karcher_truth(np.asarray(pts))

    def loss(x):
        return 0.5 * jnp.mean(SPHERE.distance(x, pts) ** 2)

    x0 = SPHERE.project_point(jnp.array([1.0, 0.0, 0.2]))
    x, viol = run(make(SPHERE), loss, x0, 400, SPHERE)
    assert float(viol) < 1e-12
    assert np_arc(np.asarray(x), truth) < 1e-6  # Nelder-Mead's own accuracy
    # the Riemannian gradient (mean of logs) vanishes at the result
    assert float(jnp.linalg.norm(jnp.mean(SPHERE.log(x, pts), 0))) < 1e-7


def test_karcher_mean_of_a_symmetric_configuration():
    # points exp_mu(+-a e1), exp_mu(+-a e2): by symmetry the mean is mu itself
    mu = SPHERE.project_point(jnp.array([0.3, -0.4, 0.9]))
    e = SPHERE.tangent_basis(mu)
    pts = SPHERE.exp(mu, 0.7 * jnp.concatenate([e, -e]))

    def loss(x):
        return 0.5 * jnp.sum(SPHERE.distance(x, pts) ** 2)

    x, viol = run(riemannian_adam(0.02, SPHERE), loss, jnp.array([0.0, 0.0, 1.0]), 600, SPHERE)
    np.testing.assert_allclose(x, mu, atol=1e-9)
    assert float(viol) < 1e-12


@pytest.mark.parametrize("opt", ["sgd", "adam"])
def test_leading_eigenvector_by_rayleigh_quotient(opt):
    rng = np.random.default_rng(0)
    q, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    a = q @ np.diag([3.0, 2.0, 1.5, 1.0, 0.5, -1.0]) @ q.T  # gap 1 at the top
    w, vecs = np.linalg.eigh(a)
    top = vecs[:, -1]
    s = SphericalManifold(dim=5)
    aj = jnp.asarray(a)

    def loss(x):
        return -x @ aj @ x

    tx = riemannian_sgd(0.1, s, momentum=0.3) if opt == "sgd" else riemannian_adam(0.05, s)
    x0 = s.project_point(jnp.ones(6))
    x, viol = run(tx, loss, x0, 500, s)
    assert float(viol) < 1e-12
    assert abs(abs(float(x @ top)) - 1.0) < 1e-10
    np.testing.assert_allclose(float(x @ aj @ x), w[-1], rtol=1e-12)


def test_product_manifold():
    ball = HyperbolicManifold(dim=2, curvature=-0.5)
    manifolds = {"dirs": SPHERE, "shift": None, "anchor": ball, "flat": EuclideanManifold(dim=3)}
    targets = {
        "dirs": SPHERE.project_point(jnp.array([[1.0, 2.0, 2.0], [0.0, -1.0, 0.5], [3.0, 0, -1]])),
        "shift": jnp.array([0.5, -2.0]),
        "anchor": jnp.array([0.4, -0.9]),
        "flat": jnp.array([1.0, 2.0, 3.0]),
    }

    def loss(p):
        return (
            jnp.sum(SPHERE.distance(p["dirs"], targets["dirs"]) ** 2)
            + jnp.sum((p["shift"] - targets["shift"]) ** 2)
            + ball.distance(p["anchor"], targets["anchor"]) ** 2
            + jnp.sum(EuclideanManifold(dim=3).distance(p["flat"], targets["flat"]) ** 2)
        )

    params = {
        "dirs": SPHERE.project_point(jnp.array([[0.0, 0.0, 1.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0]])),
        "shift": jnp.zeros(2),
        "anchor": jnp.array([-0.3, 0.2]),
        "flat": jnp.zeros(3),
    }
    for tx in (riemannian_adam(0.05, manifolds), riemannian_sgd(0.2, manifolds, momentum=0.5)):
        p, viol = run(tx, loss, params, 800, manifolds)
        assert float(viol) < 1e-12
        assert tree_allclose(p, targets, rtol=1e-8, atol=1e-8)


@pytest.mark.parametrize("c", [1.0, 2.0])
def test_frechet_mean_in_the_poincare_ball(c):
    ball = HyperbolicManifold(dim=2, curvature=-c)
    # Mobius translation x -> mu (+) x is an isometry, so the mean of mu (+) s_i for a
    # configuration s_i symmetric about 0 is mu (Ungar 2008, Ch. 3)
    mu = jnp.array([0.35, -0.2]) / np.sqrt(c)
    s = jnp.array([[0.5, 0.1], [-0.5, -0.1], [0.05, -0.4], [-0.05, 0.4]]) / np.sqrt(c)
    pts = jax.vmap(ball._mobius_add, in_axes=(None, 0))(mu, s)

    def loss(x):
        return 0.5 * jnp.sum(ball.distance(x, pts) ** 2)

    for tx in (riemannian_sgd(0.1, ball), riemannian_adam(0.02, ball)):
        x, viol = run(tx, loss, jnp.zeros(2), 800, ball)
        np.testing.assert_allclose(x, mu, atol=1e-9)
        assert float(viol) == 0.0

    # a random cluster: compare with scipy minimising the independent arccosh formula
    rng = np.random.default_rng(3)
    pts = 0.6 * rng.uniform(-1, 1, size=(7, 2)) / np.sqrt(c)

    def np_loss(x):
        z = 2 * c * np.sum((x - pts) ** 2, -1) / ((1 - c * x @ x) * (1 - c * np.sum(pts**2, -1)))
        return 0.5 * np.sum(np.arccosh(1 + z) ** 2) / c

    truth = scipy.optimize.minimize(np_loss, pts.mean(0), method="BFGS", options={"gtol": 1e-12}).x
    pj = jnp.asarray(pts)
    x, _ = run(
        riemannian_adam(0.02, ball),
        lambda x: 0.5 * jnp.sum(ball.distance(x, pj) ** 2),
        jnp.zeros(2),
        1500,
        ball,
    )
    np.testing.assert_allclose(x, truth, atol=1e-7)


def test_first_steps_match_hand_written_updates():
    # SGD: x1 = exp_x0(-lr rgrad); Adam's first step has Riemannian length lr (m_hat = g,
    # v_hat = |g|^2); the momentum is the parallel transport of the previous direction.
    ball = HyperbolicManifold(dim=3)
    for m, x0 in (
        (SPHERE, SPHERE.project_point(jnp.array([1.0, 2.0, 3.0]))),
        (ball, jnp.array([0.2, 0.5, -0.3])),
    ):
        g = jnp.array([0.3, -1.0, 0.7])
        rg = m.egrad_to_rgrad(x0, g)
        tx = riemannian_sgd(0.1, m)
        u, _ = tx.update(g, tx.init(x0), x0)
        np.testing.assert_allclose(x0 + u, m.exp(x0, -0.1 * rg), atol=1e-15)
        tx = riemannian_adam(0.01, m, eps=0.0)
        u, state = tx.update(g, tx.init(x0), x0)
        x1 = x0 + u
        np.testing.assert_allclose(m.distance(x0, x1), 0.01, rtol=1e-12)
        np.testing.assert_allclose(state.mu, m.parallel_transport(x0, x1, 0.1 * rg), atol=1e-15)
        np.testing.assert_allclose(state.nu, 0.001 * m.inner(x0, rg, rg), rtol=1e-14)


def test_euclidean_leaves_match_optax():
    params = {"a": jnp.array([1.0, -2.0, 0.5]), "b": jnp.array([[0.3, 0.1], [2.0, -1.0]])}
    manifolds = {"a": None, "b": None}

    def loss(p):
        return jnp.sum(jnp.sin(p["a"]) ** 2) + jnp.sum(jnp.log1p(p["b"] ** 2))

    pairs = [
        (riemannian_sgd(0.1, manifolds, momentum=0.9), optax.sgd(0.1, momentum=0.9)),
        (riemannian_adam(0.01, manifolds), optax.adam(0.01)),
        (riemannian_adam(0.01, manifolds, amsgrad=True), optax.amsgrad(0.01)),
        (
            riemannian_sgd(optax.linear_schedule(0.1, 0.0, 20), manifolds),
            optax.sgd(optax.linear_schedule(0.1, 0.0, 20)),
        ),
    ]
    for ours, ref in pairs:
        p, _ = run(ours, loss, params, 30, manifolds)
        q, _ = run(ref, loss, params, 30, manifolds)
        assert tree_allclose(p, q, rtol=1e-12, atol=1e-14)


def test_float32_params_stay_float32():
    x0 = SPHERE.project_point(jnp.array([1.0, 2.0, 2.0], jnp.float32))
    target = jnp.array([0.0, 0.0, 1.0], jnp.float32)
    tx = riemannian_adam(0.05, SPHERE)
    x, viol = run(tx, lambda x: SPHERE.distance(x, target) ** 2, x0, 300, SPHERE)
    assert x.dtype == jnp.float32
    assert float(viol) < 1e-6
    np.testing.assert_allclose(x, target, atol=1e-3)


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: riemannian_sgd(0.1, SPHERE, momentum=1.0), "momentum must be"),
        (lambda: riemannian_adam(0.1, SPHERE, b1=1.5), "b1 must be"),
        (lambda: riemannian_adam(0.1, SPHERE, b2=-0.1), "b2 must be"),
        (lambda: riemannian_adam(0.1, SPHERE, eps=-1.0), "eps must be"),
        (lambda: riemannian_sgd(0.1, {"a": SPHERE}).init({"b": jnp.ones(3)}), "pytree structure"),
        (lambda: riemannian_sgd(0.1, SPHERE).init(jnp.ones(4)), "last axis must be 3"),
        (lambda: riemannian_adam(0.1, {"a": "sphere"}).init({"a": jnp.ones(3)}), "leaves are"),
        (
            lambda: riemannian_sgd(0.1, SPHERE).update(
                jnp.ones(3), riemannian_sgd(0.1, SPHERE).init(jnp.ones(3))
            ),
            "needs params",
        ),
    ],
)
def test_bad_configuration_raises(make, match):
    with pytest.raises(ValueError, match=match):
        make()
