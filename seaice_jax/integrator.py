"""Stability of the velocity-Verlet (and symplectic Euler) step for one damped mode.

A mode ``x'' + 2 zeta w x' + w^2 x = 0`` stepped with ``dt`` is stable while ``w dt <= h_c(zeta)``;
see ``docs/model.md`` (the timestep section) and :mod:`seaice_jax.timestep`.
"""

from __future__ import annotations

import math


def critical_h(zeta: float) -> float:
    """Largest stable ``w dt`` of a mode with damping ratio ``zeta`` (see module docstring)."""
    return 2.0 * (math.sqrt(1.0 + zeta * zeta) - zeta)
