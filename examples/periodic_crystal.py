"""Neighbour lists and lattice energies of a rattled fcc crystal in a skewed periodic cell.

Crystal: face-centred cubic argon-like atoms (Lennard-Jones, epsilon = sigma = 1) at the
nearest-neighbour distance r_nn = 2^(1/6) sigma, in the primitive fcc cell (lattice vectors
a/2 (0, 1, 1), a/2 (1, 0, 1), a/2 (1, 1, 0), a = sqrt(2) r_nn: every angle 60 degrees, the
skewed cell a cubic-box code cannot hold) repeated k x k x k times.
Checks, each against a truth computed independently:

1. Shells of the perfect crystal: with a cutoff of 1.9 r_nn every atom has 12 neighbours at
   r_nn, 6 at sqrt(2) r_nn and 24 at sqrt(3) r_nn (the fcc coordination shells; Kittel,
   Introduction to Solid State Physics, 8th ed., Table 1.3 gives the first two), whatever
   the cell's size, since the search sums every periodic image.
2. The rattled crystal (Gaussian displacements of 0.03 r_nn): `radius_graph` against a
   brute-force search over every image n in [-N, N]^3 with N large enough for the cutoff
   (numpy, O(n^2 (2N + 1)^3)): the same number of edges and the same sorted distances.
   With ASE installed, its `neighbor_list` on the same cell is compared too, and both are
   timed.
3. The energy per atom of the perfect crystal with the truncated-and-shifted potential
   (cutoff 2.5 sigma): `fitting.energies.LennardJones` on the radius graph against the shell
   sum E / N = (1/2) sum_shells z_k (u(r_k) - u(r_c)) over the shells inside the cutoff.
   Its forces are zero by symmetry (every atom is a centre of inversion); the rattled
   crystal's forces equal minus central finite differences of the energy.

Writes OUT/results.json atomically.

Run: python examples/periodic_crystal.py [--fast] [--out periodic_crystal_out]
"""

from __future__ import annotations

import argparse
import itertools
import pathlib
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from fitting.energies import LennardJones, forces
from opifex.geometry import PeriodicCell, radius_graph
from opifex.geometry.molecular import allocate_radius_graph

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))  # the examples' helpers
from _results import write_json

jax.config.update("jax_enable_x64", True)

SETTINGS = {"fast": {"repeat": 2}, "full": {"repeat": 4}}
R_NN = 2 ** (1 / 6)  # sigma = 1
LJ_CUTOFF = 2.5


def crystal(k: int, rattle: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(positions (k^3, 3), lattice (3, 3)) of k x k x k primitive fcc cells."""
    a = np.sqrt(2.0) * R_NN
    prim = 0.5 * a * np.array([[0.0, 1.0, 1.0], [1.0, 0.0, 1.0], [1.0, 1.0, 0.0]])
    grid = np.array(list(itertools.product(range(k), repeat=3)), float)
    x = grid @ prim
    x = x + rattle * R_NN * np.random.default_rng(seed).normal(size=x.shape)
    return x, k * prim


def brute_force_distances(x: np.ndarray, lattice: np.ndarray, cutoff: float) -> np.ndarray:
    """Sorted distances of every ordered pair (i, j, image) closer than `cutoff`."""
    widths = 1.0 / np.linalg.norm(np.linalg.inv(lattice).T, axis=1)
    n_img = int(np.ceil(cutoff / widths.min())) + 1
    out = []
    for shift in itertools.product(range(-n_img, n_img + 1), repeat=3):
        d = x[None, :, :] + np.asarray(shift, float) @ lattice - x[:, None, :]
        r = np.linalg.norm(d, axis=-1)
        keep = (r < cutoff) & (r > 0)  # r = 0 only for i = j without a shift
        out.append(r[keep])
    return np.sort(np.concatenate(out))


def lj_shifted(r: float, rc: float) -> float:
    u = lambda t: 4.0 * (t**-12 - t**-6)  # noqa: E731
    return u(r) - u(rc)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fast", action="store_true", help="2 x 2 x 2 cells (8 atoms)")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("periodic_crystal_out"))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    k = SETTINGS["fast" if args.fast else "full"]["repeat"]
    args.out.mkdir(parents=True, exist_ok=True)

    # 1. shells of the perfect crystal
    x, lattice = crystal(k, 0.0, args.seed)
    cell = PeriodicCell(jnp.asarray(lattice))
    t0 = time.perf_counter()
    g = radius_graph(jnp.asarray(x), 1.9 * R_NN, cell=cell)
    jax.block_until_ready(g.distances)
    first = time.perf_counter() - t0  # sizing on the host, compilation and the search
    r = np.asarray(g.distances)[np.asarray(g.mask)] / R_NN
    shells = {name: int(np.sum(np.abs(r - v) < 1e-9)) for name, v in
              (("1", 1.0), ("sqrt2", np.sqrt(2)), ("sqrt3", np.sqrt(3)))}  # fmt: skip
    n = x.shape[0]
    per_atom = {s: c / n for s, c in shells.items()}
    print(f"fcc, {n} atoms in a 60-degree cell: neighbours per atom by shell {per_atom} "
          f"(truth 12, 6, 24), all {int(g.n_edges)} edges in a shell: "
          f"{sum(shells.values()) == int(g.n_edges)}")  # fmt: skip

    # 2. the rattled crystal against brute force (and ASE when installed)
    xr, _ = crystal(k, 0.03, args.seed)
    # the fast path for repeated searches: a spec sized once on the host, then one jitted
    # search (radius_graph without a spec sizes on the host at every call)
    spec = allocate_radius_graph(jnp.asarray(xr), 1.9 * R_NN, cell=cell)
    search = jax.jit(lambda p: radius_graph(p, 1.9 * R_NN, cell=cell, spec=spec))
    gr = jax.block_until_ready(search(jnp.asarray(xr)))
    t0 = time.perf_counter()
    for _ in range(10):
        gr = jax.block_until_ready(search(jnp.asarray(xr)))
    ours = (time.perf_counter() - t0) / 10
    mine = np.sort(np.asarray(gr.distances)[np.asarray(gr.mask)])
    truth = brute_force_distances(xr, lattice, 1.9 * R_NN)
    same = mine.shape == truth.shape and bool(np.allclose(mine, truth, rtol=0, atol=1e-12))
    print(
        f"rattled: {mine.size} edges (brute force over images {truth.size}), same distances "
        f"to 1e-12: {same}; jitted radius_graph {ours * 1e3:.3f} ms per search (step 1's "
        f"first call, sizing and compiling: {first:.2f} s)"
    )
    ase_row = None
    try:
        import ase
        from ase.neighborlist import neighbor_list
    except ImportError:
        print("ASE not installed: its neighbour list is not compared")
    else:
        atoms = ase.Atoms("Ar" * n, positions=xr, cell=lattice, pbc=True)
        t0 = time.perf_counter()
        for _ in range(10):
            d_ase = np.sort(neighbor_list("d", atoms, 1.9 * R_NN))
        t_ase = (time.perf_counter() - t0) / 10
        ase_same = d_ase.shape == truth.shape and bool(np.allclose(d_ase, truth, atol=1e-12))
        ase_row = {"edges": int(d_ase.size), "same_as_brute_force": ase_same, "time_s": t_ase}
        print(
            f"ASE neighbor_list: {d_ase.size} edges, same as brute force: {ase_same}; "
            f"{t_ase * 1e3:.3f} ms per search, {t_ase / ours:.1f} x ours"
        )

    # 3. energy per atom of the perfect crystal against the shell sum; forces
    lj = LennardJones(cutoff=LJ_CUTOFF)
    ge = radius_graph(jnp.asarray(x), LJ_CUTOFF, cell=cell)
    e_atom = float(lj(jnp.asarray(x), cell, ge)) / n
    shell_r = R_NN * np.sqrt(np.array([1.0, 2.0, 3.0, 4.0, 5.0]))  # fcc shells up to 2.5
    shell_z = np.array([12, 6, 24, 12, 24])
    inside = shell_r < LJ_CUTOFF
    e_shells = 0.5 * float(np.sum(shell_z[inside] * [lj_shifted(v, LJ_CUTOFF) for v in
                                                     shell_r[inside]]))  # fmt: skip
    f_perfect = float(np.max(np.abs(np.asarray(forces(lj, jnp.asarray(x), cell, ge)))))
    print(
        f"energy per atom {e_atom:.12f} (shell sum {e_shells:.12f}, error "
        f"{abs(e_atom - e_shells):.1e}); largest force of the perfect crystal {f_perfect:.1e}"
    )
    gr_e = radius_graph(jnp.asarray(xr), LJ_CUTOFF, cell=cell)
    f_r = np.asarray(forces(lj, jnp.asarray(xr), cell, gr_e))
    energy = jax.jit(lambda p: lj(p, cell, gr_e))
    h = 1e-6
    atom, axis = 1, 2
    step = jnp.zeros_like(jnp.asarray(xr)).at[atom, axis].set(h)
    fd = -(float(energy(jnp.asarray(xr) + step)) - float(energy(jnp.asarray(xr) - step))) / (2 * h)
    print(
        f"rattled force on atom {atom}, axis {axis}: {f_r[atom, axis]:.9f} "
        f"(central difference {fd:.9f})"
    )

    payload = {
        "atoms": n,
        "neighbours_per_atom": per_atom,
        "edges_in_shells": sum(shells.values()) == int(g.n_edges),
        "rattled_edges": int(mine.size),
        "brute_force_edges": int(truth.size),
        "same_distances": same,
        "radius_graph_s": ours,
        "ase": ase_row,
        "energy_per_atom": e_atom,
        "shell_sum_energy_per_atom": e_shells,
        "max_force_perfect": f_perfect,
        "force_component": float(f_r[atom, axis]),
        "force_central_difference": fd,
    }
    write_json(args.out / "results.json", payload)
    print(f"wrote {args.out / 'results.json'}")
    return payload


if __name__ == "__main__":
    main()
