"""The calibration's error and its float64 requirement.

Calibration computes in float64 (``F64``); :func:`_require_x64` refuses to start otherwise (the
library never turns ``jax_enable_x64`` on itself: the application -- the CLI -- does).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..errors import ConfigError, SeaIceError

F64 = jnp.float64


class CalibrationError(SeaIceError, RuntimeError):
    """The fit cannot reach its targets (or the calibration input is inconsistent)."""


def _require_x64():
    if not jax.config.read("jax_enable_x64"):
        raise ConfigError("calibration runs in float64: call jax.config.update('jax_enable_x64', True) first "
                          "(the library never changes global JAX state; the CLI does it for you)")
