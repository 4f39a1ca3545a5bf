"""Atomic JSON output for the examples: a reader never sees a half-written results file."""

from __future__ import annotations

import json
import os
import pathlib


def write_json(path: pathlib.Path, payload: dict) -> None:
    """Write `payload` as indented JSON to `path` (temp file in the same folder + rename),
    creating the folder if needed."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(json.dumps(payload, indent=2), encoding="utf-8")
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
