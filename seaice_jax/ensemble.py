"""Ensembles as a pure function: one rollout ``vmap``-ed over a batch of ``Params``.

:func:`simulate_ensemble` is the engine's (pure, differentiable, usable under ``jit``); the host
protocol for ensembles (timestep over the members, buffer growth, sharding over devices, output
with a ``member`` dimension, divergence, interrupts) is ``driver.run_ensemble``.
"""

from __future__ import annotations

import jax

from .config import Config
from .params import Params
from .rollout import simulate


def simulate_ensemble(config: Config, params_batch: Params, scene, forcing, dt, n_frames: int, state=None):
    """``jax.vmap`` of :func:`seaice_jax.rollout.simulate` over the leading axis of ``params_batch``.

    Returns ``(final_states, frames)`` with a leading batch axis on every leaf.
    """
    return jax.vmap(lambda p: simulate(config, p, scene, forcing, dt, n_frames, state))(params_batch)
