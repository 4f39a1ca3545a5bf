"""XYZ / extended XYZ reading and writing, and ASE conversion."""

from __future__ import annotations

import os
import re
import sys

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


# ------------------------------------------------------------------------------------ fuzzing

VALID = (
    '2\nLattice="5.0 0.0 0.0 1.0 6.0 0.0 0.5 0.3 7.0" '
    "Properties=species:S:1:pos:R:3:charge:R:1:tag:I:1:fix:L:1 e=-1.5 n=3 "
    'name="a \\"b\\"" v="1 2 3" pbc="T T T"\n'
    "O 0.1 0.2 0.3 -0.8 1 T\nH 1.1 1.2 1.3 0.4 2 F\n"
    "1\nplain\nHe 0 0 0\n"
)
ALPHABET = ' \t\n\r"\\=:.-+eE0123456789TFHOXLatticePropertiespbc,#nai\x00\u00e9'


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
    assert len(frames) == 2 and frames[0][0].charges is not None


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
        ({"arrays": {"charge": np.zeros(3)}}, "both molecule.charges"),
        ({"cell": PeriodicCell(jnp.eye(2))}, "3D cell"),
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
    bad = MolecularGeometry(("H",), jnp.array([[0.0, jnp.inf, 0.0]]))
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
    with pytest.raises(ValueError, match="periodic along all 3 axes"):
        from_ase(atoms)


def test_ase_reads_our_files_and_we_read_ase_files(tmp_path):
    pytest.importorskip("ase")
    import ase.io

    ours = tmp_path / "ours.xyz"
    write_xyz(ours, QUARTET, cell=TRICLINIC, info={"energy": -3.25})
    atoms = ase.io.read(ours, format="extxyz")
    np.testing.assert_array_equal(atoms.get_positions(), QUARTET.positions)
    np.testing.assert_array_equal(np.asarray(atoms.cell), TRICLINIC.lattice_vectors)
    assert atoms.pbc.all() and list(atoms.get_chemical_symbols()) == list(QUARTET.atomic_symbols)
    write_xyz(ours, WATER)  # ASE reads a "charge" column as calculated charges
    np.testing.assert_array_equal(ase.io.read(ours).get_charges(), WATER.charges)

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
