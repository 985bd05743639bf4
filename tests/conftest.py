"""Test settings: float64 available (tests and the CLI may enable x64; the library never does),
strict rank promotion so that shape mistakes fail loudly."""

import os
import tempfile

import jax

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")

# XLA's persistent compilation cache, for this test session only (a fresh folder; or
# SEAICE_JAX_TEST_CACHE to keep one between sessions): many tests compile the same chunk program
# (the same configuration and shapes with other parameters or start states), and on 2 CPU cores a
# contact + fracture chunk takes about 40 s to compile and a cached one about 4 s.  A cached
# program is the same executable, so results -- bitwise comparisons included -- do not change.
jax.config.update("jax_compilation_cache_dir",
                  os.environ.get("SEAICE_JAX_TEST_CACHE") or tempfile.mkdtemp(prefix="seaice_jax_xla_cache_"))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)

os.environ.setdefault("MPLBACKEND", "Agg")
