"""Mixed periodicity against ASE: a slab (pbc T T F) and a molecule in a box (pbc F F F).

The structures are written by ASE's own extended XYZ writer and read with `read_xyz`, so
these tests also pin that the file's pbc reaches the energy.  The oracle is ASE's
`LennardJones(smooth=False)` (pair energy shifted to zero at rc, the same function as
`fitting.energies.LennardJones(cutoff=rc)`) relaxed by `ase.optimize.FIRE` to fmax 1e-5.
ASE's BFGS is not used: from these starts its first steps cross the cutoff, where the
shifted potential's force jumps, and it stops in a different, higher stationary point.

Each structure is built so that a fully periodic reading changes its energy (the slab's
vacuum and the box are narrower than the cutoff), so a reader or energy that ignores pbc
fails here.
"""

from __future__ import annotations

import json

import jax
import numpy as np
import pytest

pytest.importorskip("ase")

import ase
import ase.io
from ase.build import fcc100
from ase.calculators.lj import LennardJones as AseLJ
from ase.calculators.singlepoint import SinglePointCalculator
from ase.optimize import FIRE as AseFIRE

from fitting import relax
from fitting.__main__ import main
from fitting.energies import LennardJones, lj_cluster
from opifex.geometry import radius_graph
from opifex.geometry.molecular import read_xyz

A_FCC = 2 ** (1 / 6) * np.sqrt(2)  # the LJ fcc lattice constant, sigma = 1
SLAB_RC = 2.3  # between the 4th and 5th fcc neighbour shells (2.24, 2.51)
BOX_RC, BOX_L = 2.5, 3.6  # the LJ13 cluster is 2.2 across: its images are 1.4 apart
FMAX = 1e-5


def ase_lj(rc: float) -> AseLJ:
    return AseLJ(epsilon=1.0, sigma=1.0, rc=rc, smooth=False)


def slab_atoms():
    """Two Ar layers of fcc(100), 3x3 in plane, 0.75 of vacuum on each side (c = 2.29 <
    cutoff: periodic images across the vacuum would interact)."""
    atoms = fcc100("Ar", size=(3, 3, 2), a=A_FCC, vacuum=0.75)
    atoms.rattle(0.02, seed=1)
    atoms.info.clear()  # fcc100's adsorbate_info is not extended-XYZ data
    return atoms


def boxed_atoms():
    """LJ13 (perturbed) in a 3.6 cube, pbc F F F."""
    x = np.asarray(lj_cluster(13), np.float64)
    x = x - x.mean(axis=0) + BOX_L / 2
    x = x + 0.05 * np.random.default_rng(2).standard_normal(x.shape)
    return ase.Atoms("Ar13", positions=x, cell=[BOX_L] * 3, pbc=False)


def written_by_ase(tmp_path, atoms, name):
    path = tmp_path / name
    ase.io.write(path, atoms, format="extxyz")
    return path, ase.io.read(path, format="extxyz")  # what the file holds (8 decimals)


def ase_relaxed_energy(atoms, rc: float) -> float:
    atoms = atoms.copy()
    atoms.calc = ase_lj(rc)
    opt = AseFIRE(atoms, logfile=None)
    assert opt.run(fmax=FMAX, steps=5000)
    return float(atoms.get_potential_energy())


def ase_forces(atoms, rc: float) -> np.ndarray:
    atoms = atoms.copy()
    atoms.calc = ase_lj(rc)
    return atoms.get_forces()


def ase_energy(atoms, rc: float, pbc=None) -> float:
    atoms = atoms.copy()
    if pbc is not None:
        atoms.pbc = pbc
    atoms.calc = ase_lj(rc)
    return float(atoms.get_potential_energy())


# ------------------------------------------------------------------------------- API


def test_slab_single_point_energy_and_forces_match_ase(tmp_path):
    path, atoms = written_by_ase(tmp_path, slab_atoms(), "slab.xyz")
    molecule, cell, info = read_xyz(path)
    assert cell is not None and cell.pbc == (True, True, False) and info["pbc"] == cell.pbc
    np.testing.assert_array_equal(np.asarray(cell.lattice_vectors), np.asarray(atoms.cell))
    x = molecule.positions
    np.testing.assert_array_equal(np.asarray(x), atoms.positions)

    lj = LennardJones(1.0, 1.0, cutoff=SLAB_RC)
    graph = radius_graph(x, SLAB_RC, cell=cell)
    energy, grad = jax.value_and_grad(lambda y: lj(y, cell, graph))(x)
    calc = atoms.copy()
    calc.calc = ase_lj(SLAB_RC)
    np.testing.assert_allclose(float(energy), calc.get_potential_energy(), rtol=1e-12)
    np.testing.assert_allclose(-np.asarray(grad), calc.get_forces(), rtol=1e-9, atol=1e-11)
    # the case discriminates: read as fully periodic, the energy is different
    assert abs(ase_energy(atoms, SLAB_RC, pbc=True) - float(energy)) > 1.0


def test_slab_relaxes_to_ase_energy(tmp_path):
    path, atoms = written_by_ase(tmp_path, slab_atoms(), "slab.xyz")
    molecule, cell, _ = read_xyz(path)
    result = relax(molecule, LennardJones(1.0, 1.0, cutoff=SLAB_RC), cell=cell, fmax=FMAX,
                   max_steps=3000)  # fmt: skip
    assert bool(result.success), result.message
    reference = ase_relaxed_energy(atoms, SLAB_RC)
    np.testing.assert_allclose(float(result.energy), reference, rtol=1e-6)


def test_boxed_molecule_relaxes_to_ase_energy(tmp_path):
    path, atoms = written_by_ase(tmp_path, boxed_atoms(), "box.xyz")
    molecule, cell, info = read_xyz(path)
    assert cell is None and info["pbc"] == (False, False, False)
    np.testing.assert_array_equal(info["lattice"], np.asarray(atoms.cell))
    lj = LennardJones(1.0, 1.0, cutoff=BOX_RC)
    np.testing.assert_allclose(float(lj(molecule.positions)), ase_energy(atoms, BOX_RC),
                               rtol=1e-12)  # fmt: skip
    assert abs(ase_energy(atoms, BOX_RC, pbc=True) - ase_energy(atoms, BOX_RC)) > 1.0
    result = relax(molecule, lj, fmax=FMAX, max_steps=3000)
    assert bool(result.success), result.message
    np.testing.assert_allclose(float(result.energy), ase_relaxed_energy(atoms, BOX_RC), rtol=1e-6)


# ------------------------------------------------------------------------------- CLI


def header_cell(path):
    """(cell, pbc) of an extended XYZ file as ASE reads it."""
    atoms = ase.io.read(path, format="extxyz")
    return np.asarray(atoms.cell), tuple(bool(p) for p in atoms.pbc)


@pytest.mark.parametrize(
    ("build", "rc", "kind"),
    [(slab_atoms, SLAB_RC, "slab"), (boxed_atoms, BOX_RC, "open system")],
    ids=["slab", "box"],
)
def test_cli_relax_matches_ase_and_keeps_the_cell(tmp_path, capsys, build, rc, kind):
    start = build()
    # results of some earlier calculation in the input: relaxed.xyz must not repeat them
    start.calc = SinglePointCalculator(
        start, energy=123.0, free_energy=123.0, forces=np.ones((len(start), 3))
    )
    path, atoms = written_by_ase(tmp_path, start, "start.xyz")
    out = tmp_path / "out"
    args = ["relax", str(path), "--cutoff", str(rc), "--fmax", str(FMAX), "--solver", "lbfgs"]
    status = main([*args, "--max-steps", "3000", "--no-plot", "--out", str(out)])
    report = capsys.readouterr().out
    assert status == 0, report
    assert kind in report
    log = json.loads((out / "relax_log.json").read_text())
    assert log["pbc"] == [bool(p) for p in atoms.pbc] and kind in log["periodicity"]
    reference = ase_relaxed_energy(atoms, rc)
    np.testing.assert_allclose(log["final_energy"], reference, rtol=1e-6)

    # relaxed.xyz has the input's Lattice and pbc, and ASE evaluates it to the same energy
    relaxed = out / "relaxed.xyz"
    cell_in, pbc_in = header_cell(path)
    cell_out, pbc_out = header_cell(relaxed)
    np.testing.assert_array_equal(cell_out, cell_in)
    assert pbc_out == pbc_in
    again = ase.io.read(relaxed, format="extxyz")
    np.testing.assert_allclose(ase_energy(again, rc), log["final_energy"], rtol=1e-12)
    assert again.get_potential_energy() == log["final_energy"]
    np.testing.assert_allclose(again.get_forces(), ase_forces(again, rc), rtol=1e-8, atol=1e-9)
    header = relaxed.read_text().splitlines()[1]
    assert header.startswith("Lattice=") and "free_energy" not in header
    assert header.endswith('pbc="T T F"' if kind == "slab" else 'pbc="F F F"')
