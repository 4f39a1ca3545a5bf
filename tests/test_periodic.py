"""Mixed periodicity and exact minimum images: PeriodicCell(pbc=...), radius graphs on
slabs and wires against brute force, and reused neighbour specs that must either be
complete or say `overflow`."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from opifex.geometry import PeriodicCell
from opifex.geometry.molecular import allocate_radius_graph, radius_graph


def _skewed(rng, d, strength=4, pbc=None):
    """(lattice, base): a near-orthonormal `base` times a random unimodular matrix with large
    entries acting on the periodic rows: the same lattice in a badly skewed basis, where
    rounding fractional coordinates fails."""
    pbc = (True,) * d if pbc is None else pbc
    axes = [k for k in range(d) if pbc[k]]
    while True:
        base = np.eye(d) + 0.2 * rng.normal(size=(d, d))
        u = np.eye(len(axes), dtype=int)
        if len(axes) > 1:
            u[0, 1:] = rng.integers(-strength, strength + 1, size=len(axes) - 1)
            u[-1, 0] = rng.integers(-strength + 1, strength)
        lat = base.copy()
        lat[axes] = u @ base[axes]
        if abs(np.linalg.det(lat)) > 0.2 and abs(round(np.linalg.det(u))) == 1:
            return lat, base


def _brute_image_lengths(base, pbc, v):
    """Shortest |v - n @ base| over integer n on the periodic axes, by enumeration in the
    near-orthonormal generating basis (an oracle independent of the cell's reduction).

    The rounded image has length <= R (half the longest diagonal of the periodic rows), and
    any shorter one differs from the rounding by |n_k| <= 1/2 + R / w_k: the reach used."""
    axes = [k for k in range(len(pbc)) if pbc[k]]
    b = base[axes]
    corners = np.asarray(list(itertools.product((-0.5, 0.5), repeat=len(axes)))) @ b
    radius = np.linalg.norm(corners, axis=1).max()
    widths = 1 / np.linalg.norm(np.linalg.pinv(b), axis=0)
    reach = np.floor(0.5 + radius / widths).astype(int) + 1
    n = np.asarray(list(itertools.product(*[range(-k, k + 1) for k in reach])), float)
    f = v @ np.linalg.pinv(b)  # coordinates of the projection onto the periodic span
    start = v - np.round(f) @ b
    return np.linalg.norm(start[:, None, :] - (n @ b)[None], axis=-1).min(axis=1)


@pytest.mark.parametrize("d", [2, 3])
def test_minimum_image_matches_brute_force_in_skewed_cells(d):
    rng = np.random.default_rng(10 + d)
    naive_failures = 0
    for trial in range(12):
        pbc = (True,) * d if trial % 2 else tuple(bool(b) for b in (trial // 2 + np.arange(d)) % 2)
        pbc = pbc if any(pbc) else (True,) * d
        lat, base = _skewed(rng, d, pbc=pbc)
        cell = PeriodicCell(lat, pbc=pbc)
        v = 4 * rng.normal(size=(400, d))
        img = np.asarray(cell.minimum_image(v))
        truth = _brute_image_lengths(base, pbc, v)
        np.testing.assert_allclose(np.linalg.norm(img, axis=-1), truth, rtol=1e-12, atol=1e-12)
        # the image is a lattice translate along periodic axes only
        n = np.linalg.solve(lat.T, (v - img).T).T
        np.testing.assert_allclose(n, np.round(n), atol=1e-9)
        assert np.all(np.round(n)[:, ~np.asarray(pbc)] == 0)
        # what rounding the fractional coordinates gives (the textbook shortcut) is often
        # longer: this test would catch a fallback to it
        f = np.linalg.solve(lat.T, v.T).T
        naive = v - (np.where(pbc, np.round(f), 0) @ lat)
        naive_failures += int(np.sum(np.linalg.norm(naive, axis=-1) > truth * (1 + 1e-9)))
    assert naive_failures > 100


def test_minimum_image_gradient_nan_and_jit():
    cell = PeriodicCell(jnp.asarray([[4.0, 0, 0], [2.5, 4, 0], [1, 1.5, 3.5]]))
    v = jnp.asarray([3.1, -2.2, 5.0])

    def f(lat, v):
        return jnp.sum(cell.with_lattice(lat).minimum_image(v) ** 2)

    g_lat, g_v = jax.grad(f, argnums=(0, 1))(cell.lattice_vectors, v)
    n = cell.image_coefficients(v)
    x = v - n @ cell.lattice_vectors
    np.testing.assert_allclose(g_v, 2 * x, rtol=1e-12)
    np.testing.assert_allclose(g_lat, -2 * jnp.outer(n, x), rtol=1e-12)
    assert np.all(np.isnan(np.asarray(cell.minimum_image(jnp.asarray([np.nan, 0.0, 0.0])))))
    # one compile for every lattice sharing the tables (with_lattice keeps them)
    traces = []

    @jax.jit
    def mic(c, v):
        traces.append(1)
        return c.minimum_image(v)

    for s in (1.0, 1.01, 0.99):
        mic(cell.with_lattice(s * cell.lattice_vectors), v)
    assert len(traces) == 1
    # a lattice first seen under jit uses its basis' {-1, 0, 1} combinations
    traced = jax.jit(lambda lat, v: PeriodicCell(lat).minimum_image(v))
    np.testing.assert_allclose(traced(cell.reduced().lattice_vectors, v), mic(cell, v))


def test_reduced_spans_the_same_lattice():
    rng = np.random.default_rng(3)
    lat, _ = _skewed(rng, 3, strength=6, pbc=(True, True, False))
    cell = PeriodicCell(lat, pbc=(True, True, False))
    red = cell.reduced()
    assert red.pbc == cell.pbc
    u = np.linalg.solve(np.asarray(cell.lattice_vectors).T, np.asarray(red.lattice_vectors).T).T
    np.testing.assert_allclose(u, np.round(u), atol=1e-9)
    assert abs(round(np.linalg.det(u))) == 1
    np.testing.assert_array_equal(np.asarray(red.lattice_vectors)[2], lat[2])  # open axis kept
    periodic = np.asarray(red.lattice_vectors)[:2]
    assert np.linalg.norm(periodic, axis=1).max() < np.linalg.norm(lat[:2], axis=1).max()
    v = 5 * rng.normal(size=(200, 3))
    np.testing.assert_allclose(
        np.linalg.norm(red.minimum_image(v), axis=-1),
        np.linalg.norm(cell.minimum_image(v), axis=-1),
        rtol=1e-12,
    )


def test_pbc_validation_and_wrapping():
    lat = np.diag([2.0, 3.0, 10.0])
    with pytest.raises(ValueError, match="open system"):
        PeriodicCell(lat, pbc=(False, False, False))
    with pytest.raises(ValueError, match="pbc must be"):
        PeriodicCell(lat, pbc=(True, False))
    with pytest.raises(ValueError, match="pbc must be"):
        PeriodicCell(lat, pbc="T T F")
    assert PeriodicCell(lat).pbc == (True, True, True)
    assert PeriodicCell(lat, pbc=np.array([1, 1, 0], bool)).pbc == (True, True, False)
    slab = PeriodicCell(lat, pbc=(True, True, False))
    x = jnp.asarray([[2.5, -1.0, 14.0], [-0.5, 3.0, -3.0]])
    w = slab.wrap_coordinates(x)
    np.testing.assert_allclose(w, [[0.5, 2.0, 14.0], [1.5, 0.0, -3.0]], atol=1e-12)
    np.testing.assert_array_equal(slab.wrap_coordinates(w), w)
    np.testing.assert_array_equal(slab.image_widths, [2.0, 3.0, np.inf])
    d = slab.minimum_image(jnp.asarray([1.5, 2.0, 9.0]))
    np.testing.assert_allclose(d, [-0.5, -1.0, 9.0], atol=1e-12)  # no image along z


# ------------------------------------------------------------------------ radius graphs


def _brute_edges(x, lat, pbc, cutoff):
    widths = 1 / np.linalg.norm(np.linalg.inv(lat).T, axis=1)
    frac = np.linalg.solve(lat.T, x.T).T
    spread = frac.max(axis=0) - frac.min(axis=0)  # the positions are not wrapped
    reach = [
        int(np.ceil(cutoff / w + s)) + 1 if p else 0
        for w, s, p in zip(widths, spread, pbc, strict=True)
    ]
    shifts = np.asarray(list(itertools.product(*[range(-k, k + 1) for k in reach])))
    disp = x[None, :, None, :] + (shifts @ lat)[None, None] - x[:, None, None, :]
    dist = np.linalg.norm(disp, axis=-1)
    i, j, s = np.nonzero(dist < cutoff)
    keep = (i != j) | np.any(shifts[s] != 0, axis=1)
    return {(a, b, *shifts[c]) for a, b, c in zip(i[keep], j[keep], s[keep], strict=True)}


def _edges(graph):
    m = np.asarray(graph.mask)
    s, r, k = (np.asarray(a)[m] for a in (graph.senders, graph.receivers, graph.shifts))
    return {(int(a), int(b), *map(int, c)) for a, b, c in zip(s, r, k, strict=True)}


@pytest.mark.parametrize("method", ["dense", "cells"])
def test_slab_and_wire_radius_graphs_match_brute_force(method):
    rng = np.random.default_rng(7)
    for pbc in [(True, True, False), (True, False, False), (False, True, True)]:
        lat = np.diag([8.5, 9.0, 20.0]) + 0.5 * rng.normal(size=(3, 3))
        n = 80
        # atoms in the lower half of the cell, some outside it along every axis
        x = rng.uniform(size=(n, 3)) @ lat * np.array([1.0, 1.0, 0.5]) + rng.normal(size=(n, 3))
        cell = PeriodicCell(lat, pbc=pbc)
        graph = radius_graph(x, 2.0, cell=cell, method=method)
        assert not bool(graph.overflow)
        truth = _brute_edges(x, lat, pbc, 2.0)
        assert _edges(graph) == truth
        assert len(truth) > 100
        # displacements are the real vectors, with zero shift along open axes
        m = np.asarray(graph.mask)
        assert np.all(np.asarray(graph.shifts)[m][:, ~np.asarray(pbc)] == 0)


def _complete_or_overflow(positions, cutoff, cell, spec):
    graph = radius_graph(positions, cutoff, cell=cell, spec=spec)
    lat = np.asarray(cell.lattice_vectors)
    truth = _brute_edges(np.asarray(positions), lat, cell.pbc, cutoff)
    complete = _edges(graph) == truth
    assert complete or bool(graph.overflow), (len(_edges(graph)), len(truth))
    return complete, bool(graph.overflow)


@pytest.mark.parametrize("method", ["dense", "cells"])
def test_reused_spec_is_complete_or_overflows(method):
    """Shrink, shear and longer cutoffs on a spec allocated for the original system."""
    rng = np.random.default_rng(11)
    lat = np.diag([7.0, 7.5, 8.0])
    x = rng.uniform(size=(90, 3)) @ lat
    outcomes = []
    for pbc in [(True, True, True), (True, True, False)]:
        cell = PeriodicCell(lat, pbc=pbc)
        spec = allocate_radius_graph(x, 2.2, cell=cell, method=method, capacity_factor=3.0)

        def on_device(x, c, lat, cell=cell, spec=spec):
            return radius_graph(x, c, cell=cell.with_lattice(lat), spec=spec)

        jitted = jax.jit(on_device)
        for scale in (1.0, 0.8, 0.5):
            shrunk = PeriodicCell(lat * scale, pbc)
            outcomes.append(_complete_or_overflow(x * scale, 2.2, shrunk, spec))
        for shear in (0.5, 3.0):
            shear_m = np.eye(3)
            shear_m[1, 0] = shear
            sheared = shear_m @ lat
            outcomes.append(_complete_or_overflow(x, 2.2, PeriodicCell(sheared, pbc), spec))
            # the same under jit with the lattice traced: the check is computed on device
            g = jitted(jnp.asarray(x), 2.2, jnp.asarray(sheared))
            assert bool(g.overflow) == outcomes[-1][1]
        for cutoff in (2.4, 5.0):
            outcomes.append(_complete_or_overflow(x, cutoff, cell, spec))
    complete = [c for c, _ in outcomes]
    overflow = [o for _, o in outcomes]
    assert any(overflow) and any(complete)  # both outcomes are exercised


def test_dense_spec_reports_a_cell_that_needs_more_images():
    """The case from the issue: a dense spec reused on a sheared cell used to drop edges
    with overflow False."""
    rng = np.random.default_rng(5)
    lat = np.diag([4.0, 4.0, 4.0])
    x = rng.uniform(size=(30, 3)) @ lat
    cell = PeriodicCell(lat)
    spec = allocate_radius_graph(x, 3.0, cell=cell, method="dense", capacity_factor=10.0)
    sheared = lat.copy()
    sheared[1, 0] = 8.0  # a strongly sheared basis: widths shrink, more images needed
    graph = radius_graph(x, 3.0, cell=PeriodicCell(sheared), spec=spec)
    truth = _brute_edges(x, sheared, (True,) * 3, 3.0)
    assert _edges(graph) != truth  # the spec really is too small ...
    assert bool(graph.overflow)  # ... and says so
    fresh = radius_graph(x, 3.0, cell=PeriodicCell(sheared))
    assert _edges(fresh) == truth and not bool(fresh.overflow)


def test_spec_pbc_must_match_the_cell():
    x = np.random.default_rng(0).uniform(size=(10, 3)) * 5
    lat = np.eye(3) * 5
    spec = allocate_radius_graph(x, 1.5, cell=PeriodicCell(lat))
    with pytest.raises(ValueError, match="different periodicity"):
        radius_graph(x, 1.5, cell=PeriodicCell(lat, pbc=(True, True, False)), spec=spec)


# ------------------------------------------------------------------ energies and relax


def _brute_lj(x, lat, pbc, rc):
    """Shifted LJ (epsilon = sigma = 1) summed over all images within rc, in numpy."""
    total = 0.0
    for i, j, *s in _brute_edges(x, lat, pbc, rc):
        r = np.linalg.norm(x[j] + np.asarray(s) @ lat - x[i])
        total += 0.5 * ((4 * (r**-12 - r**-6)) - 4 * (rc**-12 - rc**-6))
    return total


def test_slab_energy_with_and_without_graph_matches_brute_force():
    from fitting.energies import LennardJones

    rng = np.random.default_rng(2)
    lat = np.array([[6.2, 0.0, 0.0], [1.0, 6.0, 0.0], [0.3, 0.2, 3.0]])
    # a 2-layer-thick sheet whose periodic copies along c would sit within the cutoff
    x = rng.uniform(size=(24, 3)) @ np.diag([6.0, 6.0, 2.4]) + np.array([0.0, 0.0, 0.3])
    keep = np.ones(len(x), bool)
    for a in range(len(x)):  # no two atoms closer than 0.9 (bounded LJ terms)
        keep[a] = all(np.linalg.norm(x[a] - x[b]) > 0.9 for b in range(a) if keep[b])
    x = x[keep]
    slab = PeriodicCell(lat, pbc=(True, True, False))
    lj = LennardJones(epsilon=1.0, sigma=1.0, cutoff=2.5)
    truth = _brute_lj(x, lat, slab.pbc, 2.5)
    fully = _brute_lj(x, lat, (True,) * 3, 2.5)
    assert abs(truth - fully) > 0.3  # the open axis matters here
    with_graph = float(lj(jnp.asarray(x), slab, radius_graph(x, 2.5, cell=slab)))
    np.testing.assert_allclose(with_graph, truth, rtol=1e-12)
    # minimum-image pair sum (no graph): the open axis imposes no width condition
    np.testing.assert_allclose(float(lj(jnp.asarray(x), slab)), truth, rtol=1e-12)
    with pytest.raises(ValueError, match="periodic width"):
        lj(jnp.asarray(x), PeriodicCell(lat))  # fully periodic: c is too thin for MIC


def test_relax_cell_needs_a_fully_periodic_cell():
    from fitting import relax
    from fitting.energies import LennardJones
    from opifex.geometry import MolecularGeometry

    mol = MolecularGeometry(("Ar",) * 2, jnp.asarray([[0.0, 0.0, 0.0], [1.1, 0.0, 0.0]]))
    slab = PeriodicCell(4.0 * jnp.eye(3), pbc=(True, True, False))
    with pytest.raises(ValueError, match="fully periodic"):
        relax(mol, LennardJones(cutoff=1.9), cell=slab, relax_cell=True)
