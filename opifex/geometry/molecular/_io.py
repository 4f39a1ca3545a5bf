"""XYZ and extended XYZ files, and conversion to and from ASE `Atoms`.

Files are untrusted input: the parser uses no `eval`, checks every token, and rejects a
malformed file with one `ValueError` whose message starts with ``"{name}:{line}: "`` (1-based
line numbers) and says what was expected.  Writes are atomic (temp file + `os.replace`).

Extended XYZ: the comment line is read as ``key=value`` pairs when it consists of nothing
else (values may be double-quoted, with ``\\"`` and ``\\\\`` escapes).  ``Lattice`` (9 floats,
rows = lattice vectors) becomes a `PeriodicCell`; ``Properties`` describes the per-atom
columns (types S, R, I, L); ``pbc`` is returned as ``info["pbc"]``.  Other values are parsed
as bool (T/F), int or float when they look like one, a quoted list of 2+ numbers or bools
becomes a 1-D numpy array, anything else stays a string.  Extra per-atom columns are returned
as numpy arrays in ``info["arrays"]``; a ``charge``, ``charges`` or ``initial_charges`` column
of type R:1 becomes `MolecularGeometry.charges`.  Positions are float64 only when JAX x64 is
enabled (otherwise they are stored in the default float32).
"""

from __future__ import annotations

import os
import re
import tempfile
from pathlib import Path
from typing import Any

import jax.numpy as jnp
import numpy as np

from ._cell import PeriodicCell
from ._elements import SYMBOLS, atomic_number
from ._molecule import MolecularGeometry

__all__ = ["from_ase", "read_xyz", "read_xyz_frames", "read_xyz_text", "to_ase", "write_xyz"]

Frame = tuple[MolecularGeometry, "PeriodicCell | None", dict]

_COUNT = re.compile(r"\d{1,12}", re.ASCII)
_INT = re.compile(r"[+-]?\d{1,4000}", re.ASCII)
_FLOAT = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?", re.ASCII)
_NONFINITE = re.compile(r"[+-]?(?:inf|infinity|nan)", re.ASCII | re.IGNORECASE)
_KEY = r'[^\s="]+'
_PAIR = re.compile(rf'\s*({_KEY})\s*=\s*(?:"((?:[^"\\]|\\.)*)"|([^\s"]+))(?=\s|$)')
_TRUE, _FALSE = ("T", "True", "true", "TRUE"), ("F", "False", "false", "FALSE")
_CHARGE_NAMES = ("charges", "charge", "initial_charges")
_I64 = 2**63


class _Fail(Exception):
    """Internal: a message without its location, turned into ValueError by the caller."""


def _float(tok: str, what: str) -> float:
    if _FLOAT.fullmatch(tok):
        value = float(tok)
        if np.isfinite(value):
            return value
    elif not _NONFINITE.fullmatch(tok):
        raise _Fail(f"expected {what} as a real number, got {tok!r}")
    raise _Fail(f"expected {what} as a finite real number, got {tok!r}")


def _int(tok: str, what: str) -> int:
    if not _INT.fullmatch(tok) or not -_I64 <= int(tok) < _I64:
        raise _Fail(f"expected {what} as a 64-bit integer, got {tok!r}")
    return int(tok)


def _bool(tok: str, what: str) -> bool:
    if tok in _TRUE or tok in _FALSE:
        return tok in _TRUE
    raise _Fail(f"expected {what} as a logical T or F, got {tok!r}")


def _symbol(tok: str) -> str:
    if _COUNT.fullmatch(tok) and 1 <= int(tok) <= len(SYMBOLS):
        return SYMBOLS[int(tok) - 1]  # an atomic number in the species column
    try:
        atomic_number(tok)
    except ValueError as e:
        raise _Fail(f"expected an element symbol in the species column: {e}") from None
    return tok


def _split_pairs(comment: str) -> list[tuple[str, str, bool]] | None:
    """`key=value` pairs (key, value, quoted), or None if the line is not only such pairs."""
    pairs, pos, text = [], 0, comment.rstrip()
    while pos < len(text):
        m = _PAIR.match(text, pos)
        if m is None:
            return None
        quoted = m.group(2) is not None
        value = re.sub(r"\\(.)", r"\1", m.group(2)) if quoted else m.group(3)
        pairs.append((m.group(1), value, quoted))
        pos = m.end()
    return pairs


def _info_value(value: str, quoted: bool) -> Any:
    toks = value.split()
    if not quoted:
        for parse in (_bool, _int, _float):
            try:
                return parse(value, "")
            except _Fail:
                pass
        return value
    if len(toks) >= 2:
        for parse, dtype in ((_bool, bool), (_int, np.int64), (_float, np.float64)):
            try:
                return np.array([parse(t, "") for t in toks], dtype=dtype)
            except _Fail:
                pass
    return value


def _properties(spec: str) -> list[tuple[str, str, int]]:
    fields = spec.split(":")
    if len(fields) % 3 or not spec:
        raise _Fail(f"expected Properties as name:type:ncols triples, got {spec!r}")
    props = []
    for name, kind, ncols in zip(fields[::3], fields[1::3], fields[2::3], strict=True):
        if not name or kind not in "SRIL" or len(kind) != 1:
            raise _Fail(f"expected Properties types S, R, I or L with a name, got {spec!r}")
        if not _COUNT.fullmatch(ncols) or not 1 <= int(ncols) <= 10**6:
            raise _Fail(f"expected a positive column count in Properties, got {ncols!r}")
        if name in (p[0] for p in props):
            raise _Fail(f"Properties names the column {name!r} twice")
        props.append((name, kind, int(ncols)))
    if ("species", "S", 1) not in props or ("pos", "R", 3) not in props:
        raise _Fail(f"expected Properties to contain species:S:1 and pos:R:3, got {spec!r}")
    return props


def _header(comment: str) -> tuple[dict, np.ndarray | None, list | None]:
    """Parse a comment line: (info, lattice or None, properties or None for plain XYZ)."""
    pairs = _split_pairs(comment)
    if not pairs:
        if re.search(r"(?:^|\s)(?:Lattice|Properties)\s*=", comment):
            raise _Fail("expected an extended XYZ header of key=value pairs (check the quotes)")
        return {"comment": comment.strip()}, None, None
    info: dict[str, Any] = {}
    lattice, props, pbc, seen = None, "species:S:1:pos:R:3", None, set()
    for key, value, quoted in pairs:
        if key in seen:
            raise _Fail(f"the key {key!r} appears twice in the header")
        seen.add(key)
        if key == "Lattice":
            toks = value.split()
            if len(toks) != 9:
                raise _Fail(f"expected Lattice as 9 real numbers, got {len(toks)} values")
            lattice = np.array([_float(t, "a Lattice entry") for t in toks]).reshape(3, 3)
        elif key == "Properties":
            props = value
        elif key == "pbc":
            pbc = tuple(_bool(t, "pbc") for t in value.split())
            pbc = pbc * 3 if len(pbc) == 1 else pbc
            if len(pbc) != 3:
                raise _Fail(f"expected pbc as 1 or 3 logicals (T/F), got {value!r}")
        else:
            info[key] = _info_value(value, quoted)
    if lattice is None and pbc is not None and any(pbc):
        raise _Fail("pbc is periodic but the header has no Lattice")
    if lattice is not None or pbc is not None:
        info["pbc"] = pbc if pbc is not None else (True, True, True)
    return info, lattice, _properties(props)


_PLAIN = [("species", "S", 1), ("pos", "R", 3)]
_CONVERT = {"R": (_float, np.float64), "I": (_int, np.int64), "L": (_bool, bool), "S": (None, str)}


def _parse_frame(lines: list[str], start: int, name: str) -> tuple[Frame, int]:
    line = start + 1  # 1-based number of the line being parsed, for errors

    def fail(msg: str):
        raise ValueError(f"{name}:{line}: {msg}") from None

    tok = lines[start].strip()
    if not _COUNT.fullmatch(tok) or int(tok) == 0:
        fail(f"expected the number of atoms (a positive integer), got {tok!r}")
    n = int(tok)
    if start + 1 >= len(lines):
        fail(f"expected a comment line after the atom count {n}, but the file ends")
    have = len(lines) - start - 2
    if have < n:
        line = len(lines)
        fail(f"expected {n} atom lines after line {start + 2}, but the file ends after {have}")
    line = start + 2
    try:
        info, lattice, props = _header(lines[start + 1])
        cell = None if lattice is None else PeriodicCell(lattice)
    except (_Fail, ValueError) as e:
        fail(f"{e}" if isinstance(e, _Fail) else f"bad Lattice: {e}")
    layout = "symbol x y z" if props is None else None
    props = props or _PLAIN
    layout = layout or "Properties=" + ":".join(f"{a}:{b}:{c}" for a, b, c in props)
    ncols = sum(p[2] for p in props)
    symbols: list[str] = []
    columns: dict[str, list] = {p[0]: [] for p in props if p[0] != "species"}
    for line in range(start + 3, start + 3 + n):
        toks = lines[line - 1].split()
        if len(toks) != ncols:
            fail(f"expected {ncols} columns ({layout}), got {len(toks)}")
        col = 0
        try:
            for pname, kind, k in props:
                vals, col = toks[col : col + k], col + k
                if pname == "species":
                    symbols.append(_symbol(vals[0]))
                elif kind == "S":
                    columns[pname].append(vals)
                else:
                    columns[pname].append([_CONVERT[kind][0](v, repr(pname)) for v in vals])
        except _Fail as e:
            fail(str(e))
    arrays = {}
    for pname, kind, k in props:
        if pname != "species":
            arr = np.array(columns[pname], dtype=_CONVERT[kind][1])
            arrays[pname] = arr[:, 0] if k == 1 else arr
    positions, charges = arrays.pop("pos"), None
    for pname, kind, k in props:
        if charges is None and pname in _CHARGE_NAMES and (kind, k) == ("R", 1):
            charges = jnp.asarray(arrays.pop(pname))
    if arrays:
        info["arrays"] = arrays
    line = start + 2
    try:
        mol = MolecularGeometry(tuple(symbols), jnp.asarray(positions), charges)
    except ValueError as e:
        fail(str(e))
    return (mol, cell, info), start + 2 + n


def _parse(text: str, name: str) -> list[Frame]:
    lines = text.replace("\r\n", "\n").split("\n")
    if lines[-1] == "":
        lines.pop()
    frames, i = [], 0
    while i < len(lines):
        if not lines[i].strip() and all(not rest.strip() for rest in lines[i:]):
            break  # trailing blank lines
        frame, i = _parse_frame(lines, i, name)
        frames.append(frame)
    if not frames:
        raise ValueError(f"{name}:1: expected the number of atoms on line 1, the file is empty")
    return frames


def _load(path_or_text: str | os.PathLike) -> tuple[str, str]:
    if isinstance(path_or_text, str) and "\n" in path_or_text:
        return path_or_text, "<string>"
    name = os.fspath(path_or_text)
    data = Path(name).read_bytes()
    try:
        return data.decode("utf-8-sig"), name
    except UnicodeDecodeError as e:
        line = data[: e.start].count(b"\n") + 1
        raise ValueError(
            f"{name}:{line}: expected UTF-8 text, got the byte {data[e.start]:#04x}"
        ) from None


def read_xyz_text(text: str, name: str = "<string>", *, index: int = 0) -> Frame:
    """Frame `index` of XYZ / extended XYZ `text`: (molecule, cell or None, info).

    `name` is used in error messages in place of a file name.
    """
    frames = _parse(text, name)
    if not -len(frames) <= index < len(frames):
        raise IndexError(f"{name}: frame index {index} is out of range for {len(frames)} frames")
    return frames[index]


def read_xyz(path_or_text: str | os.PathLike, *, index: int = 0) -> Frame:
    """Frame `index` (negative counts from the end) of an XYZ / extended XYZ file.

    Returns (molecule, cell or None, info).  A `str` containing a newline is taken as the file
    contents rather than a path.  Every frame is validated, not only the one returned.
    """
    text, name = _load(path_or_text)
    return read_xyz_text(text, name, index=index)


def read_xyz_frames(path_or_text: str | os.PathLike) -> list[Frame]:
    """All frames of an XYZ / extended XYZ file, each (molecule, cell or None, info)."""
    return _parse(*_load(path_or_text))


# ------------------------------------------------------------------------------- writing


def _fmt(x: Any) -> str:
    if isinstance(x, (bool, np.bool_)):
        return "T" if x else "F"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if isinstance(x, (float, np.floating)):
        if not np.isfinite(x):
            raise ValueError(f"cannot write the non-finite value {x!r} to an XYZ file")
        return repr(float(x))  # shortest string that round-trips float64 exactly
    raise ValueError(f"cannot write a value of type {type(x).__name__} to an XYZ file")


def _info_str(key: str, value: Any) -> str:
    if not re.fullmatch(_KEY, key) or key in ("Lattice", "Properties", "pbc", "arrays"):
        raise ValueError(f"info key {key!r} is reserved or not a valid extended XYZ key")
    if isinstance(value, str):
        if "\n" in value or "\r" in value:
            raise ValueError(f"info[{key!r}] contains a line break")
        return key + '="' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    arr = np.asarray(value)
    if arr.ndim == 1 and arr.size >= 2 and arr.dtype.kind in "biuf":
        return f'{key}="{" ".join(_fmt(v) for v in arr)}"'
    if arr.ndim == 0 and arr.dtype.kind in "biuf":
        return f"{key}={_fmt(arr.item())}"
    raise ValueError(f"info[{key!r}] must be a str, bool, int, float or 1-D array of 2+ numbers")


def _columns(name: str, value: Any, n: int) -> tuple[str, np.ndarray]:
    arr = np.asarray(value)
    arr = arr[:, None] if arr.ndim == 1 else arr
    kind = {"b": "L", "i": "I", "u": "I", "f": "R", "U": "S"}.get(arr.dtype.kind)
    if not re.fullmatch(r"[^\s=\":]+", name) or name in ("species", "pos"):
        raise ValueError(f"array name {name!r} is reserved or not a valid Properties name")
    if arr.ndim != 2 or arr.shape[0] != n or arr.shape[1] == 0 or kind is None:
        raise ValueError(
            f"arrays[{name!r}] must be a bool, int, float or str array of shape ({n},) or "
            f"({n}, k), got dtype {arr.dtype} and shape {arr.shape}"
        )
    if kind == "S" and any(not s or s.split() != [s] for s in arr.ravel()):
        raise ValueError(f"arrays[{name!r}] strings must be non-empty and without whitespace")
    return f"{name}:{kind}:{arr.shape[1]}", arr


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _atomic_write(path: str | os.PathLike, data: bytes) -> None:
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{os.path.basename(path)}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        if os.path.exists(path):  # keep the permissions of the file being replaced
            os.chmod(tmp, os.stat(path).st_mode & 0o7777)
        else:  # mkstemp makes 0o600; give a new file the usual 0o666 & ~umask
            os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_xyz(
    path: str | os.PathLike,
    molecule: MolecularGeometry,
    *,
    cell: PeriodicCell | None = None,
    info: dict | None = None,
    arrays: dict | None = None,
    append: bool = False,
) -> None:
    """Write one frame to `path`, atomically (temp file in the same folder + `os.replace`).

    Plain XYZ when there is no cell, no charges, no arrays and `info` holds at most
    ``"comment"``; extended XYZ otherwise.  `info` may be an info dict returned by `read_xyz`
    (its ``"arrays"`` and ``"pbc"`` entries are used).  Floats are written with `repr`, so a
    float64 write -> read round trip is exact.  `append=True` adds a frame to an existing file.
    """
    info = dict(info or {})
    arrays = {**info.pop("arrays", {}), **(arrays or {})}
    pbc = info.pop("pbc", None)
    n = molecule.n_atoms
    pos = np.asarray(molecule.positions)
    extended = bool(
        cell is not None or molecule.charges is not None or arrays or set(info) - {"comment"}
    )
    if cell is None and pbc is not None and np.any(pbc):
        raise ValueError("info['pbc'] is periodic but no cell was given")
    if extended:
        header, props, cols = [], ["species:S:1", "pos:R:3"], []
        if cell is not None:
            lat = np.asarray(cell.lattice_vectors)
            if lat.shape != (3, 3):
                raise ValueError(f"XYZ files need a 3D cell, got lattice shape {lat.shape}")
            header.append(f'Lattice="{" ".join(_fmt(v) for v in lat.ravel())}"')
        if molecule.charges is not None:
            if any(c in arrays for c in _CHARGE_NAMES):
                raise ValueError("both molecule.charges and a charge column in arrays were given")
            arrays = {"charge": np.asarray(molecule.charges), **arrays}
        for key, value in arrays.items():
            prop, arr = _columns(key, value, n)
            props.append(prop)
            cols.append(arr)
        header.append("Properties=" + ":".join(props))
        header.extend(_info_str(k, v) for k, v in info.items())
        if pbc is not None or cell is not None:
            pbc = (True,) * 3 if pbc is None else tuple(bool(p) for p in np.broadcast_to(pbc, 3))
            header.append(f'pbc="{" ".join(_fmt(p) for p in pbc)}"')
        comment = " ".join(header)
    else:
        comment, cols = str(info.get("comment", "")), []
        if "\n" in comment or "\r" in comment:
            raise ValueError("info['comment'] contains a line break")
    out = [str(n), comment]
    for i, symbol in enumerate(molecule.atomic_symbols):
        row = [symbol, *(_fmt(x) for x in pos[i])]
        for arr in cols:
            row.extend(str(v) if arr.dtype.kind == "U" else _fmt(v) for v in arr[i])
        out.append(" ".join(row))
    data = ("\n".join(out) + "\n").encode("utf-8")
    if append and os.path.exists(path):
        old = Path(path).read_bytes()
        data = old + (b"\n" if old and not old.endswith(b"\n") else b"") + data
    _atomic_write(path, data)


# ----------------------------------------------------------------------------------- ASE


def _ase():
    try:
        import ase
    except ImportError as e:
        msg = "ASE conversion needs ase: pip install ase (or opifex's 'reference' extra)"
        raise ImportError(msg) from e
    return ase


def to_ase(molecule: MolecularGeometry, cell: PeriodicCell | None = None):
    """An `ase.Atoms` with the molecule's symbols, positions, initial charges and cell."""
    ase = _ase()
    lattice = None
    if cell is not None:
        lattice = np.asarray(cell.lattice_vectors, np.float64)
        if lattice.shape != (3, 3):
            raise ValueError(f"ASE needs a 3D cell, got lattice shape {lattice.shape}")
    charges = None if molecule.charges is None else np.asarray(molecule.charges, np.float64)
    return ase.Atoms(
        symbols=list(molecule.atomic_symbols),
        positions=np.asarray(molecule.positions, np.float64),
        charges=charges,
        cell=lattice,
        pbc=cell is not None,
    )


def from_ase(atoms) -> tuple[MolecularGeometry, PeriodicCell | None]:
    """(molecule, cell or None) from an `ase.Atoms`.

    The cell is returned when ``atoms.pbc`` is all true, None when all false; mixed
    periodicity (slabs, wires) has no `PeriodicCell` equivalent and raises ValueError.
    """
    _ase()
    pbc = np.asarray(atoms.pbc, bool)
    if pbc.any() and not pbc.all():
        raise ValueError(f"PeriodicCell is periodic along all 3 axes, but atoms.pbc = {pbc}")
    charges = None
    if atoms.has("initial_charges"):
        charges = jnp.asarray(atoms.get_initial_charges())
    mol = MolecularGeometry(
        tuple(atoms.get_chemical_symbols()), jnp.asarray(atoms.get_positions()), charges
    )
    cell = PeriodicCell(jnp.asarray(np.asarray(atoms.cell))) if pbc.all() else None
    return mol, cell
