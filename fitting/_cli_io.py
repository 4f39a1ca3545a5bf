"""Files for the command line: one-line errors, atomic writes, config files, point clouds.

Everything a user hands to `opifex-fit` is untrusted: JSON goes through `json.loads`, YAML
through `yaml.safe_load` (no object construction), NumPy files through `np.load` with
`allow_pickle=False`, and the CSV, XYZ and PLY readers check every token.  A malformed file
raises `CliError` with one line naming the file (and the line or field) and what was
expected; `fitting.__main__` prints it as ``opifex-fit: error: ...``.

Every output is written atomically: to a temporary file in the target's folder, flushed and
fsync-ed, then `os.replace`-d over the target (POSIX rename is atomic within a file system),
so a reader never sees half a file and a failure leaves only what was there before.
"""

from __future__ import annotations

import json
import os
import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import numpy as np

from ._result import _atomic_write


class CliError(Exception):
    """A user-facing error: printed as one line, exit status 2, no traceback."""


def one_line(message: str) -> str:
    """`message` with its whitespace runs (newlines included) folded to single spaces."""
    return " ".join(str(message).split())


def progress(message: str) -> None:
    """A progress line on stderr (stdout stays the report)."""
    print(f"[opifex-fit] {message}", file=sys.stderr, flush=True)


# ---------------------------------------------------------------- atomic writes


def write_atomic(path: str | os.PathLike, write: Callable[[IO[bytes]], Any]) -> Path:
    """Call `write(fh)` on a temporary file next to `path`, then rename it onto `path`.

    On any exception the temporary file is removed and `path` is left as it was.

    Args:
        path: the target file; its folder is created if missing.
        write: writes the whole content to the binary file handle it is given.

    Returns:
        `path` as a `Path`.
    """
    return _atomic_write(path, write)


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write `text` (UTF-8) to `path` atomically."""
    data = text.encode("utf-8")
    return write_atomic(path, lambda fh: fh.write(data))


def write_json(path: str | os.PathLike, payload: Any) -> Path:
    """Write `payload` as indented JSON to `path` atomically (NaN/inf become null)."""
    return write_text(path, json.dumps(_finite(payload), indent=2) + "\n")


def _finite(x: Any) -> Any:
    # strict JSON has no NaN or Infinity; readers other than Python's reject them
    if isinstance(x, float):
        return x if np.isfinite(x) else None
    if isinstance(x, dict):
        return {str(k): _finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite(v) for v in x]
    if isinstance(x, np.ndarray):
        return _finite(x.tolist())
    if isinstance(x, np.generic):
        return _finite(x.item())
    return x


# ---------------------------------------------------------------- config files


def read_config(path: str | os.PathLike, what: str) -> dict:
    """A JSON (`.json`) or YAML (`.yaml`, `.yml`) file whose top level is a mapping.

    Args:
        path: the file.
        what: what the file is, for messages ("model file", "config file").

    Raises:
        CliError: missing file, wrong extension, a parse error (with its line), a top
            level that is not a mapping, or YAML without pyyaml installed.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".json", ".yaml", ".yml"):
        raise CliError(f"{path}: expected a {what} ending in .json, .yaml or .yml")
    text = _read_text(path, what)
    if suffix == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as err:
            raise CliError(f"{path}:{err.lineno}: invalid JSON: {err.msg}") from None
        except RecursionError:
            raise CliError(f"{path}: invalid {what}: nested deeper than Python can parse") from None
    else:
        try:
            import yaml
        except ImportError:
            raise CliError(
                f"{path}: reading YAML needs pyyaml (python -m pip install pyyaml), "
                "or give the file as JSON"
            ) from None
        try:
            data = yaml.load(text, Loader=_loader(yaml))  # a SafeLoader without aliases
        except RecursionError:
            raise CliError(f"{path}: invalid {what}: nested deeper than Python can parse") from None
        except yaml.YAMLError as err:
            mark = getattr(err, "problem_mark", None)
            where = f":{mark.line + 1}" if mark is not None else ""
            problem = getattr(err, "problem", None) or "could not parse"
            raise CliError(f"{path}{where}: invalid YAML: {problem}") from None
    if not isinstance(data, dict):
        raise CliError(f"{path}: expected a mapping at the top level, got {_kind(data)}")
    _check_size(data, path, what)
    return data


# limits on an untrusted config: far above any real model or training config
MAX_DEPTH = 64
MAX_NODES = 100_000


def _check_size(data: Any, path: Path, what: str) -> None:
    """Refuse a parsed config nested deeper than MAX_DEPTH or with more than MAX_NODES
    values (an iterative walk: no recursion to exhaust)."""
    stack, nodes = [(data, 1)], 0
    while stack:
        node, depth = stack.pop()
        nodes += 1
        if depth > MAX_DEPTH:
            raise CliError(f"{path}: invalid {what}: nested deeper than {MAX_DEPTH} levels")
        if nodes > MAX_NODES:
            raise CliError(f"{path}: invalid {what}: more than {MAX_NODES} values")
        if isinstance(node, dict):
            stack.extend((v, depth + 1) for v in node.values())
            nodes += len(node)  # the keys
        elif isinstance(node, list):
            stack.extend((v, depth + 1) for v in node)


def _loader(yaml):
    """yaml.SafeLoader that refuses aliases (`*name`): a few hundred bytes of nested aliases
    expand to billions of nodes (the 'billion laughs'), and a model file never needs them."""

    class NoAliasLoader(yaml.SafeLoader):
        def compose_node(self, parent, index):
            if self.check_event(yaml.AliasEvent):
                event = self.peek_event()
                raise yaml.composer.ComposerError(
                    None, None, f"aliases (*{event.anchor}) are not accepted", event.start_mark
                )
            return super().compose_node(parent, index)

    return NoAliasLoader


def _kind(x: Any) -> str:
    return {list: "a list", str: "a string", type(None): "nothing"}.get(type(x), type(x).__name__)


def _read_text(path: Path, what: str) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CliError(f"{path}: {what} not found") from None
    except IsADirectoryError:
        raise CliError(f"{path}: expected a {what}, got a folder") from None
    except UnicodeDecodeError:
        raise CliError(f"{path}: expected a UTF-8 text {what}") from None
    except OSError as err:
        raise CliError(f"{path}: cannot read the {what} ({err.strerror})") from None


def check_keys(mapping: dict, allowed: set[str], where: str) -> None:
    """Reject keys of `mapping` outside `allowed` (a typo would otherwise be ignored)."""
    unknown = sorted(set(mapping) - allowed)
    if unknown:
        raise CliError(
            f"{where}: unknown key {unknown[0]!r}; expected one of {', '.join(sorted(allowed))}"
        )


# ---------------------------------------------------------------- point clouds

POINT_FORMATS = (".npy", ".csv", ".xyz", ".ply")
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?", re.ASCII)


def read_points(path: str | os.PathLike) -> np.ndarray:
    """A point cloud as a float64 `(n, dim)` array, dim 2 or 3, every value finite.

    Formats, chosen by the extension:

    - `.npy`: a NumPy array of shape (n, 2) or (n, 3) (no pickles).
    - `.csv`: one point per line, comma-separated; blank lines and lines starting with `#`
      are skipped; a first line that is not numeric is a header, and if it names columns
      `x`, `y` (and `z`) those are read, in that order, else every column is.
    - `.xyz`: either a molecular XYZ / extended XYZ file (first line an atom count; the
      atom positions are the points) or plain whitespace-separated `x y [z]` rows.
    - `.ply`: the `vertex` element's `x`, `y` (and `z`) properties, ASCII or binary
      (little or big endian) PLY (Turk, "The PLY polygon file format", 1994).

    Raises:
        CliError: naming the file (and line) for a missing file, an unknown extension or
            malformed content.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in POINT_FORMATS:
        raise CliError(
            f"{path}: unknown point-cloud extension {path.suffix or '(none)'!r}; "
            f"expected one of {', '.join(POINT_FORMATS)}"
        )
    if not path.exists():
        raise CliError(f"{path}: point file not found")
    if path.is_dir():
        raise CliError(f"{path}: expected a point file, got a folder")
    reader = {".npy": _read_npy, ".csv": _read_csv, ".xyz": _read_xyz, ".ply": _read_ply}
    points = reader[suffix](path)
    return _check_points(points, path)


def _check_points(points: np.ndarray, path: Path) -> np.ndarray:
    if points.ndim != 2 or points.shape[1] not in (2, 3):
        raise CliError(f"{path}: expected points of shape (n, 2) or (n, 3), got {points.shape}")
    if points.shape[0] == 0:
        raise CliError(f"{path}: the file holds no points")
    if not np.all(np.isfinite(points)):
        row = int(np.nonzero(~np.all(np.isfinite(points), axis=1))[0][0])
        raise CliError(f"{path}: point {row} is not finite")
    return points


def _check_npy_size(path: Path) -> None:
    """Refuse a header that promises more data than the file holds (before allocating it:
    a 128-byte file may claim 146 TiB)."""
    try:
        with open(path, "rb") as f:
            version = np.lib.format.read_magic(f)
            if version == (1, 0):
                shape, _, dtype = np.lib.format.read_array_header_1_0(f)
            else:
                shape, _, dtype = np.lib.format.read_array_header_2_0(f)
            offset = f.tell()
    except (ValueError, OSError, EOFError):
        return  # np.load reports malformed headers itself
    if dtype.hasobject:
        return
    need = dtype.itemsize * int(np.prod(shape, dtype=object))
    have = path.stat().st_size - offset
    if need > have:
        raise CliError(
            f"{path}: the .npy header promises shape {tuple(shape)} ({need} bytes of data) but "
            f"the file holds {have}: truncated or not a point array"
        )


def _read_npy(path: Path) -> np.ndarray:
    _check_npy_size(path)
    try:
        arr = np.load(path, allow_pickle=False)
    except ValueError as err:  # object arrays need pickle: refused
        raise CliError(f"{path}: not a plain numeric .npy array ({one_line(err)})") from None
    except (OSError, EOFError) as err:
        raise CliError(f"{path}: not a readable .npy file ({one_line(err)})") from None
    if not isinstance(arr, np.ndarray) or arr.dtype.kind not in "fiu":
        raise CliError(f"{path}: expected a numeric array, got dtype {getattr(arr, 'dtype', '?')}")
    return np.asarray(arr, dtype=np.float64)


def _numbers(tokens: list[str], path: Path, line: int) -> list[float]:
    values = []
    for tok in tokens:
        if not _NUMBER.fullmatch(tok):
            raise CliError(f"{path}:{line}: expected a number, got {tok!r}")
        values.append(float(tok))
    return values


def _rows(rows: list[tuple[int, list[float]]], path: Path) -> np.ndarray:
    if not rows:
        raise CliError(f"{path}: the file holds no points")
    width = len(rows[0][1])
    for line, values in rows:
        if len(values) != width:
            raise CliError(
                f"{path}:{line}: expected {width} values (as on line {rows[0][0]}), "
                f"got {len(values)}"
            )
    return np.array([v for _, v in rows], dtype=np.float64)


def _read_csv(path: Path) -> np.ndarray:
    text = _read_text(path, "point file")
    rows: list[tuple[int, list[float]]] = []
    columns: list[int] | None = None
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        tokens = [t.strip() for t in line.split(",")]
        if not rows and columns is None and not all(_NUMBER.fullmatch(t) for t in tokens):
            names = [t.strip("\"'").lower() for t in tokens]
            wanted = ["x", "y", "z"] if "z" in names else ["x", "y"]
            if all(w in names for w in wanted):
                columns = [names.index(w) for w in wanted]
            else:
                columns = list(range(len(names)))
            continue
        if columns is not None:
            if len(tokens) <= max(columns):
                raise CliError(
                    f"{path}:{number}: expected at least {max(columns) + 1} columns "
                    f"(the header's), got {len(tokens)}"
                )
            tokens = [tokens[c] for c in columns]
        rows.append((number, _numbers(tokens, path, number)))
    return _rows(rows, path)


def _read_xyz(path: Path) -> np.ndarray:
    text = _read_text(path, "point file")
    lines = text.splitlines()
    first = next((ln.strip() for ln in lines if ln.strip()), "")
    if re.fullmatch(r"\d+", first):
        from opifex.geometry.molecular import read_xyz

        try:
            molecule, _, _ = read_xyz(path)
        except ValueError as err:
            raise CliError(one_line(err)) from None
        return np.asarray(molecule.positions, dtype=np.float64)
    rows = []
    for number, raw in enumerate(lines, start=1):
        line = raw.strip()
        if line and not line.startswith("#"):
            rows.append((number, _numbers(line.split(), path, number)))
    return _rows(rows, path)


_PLY_TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}


def _read_ply(path: Path) -> np.ndarray:
    try:
        data = path.read_bytes()
    except OSError as err:
        raise CliError(f"{path}: cannot read the point file ({err.strerror})") from None
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise CliError(f"{path}: not a PLY file (expected 'ply' ... 'end_header')")
    body_start = data.index(b"\n", end) + 1 if b"\n" in data[end:] else len(data)
    header = data[:end].decode("ascii", errors="replace").splitlines()
    fmt, elements = None, []  # elements: [name, count, [(prop, dtype or None for lists)]]
    for number, raw in enumerate(header, start=1):
        tok = raw.split()
        if not tok or tok[0] in ("ply", "comment", "obj_info"):
            continue
        if tok[0] == "format" and len(tok) == 3:
            if tok[1] not in ("ascii", "binary_little_endian", "binary_big_endian"):
                raise CliError(f"{path}:{number}: unknown PLY format {tok[1]!r}")
            fmt = tok[1]
        elif tok[0] == "element" and len(tok) == 3 and re.fullmatch(r"\d+", tok[2]):
            elements.append([tok[1], int(tok[2]), []])
        elif tok[0] == "property" and elements and len(tok) == 3 and tok[1] in _PLY_TYPES:
            elements[-1][2].append((tok[2], _PLY_TYPES[tok[1]]))
        elif tok[0] == "property" and elements and len(tok) == 5 and tok[1] == "list":
            elements[-1][2].append((tok[4], None))
        else:
            raise CliError(f"{path}:{number}: unexpected PLY header line {raw.strip()!r}")
    if fmt is None:
        raise CliError(f"{path}: the PLY header has no 'format' line")
    names = [e[0] for e in elements]
    if "vertex" not in names:
        raise CliError(f"{path}: the PLY file has no 'vertex' element")
    k = names.index("vertex")
    _, count, props = elements[k]
    prop_names = [p[0] for p in props]
    wanted = ["x", "y", "z"] if "z" in prop_names else ["x", "y"]
    if not all(w in prop_names for w in wanted):
        raise CliError(f"{path}: the PLY vertex element has no x and y properties")
    if any(dtype is None for _, dtype in props):
        raise CliError(f"{path}: list properties on PLY vertices are not supported")
    cols = [prop_names.index(w) for w in wanted]
    if fmt == "ascii":
        lines = data[body_start:].decode("ascii", errors="replace").splitlines()
        # elements before the vertices: one line per item, whatever its properties
        skip = sum(e[1] for e in elements[:k])
        body = [ln for ln in lines if ln.strip()][skip : skip + count]
        if len(body) < count:
            raise CliError(f"{path}: expected {count} vertex lines, found {len(body)}")
        line0 = len(header) + 2 + skip  # 1-based line of the first vertex (blank-free file)
        rows = []
        for i, raw in enumerate(body):
            tok = raw.split()
            if len(tok) != len(props):
                raise CliError(
                    f"{path}:{line0 + i}: expected {len(props)} vertex values, got {len(tok)}"
                )
            values = _numbers(tok, path, line0 + i)
            rows.append([values[c] for c in cols])
        return np.array(rows, dtype=np.float64).reshape(count, len(cols))
    if any(dtype is None for e in elements[:k] for _, dtype in e[2]):
        raise CliError(f"{path}: binary PLY with list elements before the vertices is unsupported")
    order = "<" if fmt == "binary_little_endian" else ">"
    offset = body_start
    for e in elements[:k]:
        offset += e[1] * int(sum(np.dtype(d).itemsize for _, d in e[2]))
    record = np.dtype([(n, order + d) for n, d in props])
    if len(data) - offset < count * record.itemsize:
        raise CliError(
            f"{path}: binary PLY body too short for {count} vertices of {record.itemsize} bytes"
        )
    table = np.frombuffer(data, dtype=record, count=count, offset=offset)
    return np.stack([table[w].astype(np.float64) for w in wanted], axis=1)
