"""The library never changes global JAX state at import (docs/model.md 10.1, invariant 4)."""

import subprocess
import sys

SCRIPT = """
import jax
keys = ("jax_enable_x64", "jax_numpy_rank_promotion", "jax_default_matmul_precision", "jax_numpy_dtype_promotion")
before = {k: getattr(jax.config, k) for k in keys}
import seaice_jax, seaice_jax.scene, seaice_jax.calibrate, seaice_jax.contact, seaice_jax.ensemble
after = {k: getattr(jax.config, k) for k in keys}
assert before == after, (before, after)
print("unchanged", after)
"""


def test_import_leaves_jax_config_alone():
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "unchanged" in out.stdout and "'jax_enable_x64': False" in out.stdout
