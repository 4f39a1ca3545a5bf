"""radius_graph: exact pair sets against brute force over all images (skewed cells, cutoffs
beyond half the cell width), cell lists == dense, jit with static specs, overflow as data,
and gradients with respect to positions and lattice."""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from opifex.geometry import PeriodicCell, allocate_radius_graph, radius_graph

SKEWED = np.array([[4.0, 0.0, 0.0], [2.5, 4.0, 0.0], [1.0, 1.5, 3.5]])


def _edges(g):
    m = np.asarray(g.mask)
    s, r, k = np.asarray(g.senders)[m], np.asarray(g.receivers)[m], np.asarray(g.shifts)[m]
    return {(int(a), int(b), tuple(int(x) for x in kk)) for a, b, kk in zip(s, r, k, strict=True)}


def _brute(pos, lat, cutoff, reach):
    out = set()
    d = pos.shape[1]
    images = (
        list(itertools.product(range(-reach, reach + 1), repeat=d))
        if lat is not None
        else [(0,) * d]
    )
    for i, j in itertools.product(range(len(pos)), repeat=2):
        for s in images:
            if i == j and not any(s):
                continue
            v = pos[j] - pos[i] + (np.array(s) @ lat if lat is not None else 0)
            if np.linalg.norm(v) < cutoff:
                out.add((i, j, tuple(s)))
    return out


@pytest.mark.parametrize("cutoff", [1.5, 2.9, 5.0])
def test_skewed_cell_all_images_against_brute_force(cutoff):
    cell = PeriodicCell(jnp.asarray(SKEWED))
    widths = np.asarray(cell.perpendicular_widths)
    rng = np.random.default_rng(0)
    pos = rng.uniform(-1.0, 2.0, (16, 3)) @ SKEWED  # deliberately not wrapped
    g = radius_graph(jnp.asarray(pos), cutoff, cell=cell)
    reach = int(np.ceil(cutoff / widths.min())) + 3
    truth = _brute(pos, SKEWED, cutoff, reach)
    assert _edges(g) == truth
    assert int(g.n_edges) == len(truth) and not bool(g.overflow)
    if cutoff > widths.max() / 2:
        # several images of the same pair appear
        pairs = [(i, j) for i, j, _ in truth]
        assert len(pairs) > len(set(pairs))
    m = np.asarray(g.mask)
    disp = (
        pos[np.asarray(g.receivers)[m]]
        - pos[np.asarray(g.senders)[m]]
        + np.asarray(g.shifts)[m] @ SKEWED
    )
    np.testing.assert_allclose(np.asarray(g.displacements)[m], disp, atol=1e-12)
    np.testing.assert_allclose(np.asarray(g.distances)[m], np.linalg.norm(disp, axis=1), atol=1e-12)
    assert np.all(np.asarray(g.distances)[m] < cutoff)


def test_open_system_and_2d_against_brute_force():
    rng = np.random.default_rng(1)
    pos = rng.uniform(0, 4, (40, 3))
    assert _edges(radius_graph(jnp.asarray(pos), 1.1)) == _brute(pos, None, 1.1, 0)
    cell2 = PeriodicCell(jnp.array([[3.0, 0.0], [1.2, 2.5]]))
    pos2 = rng.uniform(0, 1, (12, 2)) @ np.array([[3.0, 0.0], [1.2, 2.5]])
    g = radius_graph(jnp.asarray(pos2), 2.0, cell=cell2)
    assert _edges(g) == _brute(pos2, np.array([[3.0, 0.0], [1.2, 2.5]]), 2.0, 4)


@pytest.mark.parametrize("periodic", [True, False])
def test_cell_lists_equal_dense(periodic):
    rng = np.random.default_rng(2)
    lat = np.array([[12.0, 0, 0], [5.0, 11.0, 0], [2.0, -3.0, 10.0]])
    cell = PeriodicCell(jnp.asarray(lat)) if periodic else None
    pos = jnp.asarray(
        rng.uniform(-0.5, 1.5, (700, 3)) @ lat if periodic else rng.uniform(0, 10, (700, 3))
    )
    spec = allocate_radius_graph(pos, 2.0, cell=cell)
    assert spec.method == "cells"
    cells = radius_graph(pos, 2.0, cell=cell, spec=spec)
    dense = radius_graph(pos, 2.0, cell=cell, method="dense")
    assert _edges(cells) == _edges(dense) and not bool(cells.overflow)
    # each undirected pair appears in both directions with opposite shifts
    e = _edges(dense)
    assert all((j, i, tuple(-x for x in s)) in e for i, j, s in e)


def test_jit_reuses_spec_and_reports_overflow():
    rng = np.random.default_rng(3)
    pos = jnp.asarray(rng.uniform(0, 10, (500, 3)))
    spec = allocate_radius_graph(pos, 1.5, capacity_factor=1.5)
    f = jax.jit(lambda p: radius_graph(p, 1.5, spec=spec))
    g1 = f(pos)
    g2 = f(pos + 0.01)
    assert not bool(g1.overflow) and not bool(g2.overflow)
    assert f._cache_size() == 1
    # compressing the cloud: more edges than capacity and bins thinner than the cutoff
    g3 = f(0.5 * pos)
    assert bool(g3.overflow)
    small = spec._replace(capacity=10)
    assert bool(radius_graph(pos, 1.5, spec=small).overflow)
    # a shrinking periodic cell is detected too
    cell = PeriodicCell(10.0 * jnp.eye(3))
    pspec = allocate_radius_graph(pos, 1.5, cell=cell)
    assert pspec.method == "cells"
    shrunk = radius_graph(pos, 1.5, cell=PeriodicCell(6.0 * jnp.eye(3)), spec=pspec)
    assert bool(shrunk.overflow)


def test_gradients_with_respect_to_positions_and_lattice():
    rng = np.random.default_rng(4)
    lat0 = SKEWED
    pos0 = rng.uniform(0, 1, (10, 3)) @ lat0
    spec = allocate_radius_graph(jnp.asarray(pos0), 3.0, cell=PeriodicCell(jnp.asarray(lat0)))

    def energy(pos, lat):
        g = radius_graph(pos, 3.0, cell=PeriodicCell(lat), spec=spec)
        return jnp.sum(jnp.where(g.mask, (g.distances - 3.0) ** 2, 0.0))

    # jitted: one compilation of the gradient instead of one per forward and transposed piece
    gp, gl = jax.jit(jax.grad(energy, argnums=(0, 1)))(jnp.asarray(pos0), jnp.asarray(lat0))
    assert np.all(np.isfinite(gp)) and np.all(np.isfinite(gl))
    h = 1e-6
    for arr, grad, which in [(pos0, gp, 0), (lat0, gl, 1)]:
        for idx in [(0, 0), (2, 1), (1, 1)]:
            e = np.zeros_like(arr)
            e[idx] = h
            args_p = [jnp.asarray(pos0), jnp.asarray(lat0)]
            args_m = [jnp.asarray(pos0), jnp.asarray(lat0)]
            args_p[which] = jnp.asarray(arr + e)
            args_m[which] = jnp.asarray(arr - e)
            fd = (energy(*args_p) - energy(*args_m)) / (2 * h)
            np.testing.assert_allclose(grad[idx], fd, rtol=1e-6, atol=1e-8)


def test_bad_input():
    pos = jnp.zeros((4, 3))
    with pytest.raises(ValueError, match=r"positions must have shape \(n, 3\)"):
        radius_graph(jnp.zeros((4, 4)), 1.0)
    with pytest.raises(ValueError, match="cutoff must be positive"):
        radius_graph(pos, 0.0)
    with pytest.raises(ValueError, match="cell must be a PeriodicCell"):
        radius_graph(pos, 1.0, cell=jnp.eye(3))
    with pytest.raises(ValueError, match="method must be"):
        radius_graph(pos, 1.0, method="kd")
    with pytest.raises(ValueError, match="at least 3 bins per periodic axis"):
        allocate_radius_graph(pos, 2.0, cell=PeriodicCell(5.0 * jnp.eye(3)), method="cells")
    spec = allocate_radius_graph(pos, 1.0)
    with pytest.raises(ValueError, match="different periodicity"):
        radius_graph(pos, 1.0, cell=PeriodicCell(5.0 * jnp.eye(3)), spec=spec)
