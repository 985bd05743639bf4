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
# every program goes into the cache, the small ones too (the timestep estimate's products compile in
# 0.5-1.5 s each, once per ``run`` call, with the scene's constants in the program)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)

os.environ.setdefault("MPLBACKEND", "Agg")


# The default run (``-m 'not slow'``, pyproject's addopts) compiles with XLA's backend (LLVM)
# optimisation level 0.  Its scenes are small, so compiling is most of its CPU time: measured on the
# 2-core CI machine alone (2026-12-20) the default run (391 tests) took 329 s wall / 600 s CPU at
# XLA's default level and 244 s wall / 450 s CPU at level 0, with the same tests passing under both.  The HLO programs are
# the same; level 0 only makes the machine code less optimised (and may leave a multiply-add unfused,
# a last-bit difference: no test compares bits across two optimisation levels).  The slow set and any
# other selection run at XLA's default level, as the benchmarks and users do; so does a run that sets
# XLA_FLAGS itself, or SEAICE_JAX_TEST_XLA_OPT=default.
_FAST_COMPILE = "--xla_backend_optimization_level=0"


def pytest_configure(config):
    if config.getoption("markexpr", "") != "not slow" or os.environ.get("SEAICE_JAX_TEST_XLA_OPT") == "default":
        return
    if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + _FAST_COMPILE).strip()
