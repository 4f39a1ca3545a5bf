"""XYZ / extended XYZ reading and writing, and ASE conversion."""

from __future__ import annotations

import os
import re
import sys

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from opifex.geometry.molecular import MolecularGeometry, PeriodicCell
from opifex.geometry.molecular._io import (
    from_ase,
    read_xyz,
    read_xyz_frames,
    read_xyz_text,
    to_ase,
    write_xyz,
)

WATER = MolecularGeometry(
    ("O", "H", "H"),
    jnp.array([[0.0, 0.0, 0.1173], [0.0, 0.7572, -0.4692], [0.0, -0.7572, -0.4692]]),
    jnp.array([-0.834, 0.417, 0.417]),
)
TRICLINIC = PeriodicCell(
    jnp.array([[5.1, 0.0, 0.0], [1.3, 4.7, 0.0], [0.7, -0.9, 6.2]]) * (1 + 1e-13)
)
QUARTET = MolecularGeometry(
    ("Si", "Si", "O", "Na"),
    jnp.asarray(np.random.default_rng(0).normal(size=(4, 3)) * np.pi),
)


def assert_same(a: MolecularGeometry, b: MolecularGeometry):
    assert a.atomic_symbols == b.atomic_symbols
    np.testing.assert_array_equal(np.asarray(a.positions), np.asarray(b.positions))
    assert (a.charges is None) == (b.charges is None)
    if a.charges is not None:
        np.testing.assert_array_equal(np.asarray(a.charges), np.asarray(b.charges))


# ------------------------------------------------------------------------------ round trips


def test_water_round_trip_extended(tmp_path):
    path = tmp_path / "water.xyz"
    forces = np.random.default_rng(1).normal(size=(3, 3))
    extra = {
        "forces": forces,
        "tag": np.array([7, -2, 3]),
        "fixed": np.array([True, False, True]),
        "label": np.array(["ox", "h1", "h2"]),
    }
    info = {
        "energy": -76.0266327341,
        "step": 12,
        "ok": False,
        "method": 'MP2 "frozen core" \\ test',
        "dipole": np.array([0.1, -0.2, 1.8e-17]),
    }
    write_xyz(path, WATER, info=info, arrays=extra)
    mol, cell, got = read_xyz(path)
    assert cell is None
    assert_same(mol, WATER)
    arrays = got.pop("arrays")
    assert set(arrays) == set(extra)
    for key, value in extra.items():
        np.testing.assert_array_equal(arrays[key], value)
        assert arrays[key].dtype.kind == value.dtype.kind
    np.testing.assert_array_equal(got.pop("dipole"), info.pop("dipole"))
    assert got == info
    assert type(got["step"]) is int and type(got["ok"]) is bool


def test_periodic_triclinic_round_trip(tmp_path):
    path = tmp_path / "cell.xyz"
    write_xyz(path, QUARTET, cell=TRICLINIC, info={"comment": "quartz-ish"})
    header = path.read_text().splitlines()[1]
    assert header.startswith("Lattice=") and 'pbc="T T T"' in header
    mol, cell, info = read_xyz(str(path))
    assert_same(mol, QUARTET)
    np.testing.assert_array_equal(np.asarray(cell.lattice_vectors), TRICLINIC.lattice_vectors)
    assert info == {"comment": "quartz-ish", "pbc": (True, True, True)}
    # writing back what was read reproduces the file byte for byte
    again = tmp_path / "again.xyz"
    write_xyz(again, mol, cell=cell, info=info)
    assert again.read_bytes() == path.read_bytes()


def test_plain_written_without_extras(tmp_path):
    path = tmp_path / "plain.xyz"
    write_xyz(path, QUARTET, info={"comment": "just atoms"})
    lines = path.read_text().splitlines()
    assert lines[:2] == ["4", "just atoms"] and len(lines[2].split()) == 4
    mol, cell, info = read_xyz(path)
    assert_same(mol, QUARTET)
    assert cell is None and info == {"comment": "just atoms"}


@settings(deadline=None, max_examples=100)
@given(
    st.lists(st.floats(allow_nan=False, allow_infinity=False, width=64), min_size=3, max_size=3),
    st.floats(allow_nan=False, allow_infinity=False),
)
def test_any_finite_float_round_trips(tmp_path_factory, xyz, charge):
    path = tmp_path_factory.mktemp("rt") / "x.xyz"
    mol = MolecularGeometry(("C",), jnp.array([xyz]), jnp.array([charge]))
    write_xyz(path, mol)
    assert_same(read_xyz(path)[0], mol)


def test_multi_frame_and_negative_index(tmp_path):
    path = tmp_path / "traj.xyz"
    frames = [QUARTET.translated(jnp.array([0.1 * k, 0.0, -0.3 * k])) for k in range(4)]
    for k, frame in enumerate(frames):
        write_xyz(path, frame, cell=TRICLINIC if k % 2 else None, info={"step": k}, append=k > 0)
    for index in (0, 1, 3, -1, -2, -4):
        mol, cell, info = read_xyz(path, index=index)
        k = index % 4
        assert_same(mol, frames[k])
        assert info["step"] == k and (cell is None) == (k % 2 == 0)
    assert [f[2]["step"] for f in read_xyz_frames(path)] == [0, 1, 2, 3]
    with pytest.raises(IndexError, match="frame index -5 is out of range for 4 frames"):
        read_xyz(path, index=-5)


def test_append_creates_file_and_append_false_overwrites(tmp_path):
    path = tmp_path / "a.xyz"
    write_xyz(path, WATER, append=True)
    write_xyz(path, QUARTET, append=True)
    assert len(read_xyz_frames(path)) == 2
    write_xyz(path, QUARTET)
    assert len(read_xyz_frames(path)) == 1


# ------------------------------------------------------------------------------- plain reads

HAND_WRITTEN = """5
methane, angstrom
C   0.000000   0.000000   0.000000
H   0.629118   0.629118   0.629118
H  -0.629118  -0.629118   0.629118
6  -0.629118   0.629118  -0.629118
H   0.629118  -0.629118  -6.29118e-1
"""


def test_plain_hand_written():
    mol, cell, info = read_xyz_text(HAND_WRITTEN)
    assert mol.atomic_symbols == ("C", "H", "H", "C", "H")  # "6": atomic number
    assert cell is None and mol.charges is None
    assert info == {"comment": "methane, angstrom"}
    np.testing.assert_array_equal(mol.positions[1], [0.629118, 0.629118, 0.629118])
    np.testing.assert_array_equal(mol.positions[4], [0.629118, -0.629118, -0.629118])
    assert mol.positions.dtype == jnp.float64


def test_crlf_blank_trailing_lines_and_text_via_read_xyz():
    text = HAND_WRITTEN.replace("\n", "\r\n") + "\r\n  \n\n"
    assert_same(read_xyz(text)[0], read_xyz_text(HAND_WRITTEN)[0])
    assert read_xyz_text("1\n\nHe 1 2 3")[2] == {"comment": ""}  # no final newline


def test_extended_defaults_and_charge_column():
    text = "2\nenergy=1.5 Properties=species:S:1:pos:R:3:charges:R:1 name=Ar2 big=1e999\n"
    text += "Ar 0 0 0 0.5\nAr 0 0 3.7 -0.5\n"
    mol, cell, info = read_xyz_text(text)
    np.testing.assert_array_equal(mol.charges, [0.5, -0.5])
    assert cell is None and "arrays" not in info
    assert info == {"energy": 1.5, "name": "Ar2", "big": "1e999"}
    mol, _, info = read_xyz_text('1\nfoo=bar pbc="F F F"\nHe 1 2 3\n')
    assert info == {"foo": "bar", "pbc": (False, False, False)}
    _, cell, info = read_xyz_text('1\nLattice="3 0 0 0 3 0 0 0 3" pbc=T\nHe 1 2 3\n')
    np.testing.assert_array_equal(cell.lattice_vectors, 3 * np.eye(3))


def test_info_value_types():
    header = 'a=T b=-3 c=2.5e-3 d=word e="quoted 1.5 text" f="1.5" g="1 2 3" h="T F" i="1.0 2"'
    _, _, info = read_xyz_text(f"1\n{header}\nH 0 0 0\n")
    arrays = {k: info.pop(k) for k in "ghi"}
    assert info == {
        "a": True,
        "b": -3,
        "c": 2.5e-3,
        "d": "word",
        "e": "quoted 1.5 text",
        "f": "1.5",
    }
    assert arrays["g"].dtype == np.int64 and arrays["h"].dtype == bool
    np.testing.assert_array_equal(arrays["i"], [1.0, 2.0])


def test_error_names_the_file(tmp_path):
    path = tmp_path / "bad.xyz"
    path.write_text("2\ncomment\nH 0 0 0\nH 0 0 zero\n")
    with pytest.raises(ValueError, match=rf"^{re.escape(str(path))}:4: expected 'pos' as a real"):
        read_xyz(path)
    path.write_bytes(b"1\ncomment \xff\nH 0 0 0\n")
    with pytest.raises(ValueError, match=rf"^{re.escape(str(path))}:2: expected UTF-8 text"):
        read_xyz(path)


# ---------------------------------------------------------------------------- malformed files

LAT = 'Lattice="4 0 0 0 4 0 0 0 4"'
MALFORMED = [
    ("", 1, r"expected the number of atoms on line 1, the file is empty"),
    ("\n\n", 1, r"expected the number of atoms on line 1, the file is empty"),
    ("abc\nc\nH 0 0 0\n", 1, r"expected the number of atoms \(a positive integer\), got 'abc'"),
    ("-1\nc\nH 0 0 0\n", 1, r"expected the number of atoms \(a positive integer\), got '-1'"),
    ("1.5\nc\nH 0 0 0\n", 1, r"expected the number of atoms \(a positive integer\), got '1.5'"),
    ("0\nc\n", 1, r"positive integer\), got '0'"),
    ("1", 1, r"expected a comment line after the atom count 1, but the file ends"),
    ("3\nc\nH 0 0 0\nH 0 0 1\n", 4, r"expected 3 atom lines after line 2, .* ends after 2"),
    ("1\nc\nH 0 0\n", 3, r"expected 4 columns \(symbol x y z\), got 3"),
    ("1\nc\nH 0 0 0 9\n", 3, r"expected 4 columns \(symbol x y z\), got 5"),
    ("1\nc\nH 0 0 x\n", 3, r"expected 'pos' as a real number, got 'x'"),
    ("1\nc\nH 0 0 1,5\n", 3, r"expected 'pos' as a real number, got '1,5'"),
    ("1\nc\nXx 0 0 0\n", 3, r"expected an element symbol .*unknown element symbol 'Xx'"),
    ("1\nc\nCL 0 0 0\n", 3, r"unknown element symbol 'CL'.*did you mean 'Cl'"),
    ("1\nc\n200 0 0 0\n", 3, r"unknown element symbol '200'"),
    ("1\nc\nH nan 0 0\n", 3, r"expected 'pos' as a finite real number, got 'nan'"),
    ("1\nc\nH 0 -inf 0\n", 3, r"expected 'pos' as a finite real number, got '-inf'"),
    ("1\nc\nH 0 0 1e400\n", 3, r"expected 'pos' as a finite real number, got '1e400'"),
    ('1\nLattice="1 0 0 0 1 0 0 0"\nH 0 0 0\n', 2, r"expected Lattice as 9 real numbers, got 8"),
    ('1\nLattice="1 0 0 0 1 0 0 0 1 1"\nH 0 0 0\n', 2, r"9 real numbers, got 10"),
    ('1\nLattice="1 0 0 0 1 0 0 0 z"\nH 0 0 0\n', 2, r"expected a Lattice entry as a real number"),
    ('1\nLattice="1 0 0 0 1 0 0 0 nan"\nH 0 0 0\n', 2, r"Lattice entry as a finite real"),
    ('1\nLattice="1 0 0 2 0 0 0 0 1"\nH 0 0 0\n', 2, r"bad Lattice: .*singular"),
    ('1\nLattice="1 0 0 0 1 0 0 0 1\nH 0 0 0\n', 2, r"expected an extended XYZ header"),
    ("1\nProperties=species:S:1:pos:R\nH 0 0 0\n", 2, r"expected Properties as name:type:ncols"),
    ("1\nProperties=species:S:1:pos:X:3\nH 0 0 0\n", 2, r"types S, R, I or L"),
    ("1\nProperties=species:S:1:pos:R:0\nH 0 0 0\n", 2, r"positive column count.*got '0'"),
    ("1\nProperties=species:S:1:q:R:3\nH 0 0 0\n", 2, r"contain species:S:1 and pos:R:3"),
    ("1\nProperties=species:S:1:pos:R:3:pos:R:3\nH 0 0 0 0 0 0\n", 2, r"'pos' twice"),
    ("1\nProperties=species:S:1:pos:R:3:f:R:3\nH 0 0 0\n", 3, r"expected 7 columns \(Prop"),
    ("1\nProperties=species:S:1:pos:R:3\nH 0 0 0 1\n", 3, r"expected 4 columns"),
    ("1\nProperties=species:S:1:pos:R:3:n:I:1\nH 0 0 0 1.0\n", 3, r"'n' as a 64-bit integer"),
    ("1\nProperties=species:S:1:pos:R:3:n:I:1\nH 0 0 0 1" + "0" * 19, 3, r"64-bit integer"),
    ("1\nProperties=species:S:1:pos:R:3:m:L:1\nH 0 0 0 yes\n", 3, r"'m' as a logical T or F"),
    ('1\npbc="T T T"\nH 0 0 0\n', 2, r"pbc is periodic but the header has no Lattice"),
    ('1\npbc="T T F"\nH 0 0 0\n', 2, r"pbc is periodic but the header has no Lattice"),
    ("1\npbc=T a=1\nH 0 0 0\n", 2, r'no Lattice \(pbc="T T T"\)'),
    ("1\npbc a=1\nH 0 0 0\n", 2, r"pbc is periodic but the header has no Lattice"),
    (f'1\n{LAT} pbc="T X F"\nH 0 0 0\n', 2, r"expected each pbc flag as a logical T or F, got 'X'"),
    (f"1\n{LAT} pbc=maybe\nH 0 0 0\n", 2, r"pbc flag as a logical T or F, got 'maybe'"),
    (f"1\n{LAT} pbc=[T, T, F, F]\nH 0 0 0\n", 2, r"expected pbc as 1 or 3 logicals"),
    ("1\nLattice a=1\nH 0 0 0\n", 2, r"expected Lattice=\.\.\. with a value, got the bare key"),
    ("1\nProperties a=1\nH 0 0 0\n", 2, r"expected Properties=\.\.\. with a value"),
    ("1\nLattice={1 0 0 0 1 0 0 0 1 a=1\nH 0 0 0\n", 2, r"expected an extended XYZ header"),
    ("1\nLattice=[1 0 0 0 1 0 0 0 1}\nH 0 0 0\n", 2, r"expected an extended XYZ header"),
    ('1\nLattice="1 0 0 0 1 0 0 0 1"x\nH 0 0 0\n', 2, r"expected an extended XYZ header"),
    ("1\nLattice={1 0 0 0 1 0 0 0}\nH 0 0 0\n", 2, r"expected Lattice as 9 real numbers, got 8"),
    (
        '1\nLattice="4 0 0 0 4 0 0 0 0" pbc="T T F"\nH 0 0 0\n',
        2,
        r"Lattice vector 3 is zero along the open axis 3 \(pbc F\)",
    ),
    ('1\nLattice="4 0 0 0 4 0 0 0 0" pbc="T T T"\nH 0 0 0\n', 2, r"bad Lattice: .*singular"),
    (f'1\n{LAT} pbc="F F F" lattice=fcc\nH 0 0 0\n', 2, r"and a key named 'lattice'"),
    ("1\nc\nH 0 0 0\nVEC1 1 0 0\nVEC2 0 1 0\n", 5, r"expected 3 cell vector lines .* got 2"),
    ("1\nc\nH 0 0 0\nVEC2 1 0 0\n", 4, r"expected the cell vector line 'VEC1 x y z'"),
    (
        "1\nc\nH 0 0 0\nVEC1 1 0 0\nVEC2 0 1 0\nVEC3 0 0 1\nVEC4 1 1 1\n",
        7,
        r"expected at most 3 cell vector lines VEC1 VEC2 VEC3, got 'VEC4'",
    ),
    ("1\nc\nH 0 0 0\nVEC1 1 0\n", 4, r"expected the cell vector line 'VEC1 x y z'"),
    ("1\nc\nH 0 0 0\nVEC1 1 0 nan\n", 4, r"expected a VEC1 component as a finite real"),
    (
        f"1\n{LAT}\nH 0 0 0\nVEC1 1 0 0\nVEC2 0 1 0\nVEC3 0 0 1\n",
        6,
        r"gives its cell twice, as Lattice= and as VEC lines",
    ),
    ("1\nc\nH 0 0 0\nVEC1 1 0 0\nVEC2 2 0 0\nVEC3 0 0 1\n", 4, r"bad Lattice: .*singular"),
    (f'1\n{LAT} pbc="T T"\nH 0 0 0\n', 2, r"expected pbc as 1 or 3 logicals"),
    (f"1\n{LAT} {LAT}\nH 0 0 0\n", 2, r"the key 'Lattice' appears twice"),
    ("1\na\nH 0 0 0\n1\nb\nH 0 0 q\n", 6, r"expected 'pos' as a real number, got 'q'"),
    ("1\na\nH 0 0 0\n\n1\nb\nH 0 0 0\n", 4, r"expected the number of atoms"),
    ("1\na\nH 0 0 0\nfoo\n", 4, r"expected the number of atoms .*got 'foo'"),
]


@pytest.mark.parametrize(("text", "line", "message"), MALFORMED)
def test_malformed_rejected_with_location(text, line, message):
    with pytest.raises(ValueError, match=rf"^bad\.xyz:{line}: .*{message}"):
        read_xyz_text(text, "bad.xyz")


# ------------------------------------------------------------------------ mixed periodicity

SLAB = PeriodicCell(TRICLINIC.lattice_vectors, (True, True, False))
BOX_HEADER = 'Lattice="4.5 0.0 0.0 0.0 5.0 0.0 0.0 0.0 5.5" Properties=species:S:1:pos:R:3'


@pytest.mark.parametrize("pbc", [(True, True, False), (False, True, False), (True, False, True)])
def test_mixed_pbc_round_trip(tmp_path, pbc):
    path = tmp_path / "slab.xyz"
    cell = PeriodicCell(TRICLINIC.lattice_vectors, pbc)
    write_xyz(path, QUARTET, cell=cell, info={"energy": -1.25})
    flags = " ".join("T" if p else "F" for p in pbc)
    assert path.read_text().splitlines()[1].endswith(f'pbc="{flags}"')
    mol, got, info = read_xyz(path)
    assert_same(mol, QUARTET)
    assert got.pbc == pbc and not got.fully_periodic
    np.testing.assert_array_equal(got.lattice_vectors, TRICLINIC.lattice_vectors)
    assert info == {"energy": -1.25, "pbc": pbc}
    again = tmp_path / "again.xyz"
    write_xyz(again, mol, cell=got, info=info)
    assert again.read_bytes() == path.read_bytes()


@pytest.mark.parametrize("flags", ['pbc="F F F"', "pbc=F", "pbc={F F F}", "pbc=[F, F, F]"])
def test_open_system_with_a_box_reads_as_no_cell_and_writes_back(tmp_path, flags):
    text = f"2\n{BOX_HEADER} {flags}\nAr 1 1 1\nAr 1 1 2.1\n"
    mol, cell, info = read_xyz_text(text)
    assert cell is None
    assert info["pbc"] == (False, False, False)
    assert info["lattice"].dtype == np.float64
    np.testing.assert_array_equal(info["lattice"], np.diag([4.5, 5.0, 5.5]))
    path = tmp_path / "box.xyz"
    write_xyz(path, mol, info=info)
    assert path.read_text().splitlines()[1] == f'{BOX_HEADER} pbc="F F F"'
    mol2, cell2, info2 = read_xyz(path)
    assert_same(mol2, mol) and cell2 is None
    np.testing.assert_array_equal(info2.pop("lattice"), info.pop("lattice"))
    assert info2 == info
    # an open system's box may be degenerate: no PeriodicCell is built from it
    _, cell, info = read_xyz_text('1\nLattice="0 0 0 0 0 0 0 0 9" pbc="F F F"\nHe 0 0 0\n')
    assert cell is None and info["lattice"][2, 2] == 9.0


def test_pbc_without_lattice_and_lattice_without_pbc():
    # pbc all F with no Lattice (ASE's molecules): no cell, no lattice, the flags kept
    text = '1\nProperties=species:S:1:pos:R:3 pbc="F F F"\nHe 0 0 0\n'
    _, cell, info = read_xyz_text(text)
    assert cell is None and info == {"pbc": (False, False, False)}
    # a Lattice without pbc is fully periodic (ASE's default)
    _, cell, info = read_xyz_text(f"1\n{LAT}\nHe 0 0 0\n")
    assert cell.pbc == (True, True, True) and info == {"pbc": (True, True, True)}


def test_write_pbc_of_open_systems(tmp_path):
    path = tmp_path / "x.xyz"
    write_xyz(path, QUARTET, info={"pbc": (False, False, False)})
    assert path.read_text().splitlines()[1] == 'Properties=species:S:1:pos:R:3 pbc="F F F"'
    assert read_xyz(path)[2] == {"pbc": (False, False, False)}
    # a lattice alone (no pbc given) is an open system's box: written with pbc all F
    write_xyz(path, QUARTET, info={"lattice": 3 * np.eye(3, dtype=int)})
    assert path.read_text().splitlines()[1].endswith('pbc="F F F"')
    assert read_xyz(path)[1] is None
    # the info read with a cell agrees with it, so writing both back is fine
    mol, cell, info = read_xyz_text(f'1\n{LAT} pbc="T F T"\nHe 0 0 0\n')
    write_xyz(path, mol, cell=cell, info=info)
    assert read_xyz(path)[1].pbc == (True, False, True)


def test_frames_with_different_periodicity(tmp_path):
    path = tmp_path / "traj.xyz"
    cells = [None, SLAB, TRICLINIC, None]
    infos = [{}, {}, {}, {"lattice": 6 * np.eye(3), "pbc": False}]
    for k, (cell, info) in enumerate(zip(cells, infos, strict=True)):
        write_xyz(path, QUARTET, cell=cell, info={**info, "step": k}, append=k > 0)
    frames = read_xyz_frames(path)
    assert [None if c is None else c.pbc for _, c, _ in frames] == [
        None,
        (True, True, False),
        (True, True, True),
        None,
    ]
    assert "pbc" not in frames[0][2] and "lattice" in frames[3][2]


# ---------------------------------------------------------------------- header syntax (ASE)


@pytest.mark.parametrize(
    "lattice",
    [
        'Lattice="4 0 0 0 5 0 0 0 6"',
        "Lattice={4 0 0 0 5 0 0 0 6}",
        "Lattice=[4, 0, 0, 0, 5, 0, 0, 0, 6]",
        "Lattice='4 0 0 0 5 0 0 0 6'",
        'Lattice = "4 0 0 0 5 0 0 0 6"',
        "Lattice={4,0,0,0,5,0,0,0,6}",
    ],
)
def test_lattice_delimiters(lattice):
    text = f"1\n{lattice} Properties=species:S:1:pos:R:3 pbc={{T T F}}\nAr 1 2 3\n"
    _, cell, info = read_xyz_text(text)
    np.testing.assert_array_equal(cell.lattice_vectors, np.diag([4.0, 5.0, 6.0]))
    assert cell.pbc == (True, True, False) and info == {"pbc": (True, True, False)}


def test_bare_keys_are_true_flags():
    _, _, info = read_xyz_text("1\ncutoff=3.4 have_energy is-relaxed\nHe 0 0 0\n")
    assert info == {"cutoff": 3.4, "have_energy": True, "is-relaxed": True}
    # a bare pbc is T T T, as in ASE
    _, cell, info = read_xyz_text(f"1\n{LAT} pbc\nHe 0 0 0\n")
    assert cell.pbc == (True, True, True)
    # words without any "=" are a plain comment, as are words that are not identifiers
    assert read_xyz_text("1\nwater dimer\nHe 0 0 0\n")[2] == {"comment": "water dimer"}
    text = "1\nrun 3, energy=-1.5\nHe 0 0 0\n"
    assert read_xyz_text(text)[2] == {"comment": "run 3, energy=-1.5"}


def test_ase_header_value_forms():
    header = (
        "a={1 2 3} b=[T, F] c='single quoted' d={x} \"quoted key\"=7 "
        'e="_JSON {\\"x\\": 1}" f="back\\\\slash" g = 2 h={1.5,2.5}'
    )
    _, _, info = read_xyz_text(f"1\n{header}\nHe 0 0 0\n")
    np.testing.assert_array_equal(info.pop("a"), [1, 2, 3])
    np.testing.assert_array_equal(info.pop("b"), [True, False])
    np.testing.assert_array_equal(info.pop("h"), [1.5, 2.5])
    # _JSON values (ASE's for nested data) are kept as text, never evaluated
    assert info == {
        "c": "single quoted",
        "d": "x",
        "quoted key": 7,
        "e": '_JSON {"x": 1}',
        "f": "back\\slash",
        "g": 2,
    }


# ------------------------------------------------------------------------------------ charges


def test_charges_written_as_initial_charges(tmp_path):
    path = tmp_path / "w.xyz"
    write_xyz(path, WATER)
    header = path.read_text().splitlines()[1]
    assert header == "Properties=species:S:1:pos:R:3:initial_charges:R:1"
    assert_same(read_xyz(path)[0], WATER)


@pytest.mark.parametrize("name", ["initial_charges", "charge", "charges"])
def test_charges_read_from_any_name(name):
    text = f"2\nProperties=species:S:1:pos:R:3:{name}:R:1\nNa 0 0 0 1\nCl 0 0 2.4 -1\n"
    mol, _, info = read_xyz_text(text)
    np.testing.assert_array_equal(mol.charges, [1.0, -1.0])
    assert "arrays" not in info


def test_initial_charges_preferred_and_computed_charges_kept(tmp_path):
    # ASE: initial_charges = the input charges, charge = a calculator's result
    text = (
        "2\nProperties=species:S:1:pos:R:3:charge:R:1:initial_charges:R:1\n"
        "Na 0 0 0 0.8 1\nCl 0 0 2.4 -0.8 -1\n"
    )
    mol, _, info = read_xyz_text(text)
    np.testing.assert_array_equal(mol.charges, [1.0, -1.0])
    np.testing.assert_array_equal(info["arrays"]["charge"], [0.8, -0.8])
    path = tmp_path / "q.xyz"
    write_xyz(path, mol, info=info)
    mol2, _, info2 = read_xyz(path)
    assert_same(mol2, mol)
    np.testing.assert_array_equal(info2["arrays"]["charge"], [0.8, -0.8])


# ------------------------------------------------------------------------------------ fuzzing

VALID = (
    '2\nLattice="5.0 0.0 0.0 1.0 6.0 0.0 0.5 0.3 7.0" '
    "Properties=species:S:1:pos:R:3:charge:R:1:tag:I:1:fix:L:1 e=-1.5 n=3 "
    'name="a \\"b\\"" v="1 2 3" pbc="T T F"\n'
    "O 0.1 0.2 0.3 -0.8 1 T\nH 1.1 1.2 1.3 0.4 2 F\n"
    "1\nLattice={3 0 0 0 3 0 0 0 3} flag w=[1, 2] q='x y' pbc=F\nHe 0 0 0\n"
    "1\nplain\nHe 0 0 0\nVEC1 2 0 0\nVEC2 0 2 0\nVEC3 0 0 2\n"
)
ALPHABET = " \t\n\r\"\\=:.-+eE0123456789TFHOXLatticePropertiespbc,#nai\x00\u00e9{}[]'VC"


def check_read(text: str):
    """Reading either returns valid frames or raises ValueError("<fuzz>:LINE: ...")."""
    try:
        frames = [read_xyz_text(text, "<fuzz>", index=i) for i in (0, -1)]
    except ValueError as e:
        assert re.match(r"^<fuzz>:\d+: \S", str(e)), str(e)
        return
    for mol, cell, info in frames:
        assert isinstance(mol, MolecularGeometry) and isinstance(info, dict)
        assert mol.positions.shape == (mol.n_atoms, 3)
        assert np.all(np.isfinite(np.asarray(mol.positions)))
        assert cell is None or isinstance(cell, PeriodicCell)


@settings(deadline=None, max_examples=200)
@given(st.text(alphabet=st.sampled_from(ALPHABET), max_size=200) | st.text(max_size=100))
def test_fuzz_random_text(text):
    check_read(text)


@st.composite
def mutated(draw):
    text = VALID
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(text)))
        j = draw(st.integers(i, min(len(text), i + 8)))
        op = draw(st.sampled_from(["delete", "insert", "replace", "dup_line", "drop_line"]))
        piece = draw(st.text(alphabet=st.sampled_from(ALPHABET), min_size=1, max_size=6))
        lines = text.split("\n")
        k = draw(st.integers(0, len(lines) - 1))
        if op == "delete":
            text = text[:i] + text[j:]
        elif op == "insert":
            text = text[:i] + piece + text[i:]
        elif op == "replace":
            text = text[:i] + piece + text[j:]
        elif op == "dup_line":
            text = "\n".join([*lines[: k + 1], lines[k], *lines[k + 1 :]])
        else:
            text = "\n".join(lines[:k] + lines[k + 1 :])
    return text


@settings(deadline=None, max_examples=200, suppress_health_check=[HealthCheck.too_slow])
@given(mutated())
def test_fuzz_mutated_valid_file(text):
    check_read(text)


def test_fuzz_seed_is_valid():
    frames = read_xyz_frames(VALID)
    assert len(frames) == 3 and frames[0][0].charges is not None
    assert frames[0][1].pbc == (True, True, False) and frames[1][1] is None
    assert frames[2][1].pbc == (True, True, True)


# -------------------------------------------------------------------------------------- writing


def test_atomic_write_leaves_original_on_failure(tmp_path, monkeypatch):
    path = tmp_path / "keep.xyz"
    write_xyz(path, WATER)
    before = path.read_bytes()

    def boom(src, dst):
        raise OSError("disk on fire")

    monkeypatch.setattr(os, "replace", boom)
    for append in (False, True):
        with pytest.raises(OSError, match="disk on fire"):
            write_xyz(path, QUARTET, cell=TRICLINIC, append=append)
        assert path.read_bytes() == before
        assert os.listdir(tmp_path) == ["keep.xyz"]


def test_write_preserves_permissions(tmp_path):
    path = tmp_path / "perm.xyz"
    write_xyz(path, WATER)
    os.chmod(path, 0o640)
    write_xyz(path, QUARTET)
    assert os.stat(path).st_mode & 0o777 == 0o640


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"info": {"Lattice": 1}}, "reserved"),
        ({"info": {"a b": 1}}, "not a valid"),
        ({"info": {"x": "two\nlines"}}, "line break"),
        ({"info": {"comment": "two\nlines"}}, "line break"),
        ({"info": {"x": [[1, 2], [3, 4]]}}, r"1-D array of 2\+ numbers"),
        ({"info": {"x": {"nested": 1}}}, "must be a str"),
        ({"info": {"pbc": (True, True, True)}}, "no cell was given"),
        ({"arrays": {"f": np.zeros((2, 3))}}, r"shape \(3,\) or \(3, k\)"),
        ({"arrays": {"pos": np.zeros(3)}}, "reserved"),
        ({"arrays": {"f": np.array([1.0, np.nan, 0.0])}}, "non-finite"),
        ({"arrays": {"s": np.array(["a", "b c", "d"])}}, "without whitespace"),
        ({"arrays": {"initial_charges": np.zeros(3)}}, "both molecule.charges"),
        ({"cell": PeriodicCell(jnp.eye(2))}, "3D cell"),
        ({"info": {"pbc": (True, False, False)}}, r"is periodic but no cell was given"),
        ({"info": {"pbc": (True, True)}}, r"info\['pbc'\] must be a bool or 3 bools"),
        ({"info": {"pbc": "T T F"}}, r"info\['pbc'\] must be a bool or 3 bools"),
        ({"info": {"lattice": np.eye(2)}}, r"info\['lattice'\] must be a \(3, 3\) array"),
        ({"info": {"lattice": np.eye(3) * np.nan}}, "non-finite"),
        (
            {"cell": PeriodicCell(4 * jnp.eye(3), (True, True, False)), "info": {"pbc": True}},
            r"disagrees with cell.pbc = \(True, True, False\)",
        ),
        (
            {"cell": PeriodicCell(4 * jnp.eye(3)), "info": {"lattice": 5 * np.eye(3)}},
            r"info\['lattice'\] \(the box of an open system\) disagrees with the cell",
        ),
    ],
)
def test_write_rejects_bad_input(tmp_path, kwargs, message):
    with pytest.raises(ValueError, match=message):
        write_xyz(tmp_path / "x.xyz", WATER, **kwargs)
    assert os.listdir(tmp_path) == []


def test_write_rejects_pbc_without_cell_in_plain_mode(tmp_path):
    with pytest.raises(ValueError, match="no cell was given"):
        write_xyz(tmp_path / "x.xyz", QUARTET, info={"pbc": (True, False, False)})
    write_xyz(tmp_path / "x.xyz", QUARTET, info={"pbc": (False, False, False)})


def test_write_rejects_non_finite_positions(tmp_path):
    with pytest.raises(ValueError, match="positions must be finite"):
        MolecularGeometry(("H",), jnp.array([[0.0, jnp.inf, 0.0]]))
    # positions that became non-finite later (a leaf replaced, as optimisers do)
    good = MolecularGeometry(("H",), jnp.zeros((1, 3)))
    bad = eqx.tree_at(lambda m: m.positions, good, jnp.array([[0.0, jnp.inf, 0.0]]))
    with pytest.raises(ValueError, match="non-finite"):
        write_xyz(tmp_path / "x.xyz", bad)


# ------------------------------------------------------------------------------------------ ASE


def test_missing_ase_message(monkeypatch):
    monkeypatch.setitem(sys.modules, "ase", None)
    with pytest.raises(ImportError, match="pip install ase"):
        to_ase(WATER)
    with pytest.raises(ImportError, match="pip install ase"):
        from_ase(object())


def test_ase_round_trip():
    pytest.importorskip("ase")
    atoms = to_ase(WATER)
    assert list(atoms.get_chemical_symbols()) == list(WATER.atomic_symbols)
    np.testing.assert_array_equal(atoms.get_initial_charges(), WATER.charges)
    assert not atoms.pbc.any()
    mol, cell = from_ase(atoms)
    assert cell is None
    assert_same(mol, WATER)
    atoms = to_ase(QUARTET, TRICLINIC)
    assert atoms.pbc.all()
    np.testing.assert_array_equal(np.asarray(atoms.cell), TRICLINIC.lattice_vectors)
    mol, cell = from_ase(atoms)
    assert_same(mol, QUARTET)
    np.testing.assert_array_equal(cell.lattice_vectors, TRICLINIC.lattice_vectors)
    atoms.pbc = [True, True, False]
    mol, cell = from_ase(atoms)
    assert cell.pbc == (True, True, False)
    np.testing.assert_array_equal(cell.lattice_vectors, TRICLINIC.lattice_vectors)
    assert list(to_ase(mol, cell).pbc) == [True, True, False]


def test_ase_reads_our_files_and_we_read_ase_files(tmp_path):
    pytest.importorskip("ase")
    import ase.io

    ours = tmp_path / "ours.xyz"
    write_xyz(ours, QUARTET, cell=TRICLINIC, info={"energy": -3.25})
    atoms = ase.io.read(ours, format="extxyz")
    np.testing.assert_array_equal(atoms.get_positions(), QUARTET.positions)
    np.testing.assert_array_equal(np.asarray(atoms.cell), TRICLINIC.lattice_vectors)
    assert atoms.pbc.all() and list(atoms.get_chemical_symbols()) == list(QUARTET.atomic_symbols)
    write_xyz(ours, WATER)  # an "initial_charges" column: ASE's initial charges
    np.testing.assert_array_equal(ase.io.read(ours).get_initial_charges(), WATER.charges)

    theirs = tmp_path / "theirs.xyz"
    atoms = to_ase(QUARTET, TRICLINIC)
    atoms.info["energy"] = -3.25
    atoms.arrays["tag"] = np.arange(4)
    ase.io.write(theirs, [atoms, to_ase(WATER)], format="extxyz")
    (mol, cell, info), (water, no_cell, _) = read_xyz_frames(theirs)
    # ASE writes 8 decimals by default, so its files do not round-trip float64 exactly
    assert mol.atomic_symbols == QUARTET.atomic_symbols
    np.testing.assert_allclose(mol.positions, QUARTET.positions, rtol=0, atol=1e-8)
    np.testing.assert_allclose(cell.lattice_vectors, TRICLINIC.lattice_vectors, atol=1e-8)
    assert info["energy"] == -3.25
    np.testing.assert_array_equal(info["arrays"]["tag"], np.arange(4))
    assert no_cell is None and water.atomic_symbols == WATER.atomic_symbols
    np.testing.assert_allclose(water.positions, WATER.positions, rtol=0, atol=1e-8)
    np.testing.assert_allclose(water.charges, WATER.charges, rtol=0, atol=1e-8)


# ------------------------------------------------------------------- files written by ASE


def ase_cases():
    """(name, atoms) written by ASE's extended XYZ writer in the tests below."""
    from ase import Atoms
    from ase.build import bulk, fcc111
    from ase.calculators.singlepoint import SinglePointCalculator

    slab = fcc111("Ar", size=(2, 2, 2), a=5.26, vacuum=6.0)  # pbc T T F
    slab.info.clear()  # fcc111's adsorbate_info dict is skipped by ASE's writer (a warning)
    box = Atoms("Ar3", positions=[[1, 1, 1], [1, 1, 4.7], [4.1, 1.2, 1]], cell=[9, 8, 7])
    crystal = bulk("Ar", "fcc", a=5.26) * (2, 1, 1)  # triclinic primitive cell, pbc T T T
    molecule = Atoms("OH2", positions=WATER.positions)  # no cell, pbc F F F
    charged = Atoms("NaCl", positions=[[0, 0, 0], [0, 0, 2.4]], charges=[0.9, -0.9])
    charged.set_momenta([[0.1, 0, 0], [-0.1, 0, 0]])
    rng = np.random.default_rng(4)
    charged.calc = SinglePointCalculator(
        charged,
        energy=-5.5,
        free_energy=-5.6,
        forces=rng.normal(size=(2, 3)),
        charges=np.array([0.7, -0.7]),
    )
    return [("slab", slab), ("box", box), ("crystal", crystal), ("molecule", molecule),
            ("charged", charged)]  # fmt: skip


@pytest.mark.parametrize("case", range(5), ids=["slab", "box", "crystal", "molecule", "charged"])
def test_ase_written_files_round_trip(tmp_path, case):
    pytest.importorskip("ase")
    import ase.io

    name, atoms = ase_cases()[case]
    theirs = tmp_path / f"{name}.xyz"
    ase.io.write(theirs, atoms, format="extxyz")
    written = ase.io.read(theirs, format="extxyz")  # what the file holds (8 decimals)
    mol, cell, info = read_xyz(theirs)
    pbc = tuple(bool(p) for p in atoms.pbc)
    assert mol.atomic_symbols == tuple(atoms.get_chemical_symbols())
    np.testing.assert_array_equal(np.asarray(mol.positions), written.positions)
    if any(pbc):
        assert cell.pbc == pbc and info["pbc"] == pbc
        np.testing.assert_array_equal(np.asarray(cell.lattice_vectors), np.asarray(atoms.cell))
    else:
        assert cell is None and info["pbc"] == (False,) * 3
        assert ("lattice" in info) == bool(atoms.cell.any())
        if atoms.cell.any():
            np.testing.assert_array_equal(info["lattice"], np.asarray(atoms.cell))
    if name == "charged":
        np.testing.assert_array_equal(mol.charges, atoms.get_initial_charges())
        assert info["energy"] == -5.5 and info["free_energy"] == -5.6
        np.testing.assert_array_equal(info["arrays"]["forces"], written.get_forces())
        np.testing.assert_array_equal(info["arrays"]["charge"], [0.7, -0.7])
        np.testing.assert_array_equal(info["arrays"]["momenta"], atoms.get_momenta())
    else:
        assert mol.charges is None

    # what we write back, ASE reads as the same atoms (cell, pbc, charges, results)
    ours = tmp_path / "ours.xyz"
    write_xyz(ours, mol, cell=cell, info=info)
    back = ase.io.read(ours, format="extxyz")
    assert tuple(bool(p) for p in back.pbc) == pbc
    np.testing.assert_array_equal(np.asarray(back.cell), np.asarray(atoms.cell))
    np.testing.assert_array_equal(back.positions, written.positions)
    assert back.get_chemical_symbols() == atoms.get_chemical_symbols()
    if name == "charged":
        np.testing.assert_array_equal(back.get_initial_charges(), atoms.get_initial_charges())
        assert back.get_potential_energy() == -5.5
        np.testing.assert_array_equal(back.get_forces(), written.get_forces())
        np.testing.assert_array_equal(back.get_charges(), [0.7, -0.7])
        np.testing.assert_array_equal(back.get_momenta(), atoms.get_momenta())
    # and our reader reads our file as it read ASE's
    mol2, cell2, info2 = read_xyz(ours)
    assert_same(mol2, mol)
    assert (cell2 is None) == (cell is None) and (cell is None or cell2.pbc == cell.pbc)
    assert set(info2) == set(info)


def test_ase_vec_cell_files(tmp_path):
    pytest.importorskip("ase")
    import ase.io

    crystal = ase_cases()[2][1]
    path = tmp_path / "vec.xyz"
    ase.io.write(path, crystal, format="extxyz", vec_cell=True)
    mol, cell, info = read_xyz(path)
    assert cell.pbc == (True, True, True) and info["pbc"] == cell.pbc
    assert mol.n_atoms == len(crystal)
    np.testing.assert_allclose(cell.lattice_vectors, np.asarray(crystal.cell), atol=1e-8)
    slab = ase_cases()[0][1]
    ase.io.write(path, slab, format="extxyz", vec_cell=True)  # only the periodic vectors
    with pytest.raises(ValueError, match=r"vec\.xyz:12: expected 3 cell vector lines"):
        read_xyz(path)


def test_from_ase_mixed_and_open_pbc():
    pytest.importorskip("ase")
    from ase import Atoms

    slab = ase_cases()[0][1]
    mol, cell = from_ase(slab)
    assert cell.pbc == (True, True, False)
    np.testing.assert_array_equal(cell.lattice_vectors, np.asarray(slab.cell))
    again = to_ase(mol, cell)
    assert list(again.pbc) == [True, True, False]
    np.testing.assert_array_equal(np.asarray(again.cell), np.asarray(slab.cell))
    # a box with pbc all False is an open system
    assert from_ase(ase_cases()[1][1])[1] is None
    # pbc true with no cell, or an open axis without a vector: clear errors
    with pytest.raises(
        ValueError, match=r"atoms.pbc is T T T but the cell vector\(s\) \[1, 2, 3\]"
    ):
        from_ase(Atoms("Ar", positions=[[0, 0, 0]], pbc=True))
    flat = Atoms("Ar", positions=[[0, 0, 0]], cell=[[3, 0, 0], [0, 3, 0], [0, 0, 0]])
    flat.pbc = (True, True, False)
    with pytest.raises(ValueError, match=r"vector\(s\) \[3\] are zero along the open axes"):
        from_ase(flat)
    flat.pbc = (True, False, True)
    with pytest.raises(ValueError, match=r"cell vector\(s\) \[3\] of a periodic axis are zero"):
        from_ase(flat)
