"""Rollouts: a two-level ``lax.scan`` (steps within frames within chunks) and the host driver.

* :func:`make_chunk` -- the compiled unit: ``frames_per_chunk`` frames of ``steps_per_frame`` steps,
  returning the final state and the stacked frames.  Pure; differentiable; vmappable over Params.
* :func:`simulate` -- a whole run as one pure function (for ``jax.grad`` and ``jax.vmap``).
* :func:`run` -- the host driver: timestep check, streaming netCDF output chunk by chunk, a progress
  line, divergence detection (the run stops with the step, time and particle, and keeps every
  frame before it), and a :class:`Trajectory` back.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import sys
import time as _time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .config import Config
from .errors import ConfigError, DivergenceError, TimestepError
from .forcing import Forcing
from .params import Params
from .state import Scene, State, initial_state
from .step import make_context, make_step, prepare, prime


# ----------------------------------------------------------------------------- observation
def observe(config: Config, state: State, scene) -> dict:
    """One output frame (device arrays): kinematics, bond mask and per-particle diagnostics."""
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
    return frame


def make_chunk(config: Config):
    """Compile-ready ``chunk(state, params, scene, forcing, dt) -> (state, frames)``.

    ``frames`` is a dict of arrays with a leading ``[config.frames_per_chunk]`` axis, each frame
    taken after ``config.steps_per_frame`` steps.  ``chunk.n_traces[0]`` counts the traces of the
    step function.
    """
    step = make_step(config)
    body = jax.checkpoint(step) if config.checkpoint else step

    spf = config.steps_per_frame
    rebuild = config.contact_rebuild_steps or spf
    if config.contact and spf % rebuild:
        raise ConfigError(f"config.contact_rebuild_steps = {rebuild} must divide steps_per_frame = {spf}")

    def chunk(state, params, scene, forcing, dt):
        ctx = make_context(config, params, scene, forcing)

        def one_step(s, _):
            return body(s, ctx, dt), None

        def block(s, _):
            # the broad phase runs unconditionally every `rebuild` steps, never inside the step
            # (no lax.cond: under vmap both branches would run anyway)
            from . import contact

            s = contact.refresh(config, ctx, s)
            s, _ = jax.lax.scan(one_step, s, None, length=rebuild)
            return s, None

        def one_frame(s, _):
            if config.contact:
                s, _ = jax.lax.scan(block, s, None, length=spf // rebuild)
            else:
                s, _ = jax.lax.scan(one_step, s, None, length=spf)
            return s, observe(config, s, scene)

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
    (``contact.sized_config``); the caller should check ``contact.overflowed(final_state)``.
    """
    if config.contact and not isinstance(scene.area, jax.core.Tracer):
        from . import contact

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


# ----------------------------------------------------------------------------- trajectory
@dataclasses.dataclass
class Trajectory:
    """Frames of a run (host numpy arrays, float64 positions).

      times [T] s; positions [T, N, 2] m; angles [T, N] rad; velocities [T, N, 2] m/s;
      spins [T, N] rad/s; bond_intact [T, B] bool; diagnostics {name: [T, ...]};
      scene (the static geometry); params, config (plain dicts); final_state (State or None);
      stats (timings of the run).
    """

    times: np.ndarray
    positions: np.ndarray
    angles: np.ndarray
    velocities: np.ndarray
    spins: np.ndarray
    bond_intact: np.ndarray
    diagnostics: dict
    scene: Scene
    params: dict
    config: dict
    final_state: Any = None
    stats: dict = dataclasses.field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return len(self.times)

    def frame(self, k: int) -> dict:
        return {
            "time": self.times[k], "positions": self.positions[k], "angles": self.angles[k],
            "velocities": self.velocities[k], "spins": self.spins[k], "bond_intact": self.bond_intact[k],
            **{name: v[k] for name, v in self.diagnostics.items()},
        }


_CORE = ("time", "step", "u", "theta", "vel", "omega", "bond_intact")


def frames_to_trajectory(frames: list[dict], scene_np: Scene, params: dict, config: dict, **kw) -> Trajectory:
    """Concatenate host frame dicts (each with a leading time axis) into a :class:`Trajectory`."""
    cat = {k: np.concatenate([f[k] for f in frames]) for k in frames[0]}
    x_ref = np.asarray(scene_np.x_ref, np.float64)
    return Trajectory(
        times=cat["time"].astype(np.float64),
        positions=x_ref[None] + cat["u"].astype(np.float64),
        angles=cat["theta"].astype(np.float64),
        velocities=cat["vel"].astype(np.float64),
        spins=cat["omega"].astype(np.float64),
        bond_intact=cat["bond_intact"].astype(bool),
        diagnostics={k: v for k, v in cat.items() if k not in _CORE},
        scene=scene_np,
        params=params,
        config=config,
        **kw,
    )


def add_floe_ids(frames: dict, scene_np: Scene) -> dict:
    """Add ``floe_id [T, N]`` (host): connected components of the intact bonds among the free
    particles (fixed coast particles and padding get -1; see ``diagnostics.floe_labels``)."""
    from .diagnostics import floe_labels

    if "damage" not in frames:
        return frames
    frames = dict(frames)
    frames["floe_id"] = np.stack(
        [floe_labels(scene_np, b, include_fixed=False)[1].astype(np.int32) for b in frames["bond_intact"]]
    ) if len(frames["bond_intact"]) else np.zeros((0, scene_np.n_particles), np.int32)
    return frames


def _largest_divisor_at_most(n: int, cap: int) -> int:
    for d in range(min(n, cap), 0, -1):
        if n % d == 0:
            return d
    return 1


def frame_schedule(config: Config, duration: float, dt: float, output_interval: float | None,
                   *, exact_dt: bool, rebuild_interval: float = 600.0) -> tuple[float, int, Config]:
    """Steps per frame, frames per chunk and contact rebuilds for a run of ``duration`` seconds.

    The number of frames is ``duration / output_interval`` rounded (at least 1), every frame the
    same number of steps, the fewest that cover ``duration``.  With ``exact_dt`` the timestep is
    kept and the run ends at or just after ``duration`` (less than one step per frame, or one
    rebuild period per frame when ``Config.contact_rebuild_steps`` is set, beyond it).  Otherwise
    ``dt`` is an upper bound (the automatic choice) and shrinks by the least amount that makes the
    last frame fall on ``duration``.  With contact, the broad phase is rebuilt about every
    ``rebuild_interval`` seconds of simulated time (every ``Config.contact_rebuild_steps`` steps
    when set), and the steps of a frame are a multiple of the rebuild period.

    Returns:
      ``(dt, n_frames, config)``, ``config`` with ``steps_per_frame``, ``frames_per_chunk`` (a
      divisor of ``n_frames``) and ``contact_rebuild_steps`` set.
    """
    if output_interval is None:
        output_interval = duration / 48.0
    if not output_interval > 0:
        raise ConfigError(f"output_interval = {output_interval!r}: must be > 0 [s]")
    n_frames = max(1, round(duration / output_interval))
    frame_s = duration / n_frames
    spf = max(1, math.ceil(frame_s / dt - 1e-9))
    rebuild = 0
    if config.contact:
        if config.contact_rebuild_steps:
            rebuild = config.contact_rebuild_steps
        else:  # the fewest rebuilds per frame that keep them rebuild_interval apart at most
            per_frame = max(1, math.ceil(frame_s / rebuild_interval - 1e-9))
            rebuild = max(1, math.ceil(spf / per_frame))
        spf = math.ceil(spf / rebuild) * rebuild
    if not exact_dt:
        dt = frame_s / spf
    fpc = _largest_divisor_at_most(n_frames, config.frames_per_chunk)
    return float(dt), int(n_frames), config.replace(
        steps_per_frame=int(spf), frames_per_chunk=int(fpc), contact_rebuild_steps=int(rebuild))


# ----------------------------------------------------------------------------- host driver
def run(
    scene: Scene,
    params: Params | None = None,
    forcing: Forcing | None = None,
    *,
    duration: float,
    dt: float | None = None,
    output_interval: float | None = None,
    config: Config | None = None,
    state: State | None = None,
    out: str | Path | None = None,
    keep_frames: bool = True,
    progress: bool | None = None,
    force: bool = False,
    dt_fraction: float = 0.5,
    metadata: dict | None = None,
    checkpoint: str | Path | None = None,
    checkpoint_every_s: float = 600.0,
    primed: bool = False,
    overwrite: bool = False,
) -> Trajectory:
    """Run ``scene`` for ``duration`` seconds.

    Args:
      scene: the scene (see :func:`seaice_jax.scene_from_polygons`).
      params: physical parameters (default: the paper's Table 1).
      forcing: wind, ocean, loads (default: none).
      duration: simulated time [s]; the last frame falls on it with the automatic ``dt``, and at
        most one step per frame after it with a given ``dt`` (see :func:`frame_schedule`).
      dt: timestep [s]; default ``dt_fraction`` x the stable estimate.  A ``dt`` above the estimate
        raises :class:`~seaice_jax.errors.TimestepError` unless ``force=True``.
      output_interval: time between frames [s] (default: ``duration / 48``), adjusted so that a
        whole number of equal frames covers ``duration``.
      config: static configuration (default: :meth:`Config.for_scene`); its ``steps_per_frame`` is
        set from ``output_interval``.
      state: initial state (default: at rest); e.g. read from an output file for a restart.
      out: netCDF file to stream frames to (written chunk by chunk to a temporary file beside it,
        renamed to ``out`` at the end, also after a divergence or an interrupt; memory stays flat
        when ``keep_frames=False``).  An existing ``out`` is refused before any work unless
        ``overwrite``.
      keep_frames: keep every frame in memory (else only the first and the last).
      progress: print a progress line to stderr (default: when stderr is a terminal or ``out``).
      force: run even if ``dt`` is above the stable estimate.
      metadata: extra global attributes for the output file (e.g. the command line).
      checkpoint: file for exact restart points (:mod:`seaice_jax.checkpoint`), written at the end of
        a chunk at most every ``checkpoint_every_s`` wall seconds and at the end of the run (also
        when it stops on a divergence or an interrupt).  Resume with :func:`resume`.
      primed: the given ``state`` already holds the forces of its configuration (a checkpoint's
        state): they are not recomputed.  Recomputing would advance the contact history a second
        time (the tangential spring and the ridging return map are history-dependent).

    Returns:
      a :class:`Trajectory` (with ``final_state`` and ``stats``).

    Raises:
      TimestepError, ConfigError, DivergenceError (its ``trajectory`` holds the frames before the
      divergence; the output file keeps them too).
    """
    from . import io  # local import: netCDF4 is only needed when writing
    from .timestep import stable_timestep

    params = (params or Params()).validate()
    forcing = forcing or Forcing()
    config = config or Config.for_scene(scene, forcing)
    if not (isinstance(duration, (int, float)) and duration > 0 and math.isfinite(duration)):
        raise ConfigError(f"duration = {duration!r}: must be a positive number of seconds")
    _check_forcing_shapes(scene, forcing)
    if not (isinstance(dt_fraction, (int, float)) and 0 < dt_fraction <= 1):
        raise ConfigError(f"dt_fraction = {dt_fraction!r}: must be in (0, 1] (a fraction of the stable estimate)")
    if out is not None:
        io.check_output_path(out, overwrite)
    if state is not None:
        _check_state_shapes(scene, state)
    show = progress if progress is not None else (sys.stderr.isatty() or out is not None)

    def stage(msg):  # one line per setup stage, with its wall time
        if show:
            print(f"  {msg}", file=sys.stderr, flush=True)

    t_est0 = _time.perf_counter()
    est = stable_timestep(scene, params, forcing, config)
    t_est = _time.perf_counter() - t_est0
    if dt is None:
        if not math.isfinite(est.dt_max):
            raise ConfigError("dt: no stable-timestep estimate for this scene (nothing limits it); give dt explicitly")
    else:
        if not (isinstance(dt, (int, float)) and dt > 0 and math.isfinite(dt)):
            raise ConfigError(f"dt = {dt!r}: must be a positive number of seconds")
        if dt > est.dt_max and not force:
            raise TimestepError(
                f"dt = {dt:.6g} s is above the stable-timestep estimate {est.dt_max:.6g} s "
                f"({est.limited_by}); use dt <= {est.dt_max:.6g} s or force=True (--force) to run anyway",
                dt=dt, dt_estimate=est.dt_max,
            )
    dt, n_frames, config = frame_schedule(config, duration, dt_fraction * est.dt_max if dt is None else dt,
                                          output_interval, exact_dt=dt is not None)
    spf, fpc = config.steps_per_frame, config.frames_per_chunk
    stage(f"timestep: dt = {dt:.4g} s (stable estimate {est.dt_max:.4g} s, {est.limited_by}); {n_frames} frames "
          f"of {spf} steps [{t_est:.1f} s]")
    if config.contact:
        from . import contact

        t_size0 = _time.perf_counter()
        config = contact.sized_config(config, scene)
        stage(f"contact buffers: {config.contact_capacity} pairs, {config.contact_narrow_capacity} narrow-phase, "
              f"{config.contact_clip_capacity} clip and {config.contact_wide_capacity} full-clip slots, skin "
              f"{config.contact_skin:.4g} m [{_time.perf_counter() - t_size0:.1f} s]")
    dtype = config.dtype

    scene_np = scene.to_numpy()
    d_scene = scene.astype(dtype)
    d_params = params.astype(dtype)
    d_forcing = forcing.astype(dtype)
    if state is None:
        state = initial_state(scene, dtype)
    state = prepare(config, state, d_scene)
    d_dt = jnp.asarray(dt, dtype)

    chunk = make_chunk(config)
    t_c0 = _time.perf_counter()
    compiled = jax.jit(chunk).lower(state, d_params, d_scene, d_forcing, d_dt).compile()
    if config.integrator == "verlet" and not primed:
        state = jax.jit(make_prime(config))(state, d_params, d_scene, d_forcing, d_dt)
    jax.block_until_ready(state)
    compile_s = _time.perf_counter() - t_c0
    stage(f"compiled the chunk ({fpc} frames x {spf} steps) [{compile_s:.1f} s]")

    params_dict = params.to_dict()
    config_dict = json_dict(config)
    meta = {"dt": dt, "dt_estimate": est.dt_max, "forcing": forcing.describe(), "physics": config.describe()}
    meta.update(metadata or {})
    writer = io.TrajectoryWriter(out, scene_np, params_dict, config_dict, meta, overwrite=overwrite) if out is not None else None

    first = jax.device_get(observe(config, state, d_scene))
    first = add_floe_ids({k: np.asarray(v)[None] for k, v in first.items()}, scene_np)
    kept = [first]
    if writer is not None:
        writer.append(first)
    last = first

    bar = _progress(show, float(state.time) + n_frames * spf * dt, scene.n_active, t_start=float(state.time))
    n_chunks = n_frames // fpc
    n_active = scene.n_active
    t_run0 = _time.perf_counter()
    steps_done = 0
    t_end = float(state.time) + n_frames * spf * dt
    schedule = {"dt": dt, "dt_estimate": est.dt_max, "output_interval": spf * dt, "t_end": t_end,
                "out": None if out is None else str(out)}
    t_ckpt = _time.perf_counter()
    good_state = state  # the last state that finished a chunk without diverging
    chunk_log = []  # per chunk: simulated time, wall seconds since the start, steps, broken bonds
    try:
        for _ in range(n_chunks):
            saved = state
            state, frames = compiled(state, d_params, d_scene, d_forcing, d_dt)
            while config.contact and _contact_overflowed(state):
                # a capacity change is a deliberate host-side reallocation and recompilation
                from . import contact

                config = contact.grow(config, state)
                print(f"seaice_jax: a contact buffer overflowed at t = {float(saved.time):.6g} s; redoing the "
                      f"chunk with capacity {config.contact_capacity} pairs, skin {config.contact_skin:.4g} m",
                      file=sys.stderr)
                saved = contact.resize_history(config, saved, d_scene)
                chunk = make_chunk(config)
                compiled = jax.jit(chunk).lower(saved, d_params, d_scene, d_forcing, d_dt).compile()
                state, frames = compiled(saved, d_params, d_scene, d_forcing, d_dt)
            frames = add_floe_ids({k: np.asarray(v) for k, v in jax.device_get(frames).items()}, scene_np)
            bad_step = int(state.bad_step)
            if bad_step >= 0:
                good = frames["step"] < bad_step
                frames = {k: v[good] for k, v in frames.items()}
                if good.any():
                    if writer is not None:
                        writer.append(frames)
                    kept.append(frames)
                    last = frames
                _raise_divergence(state, bad_step, dt, est, scene_np, last,
                                  kept if keep_frames else [first, {k: v[-1:] for k, v in last.items()}],
                                  params_dict, config_dict, out, config)
            steps_done += fpc * spf
            good_state = state
            if checkpoint is not None and _time.perf_counter() - t_ckpt >= checkpoint_every_s:
                from . import checkpoint as ckpt

                ckpt.save(checkpoint, state, config, schedule)
                t_ckpt = _time.perf_counter()
            if writer is not None:
                writer.append(frames)
            if keep_frames:
                kept.append(frames)
            last = frames
            elapsed = _time.perf_counter() - t_run0
            n_broken = int(np.sum(np.asarray(scene_np.bond_active) & ~frames["bond_intact"][-1]))
            chunk_log.append({"time_s": float(frames["time"][-1]), "wall_s": elapsed, "steps": steps_done,
                              "broken_bonds": n_broken})
            bar.update(float(frames["time"][-1]), steps_done / max(elapsed, 1e-12), n_active, n_broken)
    finally:
        bar.close()
        if writer is not None:
            writer.close()
        if checkpoint is not None:
            from . import checkpoint as ckpt

            ckpt.save(checkpoint, good_state, config, schedule)
    wall = _time.perf_counter() - t_run0
    stats = {
        "dt": dt, "dt_estimate": est.dt_max, "estimate": str(est), "steps": steps_done,
        "frames": n_frames + 1, "compile_s": compile_s, "estimate_s": t_est, "wall_s": wall,
        "steps_per_s": steps_done / wall if wall > 0 else float("nan"),
        "particle_steps_per_s": steps_done * n_active / wall if wall > 0 else float("nan"),
        "n_particles": n_active, "n_bonds": scene.n_active_bonds, "precision": config.precision, "chunks": chunk_log,
        "device": jax.devices()[0].device_kind, "physics": config.describe(),
    }
    frames_list = kept if keep_frames else [first, {k: v[-1:] for k, v in last.items()}]
    return frames_to_trajectory(frames_list, scene_np, params_dict, config_dict, final_state=state, stats=stats)


def resume(scene: Scene, params: Params | None, forcing: Forcing | None, from_checkpoint: str | Path, *,
           frames_per_chunk: int | None = None, **kw) -> Trajectory:
    """Continue a run from its checkpoint file ``from_checkpoint`` (written by :func:`run` with
    ``checkpoint=``) to its end time.

    The state (with its contact and fracture history), the Config (grown buffers included), the
    timestep and the frame interval are the checkpoint's, so the continued run is the run that
    was stopped.  ``frames_per_chunk`` may differ from the stopped run's (chunks only group the
    steps between host checks: shorter chunks give finer progress, restart points and cheaper redos
    of a chunk whose buffers overflowed).  ``kw`` go to :func:`run` (``out``, ``progress``,
    ``checkpoint`` for further restart points, ...); ``duration`` defaults to what remains.
    """
    from . import checkpoint as ckpt

    state, config, sched = ckpt.load(from_checkpoint)
    if frames_per_chunk is not None:
        config = config.replace(frames_per_chunk=int(frames_per_chunk))
    remaining = sched["t_end"] - float(state.time)
    if "duration" not in kw and not remaining > 0.5 * sched["dt"]:
        raise ConfigError(f"checkpoint {str(from_checkpoint)!r}: the run already ended (t = {float(state.time):.6g} s, "
                          f"end {sched['t_end']:.6g} s)")
    kw.setdefault("duration", remaining)
    return run(scene, params, forcing, dt=sched["dt"], output_interval=sched["output_interval"], config=config,
               state=state, force=True, primed=True, **kw)


def _contact_overflowed(state) -> bool:
    from . import contact

    return bool(contact.overflowed(state))


def json_dict(config: Config) -> dict:
    return dataclasses.asdict(config)


def _check_state_shapes(scene: Scene, state: State):
    """A ``state`` of another scene is a one-line error, not a broadcasting traceback inside jit."""
    n, b = scene.n_particles, scene.n_bonds
    got_n, got_b = int(np.shape(state.u)[0]), int(np.shape(state.bond_intact)[0])
    if (got_n, got_b) != (n, b):
        raise ConfigError(f"state: {got_n} particle and {got_b} bond slots, but the scene has {n} and {b}; "
                          "a state belongs to the scene it was made from")


def _check_forcing_shapes(scene: Scene, forcing: Forcing):
    n = scene.n_particles
    for name, shape in (("body_force", (n, 2)), ("body_moment", (n,)), ("boundary_velocity", (n, 2))):
        v = getattr(forcing, name)
        if v is not None and tuple(np.shape(v)) != shape:
            raise ConfigError(f"forcing.{name}: shape {tuple(np.shape(v))}, expected {shape} (particle capacity)")


def _raise_divergence(state, bad_step, dt, est, scene_np, last, frames_list, params_dict, config_dict, out, config):
    p = int(state.bad_particle)
    t_bad = bad_step * dt
    xy = np.asarray(scene_np.x_ref[p]) + np.asarray(last["u"][-1][p], np.float64)
    traj = frames_to_trajectory(frames_list, scene_np, params_dict, config_dict, final_state=None)
    where = f"; the {traj.n_frames} frames up to t = {traj.times[-1]:.6g} s are kept"
    if out is not None:
        where += f" in {out}"
    raise DivergenceError(
        f"run diverged at step {bad_step} (t = {t_bad:.6g} s = {t_bad / 3600:.4g} h): particle {p} "
        f"(last good position x = {xy[0]:.6g} m, y = {xy[1]:.6g} m) became non-finite or faster than "
        f"max_speed = {config.max_speed:g} m/s; dt = {dt:.6g} s against a stable estimate of "
        f"{est.dt_max:.6g} s{where}",
        step=bad_step, time=t_bad, particle=p, trajectory=traj,
    )


class _progress:
    """A progress line on stderr (tqdm) with simulated time, steps/s and particle-steps/s."""

    def __init__(self, show: bool, t_end: float, n_particles: int, t_start: float = 0.0):
        self.bar = None
        if show:
            from tqdm import tqdm

            # a resumed run starts the bar at its start time (absolute simulated time on both ends)
            self.bar = tqdm(total=round(t_end / 3600.0, 6), initial=round(t_start / 3600.0, 6), unit="h",
                            unit_scale=False, file=sys.stderr,
                            bar_format="{l_bar}{bar}| {n:.3f}/{total:.3f} h simulated [{elapsed}<{remaining}{postfix}]")
        self.t = t_start / 3600.0

    def update(self, t: float, steps_per_s: float, n_particles: int, broken: int):
        if self.bar is None:
            return
        self.bar.update(round(t / 3600.0 - self.t, 6))
        self.t = t / 3600.0
        self.bar.set_postfix_str(
            f"{steps_per_s:.3g} steps/s, {steps_per_s * n_particles:.3g} particle-steps/s, {broken} broken bonds",
            refresh=False,
        )

    def close(self):
        if self.bar is not None:
            self.bar.close()
