"""Helpers shared by the `bench_*.py` scripts: timing, machine info and atomic result files.

Not a benchmark itself (the runner only picks up `bench_*.py`).
"""

from __future__ import annotations

import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

RESULTS_DIR = Path(__file__).resolve().parent / "results"


def time_calls(fn: Callable[[], Any], reps: int) -> dict[str, float]:
    """Wall time of `reps` calls of `fn` (which must block until its result is ready).

    Returns the best and the median in seconds: best-of is the least noisy estimate of what
    the code costs, the median shows how much the machine's noise moved it.
    """
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return _summary(times)


def time_interleaved(fns: dict[str, Callable[[], Any]], reps: int) -> dict[str, dict[str, float]]:
    """As `time_calls` for several functions, taking turns call by call.

    Round-robin keeps a burst of load from other processes from landing on only one of the
    implementations being compared, so their ratio is steadier than their absolute times.
    """
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(reps):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {name: _summary(ts) for name, ts in times.items()}


def _summary(times: list[float]) -> dict[str, float]:
    return {"best_s": min(times), "median_s": statistics.median(times), "reps": len(times)}


def machine_info() -> dict[str, Any]:
    """What the numbers were measured on; imported lazily so the runner need not load JAX."""
    import jax
    import jaxlib
    import numpy as np

    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "python": sys.version.split()[0],
        "cpu_count": os.cpu_count(),
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "numpy": np.__version__,
        "jax_backend": jax.default_backend(),
        "jax_devices": [str(d) for d in jax.devices()],
        "x64": bool(jax.config.jax_enable_x64),
        # other processes on the machine inflate timings; record how busy it was
        "load_avg_1m": round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None,
    }


def atomic_write_text(path: Path, text: str) -> None:
    """Write `text` to `path` so a reader never sees a half-written file.

    The temporary file lives in the same directory so `os.replace` is a same-filesystem
    rename, which is atomic on POSIX and Windows.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    # a pid-unique name opened with "x" (not mkstemp, whose 0600 mode would stick to the
    # result) so the file gets the usual umask-derived permissions
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "x", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        # never leave stray temporaries behind, whatever interrupted us
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
