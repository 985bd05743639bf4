"""Test settings: float64 available (tests and the CLI may enable x64; the library never does),
strict rank promotion so that shape mistakes fail loudly."""

import os
import tempfile

# the tests run in parallel processes (pytest-xdist, pyproject's addopts): on a GPU machine each of
# them would otherwise take 75% of the GPU's memory at its first array
os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")

# XLA's persistent compilation cache, for this test session only (a fresh folder; or
# SEAICE_JAX_TEST_CACHE to keep one between sessions): many tests compile the same chunk program
# (the same configuration and shapes with other parameters or start states), and on 2 CPU cores a
# contact + fracture chunk takes about 40 s to compile and a cached one about 4 s.  A cached
# program is the same executable, so results -- bitwise comparisons included -- do not change.
# The xdist workers of one test run share the folder (named by the run's id), so a program one worker
# compiled is a cache hit for the other.


def _cache_dir() -> str:
    if os.environ.get("SEAICE_JAX_TEST_CACHE"):
        return os.environ["SEAICE_JAX_TEST_CACHE"]
    run = os.environ.get("PYTEST_XDIST_TESTRUNUID")
    if run:
        path = os.path.join(tempfile.gettempdir(), f"seaice_jax_xla_cache_{run}")
        os.makedirs(path, exist_ok=True)
        return path
    return tempfile.mkdtemp(prefix="seaice_jax_xla_cache_")


_CACHE = _cache_dir()
jax.config.update("jax_compilation_cache_dir", _CACHE)
os.environ["SEAICE_JAX_CACHE"] = _CACHE  # the CLI's own cache (cli.run.use_compile_cache): the same folder
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)

os.environ.setdefault("MPLBACKEND", "Agg")
