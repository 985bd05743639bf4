"""Ensembles: one compiled rollout ``vmap``-ed over a batch of ``Params``.

Every member shares the scene, forcing, timestep and static configuration; anything in
``Params`` may differ (cohesion range, drag coefficients, beam modulus, ...).  The timestep is the
smallest stable estimate over the members.  On several devices the batch axis is sharded with
``jax.sharding`` (one process).
"""

from __future__ import annotations

import time as _time

import jax
import jax.numpy as jnp
import numpy as np

from .config import Config
from .errors import ConfigError, TimestepError
from .forcing import Forcing
from .params import Params, stack
from .rollout import frame_schedule, frames_to_trajectory, json_dict, make_chunk, make_prime, observe, simulate
from .state import initial_state
from .step import prepare


def simulate_ensemble(config: Config, params_batch: Params, scene, forcing, dt, n_frames: int, state=None):
    """``jax.vmap`` of :func:`seaice_jax.rollout.simulate` over the leading axis of ``params_batch``.

    Returns ``(final_states, frames)`` with a leading batch axis on every leaf.
    """
    return jax.vmap(lambda p: simulate(config, p, scene, forcing, dt, n_frames, state))(params_batch)


def run_ensemble(
    scene,
    params: list[Params],
    forcing: Forcing | None = None,
    *,
    duration: float,
    dt: float | None = None,
    output_interval: float | None = None,
    config: Config | None = None,
    force: bool = False,
    devices=None,
):
    """Run ``len(params)`` members side by side in one compiled, vmapped rollout.

    Args:
      scene, forcing: shared by every member.
      params: list of :class:`Params` (one per member).
      duration, dt, output_interval, force: as :func:`seaice_jax.run`; ``dt`` defaults to half the
        smallest stable estimate over the members.
      devices: shard the batch over these devices (default: all local devices when the batch size
        is a multiple of their number, else one device).

    Returns:
      ``(trajectories, stats)``: one :class:`~seaice_jax.rollout.Trajectory` per member, and the
      timings (``n_traces`` is the number of times the step was traced: 1 for a whole run).
    """
    from .timestep import stable_timestep

    if not params:
        raise ConfigError("run_ensemble: empty list of Params")
    params = [p.validate() for p in params]
    forcing = forcing or Forcing()
    config = config or Config.for_scene(scene, forcing)
    dt_est = min(stable_timestep(scene, p, forcing, config).dt_max for p in params)
    if dt is not None and dt > dt_est and not force:
        raise TimestepError(f"dt = {dt:.6g} s is above the smallest stable estimate of the ensemble {dt_est:.6g} s",
                            dt=dt, dt_estimate=dt_est)
    dt, n_frames, config = frame_schedule(config, duration, 0.5 * dt_est if dt is None else dt,
                                          output_interval or duration / 24.0, exact_dt=dt is not None)
    spf, fpc = config.steps_per_frame, config.frames_per_chunk
    if config.contact:
        from . import contact

        config = contact.sized_config(config, scene)
    dtype = config.dtype
    d_scene, d_forcing = scene.astype(dtype), forcing.astype(dtype)
    batch = stack([p.astype(dtype) for p in params])
    d_dt = jnp.asarray(dt, dtype)
    nb = len(params)

    state0 = prepare(config, initial_state(scene, dtype), d_scene)
    states = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (nb,) + x.shape), state0)
    devices = devices if devices is not None else jax.local_devices()
    sharding = None
    if len(devices) > 1 and nb % len(devices) == 0:
        mesh = jax.sharding.Mesh(np.array(devices), ("member",))
        sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("member"))
        batch = jax.device_put(batch, sharding)
        states = jax.device_put(states, sharding)

    chunk = make_chunk(config)
    vchunk = jax.jit(jax.vmap(chunk, in_axes=(0, 0, None, None, None)))
    t0 = _time.perf_counter()
    if config.integrator == "verlet":
        states = jax.jit(jax.vmap(make_prime(config), in_axes=(0, 0, None, None, None)))(
            states, batch, d_scene, d_forcing, d_dt)
    first = jax.device_get(jax.vmap(lambda s: observe(config, s, d_scene))(states))
    kept = [{k: np.asarray(v)[:, None] for k, v in first.items()}]
    compile_s = None
    for c in range(n_frames // fpc):
        t_c = _time.perf_counter()
        states, frames = vchunk(states, batch, d_scene, d_forcing, d_dt)
        frames = jax.device_get(frames)
        if c == 0:
            compile_s = _time.perf_counter() - t_c
        kept.append({k: np.asarray(v) for k, v in frames.items()})
    wall = _time.perf_counter() - t0
    if config.contact:
        from . import contact

        over = [contact.overflowed(jax.tree_util.tree_map(lambda x: x[m], states)) for m in range(nb)]
        if any(over):
            from .errors import CapacityError

            raise CapacityError(
                f"ensemble member {over.index(True)}: a contact buffer overflowed; give larger "
                "Config.contact_capacity / contact_scan_capacity / contact_narrow_capacity / contact_clip_capacity / contact_wide_capacity / contact_skin")
    bad = np.asarray(states.bad_step)
    if np.any(bad >= 0):
        k = int(np.argmax(bad >= 0))
        raise RuntimeError(f"ensemble member {k} diverged at step {int(bad[k])} (particle {int(states.bad_particle[k])})")
    scene_np = scene.to_numpy()
    trajs = []
    for m in range(nb):
        member = [{k: v[m] for k, v in f.items()} for f in kept]
        trajs.append(frames_to_trajectory(member, scene_np, params[m].to_dict(), json_dict(config),
                                          final_state=jax.tree_util.tree_map(lambda x: x[m], states)))
    steps = n_frames * spf
    stats = {"dt": dt, "dt_estimate": dt_est, "members": nb, "steps": steps, "wall_s": wall,
             "first_chunk_s": compile_s, "n_traces": chunk.n_traces[0],
             "member_particle_steps_per_s": nb * steps * scene.n_active / wall,
             "sharded_over": len(devices) if sharding is not None else 1}
    return trajs, stats
