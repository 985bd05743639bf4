"""Rollouts, the pure engine: a two-level ``lax.scan`` (steps within frames within chunks).

* :func:`make_chunk` -- the compiled unit: ``frames_per_chunk`` frames of ``steps_per_frame`` steps,
  returning the final state and the stacked frames.  Pure; differentiable; vmappable over Params.
* :func:`simulate` -- a whole run as one pure function (for ``jax.grad`` and ``jax.vmap``).

The host side (timestep choice, buffer growth, output, progress, divergence, interrupts) is
:mod:`seaice_jax.driver`; this module never imports it.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from . import contact
from .config import Config
from .errors import ConfigError
from .state import State, initial_state
from .step import make_context, make_step, prepare, prime


# ----------------------------------------------------------------------------- observation
#: the contact history a restart needs (``ContactHistory`` fields, per candidate slot)
RESTART_HISTORY = ("pair_i", "pair_j", "pair_bond", "valid", "xi", "ridged", "offset", "was_intact", "f_n", "f_t")


def restart_fields(state: State) -> dict:
    """What an exact restart from a frame needs beyond its kinematics (device arrays, keys
    ``restart_*``): the displacement itself (``x_ref + u`` rounds), the forces of the velocity
    Verlet step, the clock's origin, and the contact history (its candidate slots and skin)."""
    out = {"restart_u": state.u, "restart_force": state.force, "restart_torque": state.torque,
           "restart_time0": state.time0}
    h = state.extra.get("contact") if state.extra else None
    if h is not None:
        for name in RESTART_HISTORY:
            out[f"restart_contact_{name}"] = getattr(h, name)
        out["restart_contact_skin"] = h.skin
    return out


def observe(config: Config, state: State, scene, restart: bool = False) -> dict:
    """One output frame (device arrays): kinematics, bond mask and per-particle diagnostics
    (with ``restart``, also :func:`restart_fields`)."""
    frame = {
        "time": state.time,
        "step": state.step,
        "u": state.u,
        "theta": state.theta,
        "vel": state.vel,
        "omega": state.omega,
        "bond_intact": state.bond_intact,
    }
    if config.bonds:
        broken = (scene.bond_active & ~state.bond_intact).astype(jnp.int32)
        n = scene.area.shape[0]
        frame["damage"] = jax.ops.segment_sum(broken, scene.bond_i, n) + jax.ops.segment_sum(broken, scene.bond_j, n)
        frame["n_intact"] = jnp.sum(scene.bond_active & state.bond_intact).astype(jnp.int32)
    if "fracture" in state.extra:
        frame["sigma_1"] = state.extra["fracture"]["sigma_1"]
        frame["sigma_2"] = state.extra["fracture"]["sigma_2"]
    if restart:
        frame.update(restart_fields(state))
    return frame


def make_chunk(config: Config, restart: bool = False):
    """Compile-ready ``chunk(state, params, scene, forcing, dt) -> (state, frames)``.

    ``frames`` is a dict of arrays with a leading ``[config.frames_per_chunk]`` axis, each frame
    taken after ``config.steps_per_frame`` steps (:func:`observe`; with ``restart``, every frame
    also carries what an exact restart from it needs).  ``chunk.n_traces[0]`` counts the traces of
    the step function.
    """
    step = make_step(config)
    body = jax.checkpoint(step) if config.checkpoint else step

    spf = config.steps_per_frame
    rebuild = config.contact_rebuild_steps or spf
    if config.contact and spf % rebuild:
        raise ConfigError(f"config.contact_rebuild_steps = {rebuild} must divide steps_per_frame = {spf}")

    def chunk(state, params, scene, forcing, dt):
        ctx = make_context(config, params, scene, forcing)
        if config.contact:  # the overflow flags and the buffer needs then cover this chunk
            state = contact.start_chunk(state)

        def one_step(s, _):
            return body(s, ctx, dt), None

        def block(s, _):
            # the broad phase runs unconditionally every `rebuild` steps, never inside the step
            # (no lax.cond: under vmap both branches would run anyway)
            s = contact.refresh(config, ctx, s)
            s, _ = jax.lax.scan(one_step, s, None, length=rebuild)
            return s, None

        def advance(s):  # the steps of one frame
            if config.contact:
                s, _ = jax.lax.scan(block, s, None, length=spf // rebuild)
            else:
                s, _ = jax.lax.scan(one_step, s, None, length=spf)
            return s

        if config.checkpoint:
            # two levels: reverse mode keeps one state per frame, and while it replays a frame
            # one state per step (the step is checkpointed too), not the steps' intermediates
            advance = jax.checkpoint(advance)

        def one_frame(s, _):
            s = advance(s)
            return s, observe(config, s, scene, restart)

        return jax.lax.scan(one_frame, state, None, length=config.frames_per_chunk)

    chunk.n_traces = step.n_traces
    return chunk


def make_prime(config: Config):
    """``prime(state, params, scene, forcing, dt) -> state`` with the forces of its configuration."""

    def fn(state, params, scene, forcing, dt):
        return prime(config, state, make_context(config, params, scene, forcing), dt)

    return fn


def simulate(config: Config, params, scene, forcing, dt, n_frames: int, state: State | None = None):
    """A whole run as one pure, differentiable function.

    Args:
      config: static configuration (``steps_per_frame`` steps between frames).
      params, scene, forcing: device pytrees (already cast to ``config.dtype``).
      dt: timestep [s].
      n_frames: number of frames (``n_frames * steps_per_frame`` steps).
      state: initial state (default: at rest in the reference configuration).

    Returns:
      ``(final_state, frames)`` with frames stacked along a leading ``[n_frames]`` axis.

    Compiled once per ``(config, n_frames)`` and input shapes (``jax.jit`` with those static).
    With contact on and a concrete scene, the contact buffers are sized on the host first
    (``contact.sized_config``); the caller should check ``contact_buffers.overflowed(final_state)``.
    """
    if config.contact and not isinstance(scene.area, jax.core.Tracer):
        config = contact.sized_config(config, scene)
    return _simulate(config, params, scene, forcing, dt, int(n_frames), state)


@functools.partial(jax.jit, static_argnames=("config", "n_frames"))
def _simulate(config: Config, params, scene, forcing, dt, n_frames: int, state: State | None = None):
    cfg = config.replace(frames_per_chunk=int(n_frames))
    if state is None:
        state = initial_state(scene, config.dtype)
    state = prepare(cfg, state, scene)
    dt = jnp.asarray(dt, config.dtype)
    if config.integrator == "verlet":
        state = make_prime(cfg)(state, params, scene, forcing, dt)
    return make_chunk(cfg)(state, params, scene, forcing, dt)


TERM_SCOPES = ("bond_forces", "contact", "wind_drag", "ocean_drag", "spin_drag", "relaxation", "fracture")


def traced_terms(config: Config, params, scene, forcing) -> set[str]:
    """Names of the physics terms present in the compiled step (read from the lowered program's
    debug locations, i.e. what XLA actually receives -- not what the config claims)."""
    cfg = config.replace(steps_per_frame=1, frames_per_chunk=1)
    dt = config.dtype
    st = prepare(cfg, initial_state(scene, dt), scene.astype(dt))
    text = jax.jit(make_chunk(cfg)).lower(
        st, params.astype(dt), scene.astype(dt), forcing.astype(dt), jnp.asarray(1.0, dt)
    ).as_text(debug_info=True)
    return {name for name in TERM_SCOPES if f"/{name}/" in text or f"{name}/" in text}
