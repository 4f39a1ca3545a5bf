"""Suite-wide settings: float64, strict rank promotion, one tolerance table, tree helpers."""

from __future__ import annotations

import os

# Compilation is most of this suite's time (every new structure is a fresh XLA program), and
# the backend's optimisation passes are most of compilation: level 0 cuts the suite's CPU
# time by about a quarter.  The results are the same IEEE arithmetic; only how fast the
# compiled code runs changes.  Set before JAX creates its CPU client; a user's own XLA_FLAGS
# are kept (set OPIFEX_TEST_XLA_OPT=default to test with XLA's default level).
if os.environ.get("OPIFEX_TEST_XLA_OPT", "0") != "default":
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_backend_optimization_level" not in flags:
        os.environ["XLA_FLAGS"] = (flags + " --xla_backend_optimization_level=0").strip()

import tempfile

import jax

jax.config.update("jax_enable_x64", True)

# One compilation cache shared by the xdist workers of a run (a fresh folder per run, so
# nothing is reused between runs): a program that several test files build (the same
# geometry's distance, the same solver on the same structure) compiles once instead of once
# per file.  OPIFEX_TEST_XLA_CACHE=off disables it.
if os.environ.get("OPIFEX_TEST_XLA_CACHE", "on") != "off":
    _run = os.environ.get("PYTEST_XDIST_TESTRUNUID") or f"pid{os.getpid()}"
    jax.config.update(
        "jax_compilation_cache_dir",
        os.path.join(tempfile.gettempdir(), f"opifex-test-xla-cache-{_run}"),
    )
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
jax.config.update("jax_numpy_rank_promotion", "raise")

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

# (rtol, atol) keyed by dtype: what a correct kernel reaches after O(10) roundings.
TOLERANCES = {
    jnp.dtype("float64"): (1e-10, 1e-12),
    jnp.dtype("float32"): (1e-5, 1e-6),
}


def tol(dtype=jnp.float64) -> dict:
    rtol, atol = TOLERANCES[jnp.dtype(dtype)]
    return {"rtol": rtol, "atol": atol}


def tree_allclose(a, b, rtol: float | None = None, atol: float | None = None) -> bool:
    """Whether two pytrees have the same structure and allclose array leaves."""
    la, ta = jax.tree_util.tree_flatten(a)
    lb, tb = jax.tree_util.tree_flatten(b)
    if ta != tb:
        return False
    for x, y in zip(la, lb, strict=True):
        x, y = np.asarray(x), np.asarray(y)
        if x.shape != y.shape:
            return False
        t = tol(x.dtype if x.dtype in (np.float32, np.float64) else np.float64)
        if not np.allclose(x, y, rtol=rtol or t["rtol"], atol=atol or t["atol"]):
            return False
    return True


@pytest.fixture
def key():
    return jax.random.PRNGKey(0)


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    """Drop JAX's in-memory caches of compiled programs after each test file.

    XLA's CPU backend maps memory for every executable it loads, and a worker that keeps the
    executables of every file it ran (a few thousand programs) passes the kernel's default
    limit of 65530 memory maps: the next compile then segfaults (seen twice in a full run, in
    whichever worker got most files; one file's programs are ~5000 maps).  Files rarely share
    programs, and those they share come back from the on-disk compilation cache above.
    """
    yield
    jax.clear_caches()
