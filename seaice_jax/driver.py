"""The host driver: one protocol for single runs, ensembles and restarts.

Everything that happens between compiled chunks lives here, once:

* **prepare** -- checks of the inputs, the stable-timestep estimate (the smallest over the members
  of an ensemble), the frame schedule (:func:`frame_schedule`), the contact buffers sized on the
  scene, the device arrays, sharding of the members over the local devices, compilation;
* **the chunk loop** -- one compiled chunk (``rollout.make_chunk``; ``jax.vmap``-ed over the
  members of an ensemble) at a time, then on the host: buffer growth (a contact buffer that
  overflowed in any member is grown for all and the chunk redone from its start), divergence
  (the run stops with the step, time, particle and member, and keeps every frame before it),
  the output file (frames streamed chunk by chunk, with what an exact restart needs), restart
  points, a progress line, and interrupts (Ctrl-C or SIGTERM finishes the chunk in flight, writes
  it, closes the file and says how to continue).

Entry points: :func:`run` (one member), :func:`run_ensemble` (members side by side in one compiled
rollout), :func:`resume` (from a checkpoint file), :func:`restart` (from any frame of a run's
output), and :func:`drive` for callers with their own stopping rule (the calibration's
verification run).  The pure engine (``rollout.simulate``, ``rollout.make_chunk``, ``step``) does
not depend on this module and stays usable under ``jit``, ``grad`` and ``vmap``.
"""

from __future__ import annotations

import dataclasses
import math
import signal
import sys
import threading
import time as _time
from pathlib import Path
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from . import checkpoint as ckpt
from . import contact, contact_buffers, io
from .config import Config
from .errors import ConfigError, DivergenceError, RunInterrupted, TimestepError
from .forcing import Forcing
from .params import Params, stack
from .rollout import make_chunk, make_prime, observe
from .state import Scene, State, initial_state
from .step import prepare as _prepare_terms
from .timestep import stable_timestep
from .trajectory import RESTART_PREFIX, Trajectory, add_floe_ids, frames_to_trajectory


# ----------------------------------------------------------------------------- schedule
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


def json_dict(config: Config) -> dict:
    return dataclasses.asdict(config)


# ----------------------------------------------------------------------------- checks
def _check_state_shapes(scene: Scene, state: State, members: int | None = None):
    """A ``state`` of another scene is a one-line error, not a broadcasting traceback inside jit."""
    n, b = scene.n_particles, scene.n_bonds
    lead = () if members is None else (members,)
    got_u, got_b = tuple(np.shape(state.u)), tuple(np.shape(state.bond_intact))
    if got_u != lead + (n, 2) or got_b != lead + (b,):
        if got_u[len(lead):-1] != (n,) or got_b[len(lead):] != (b,):
            raise ConfigError(f"state: {got_u[-2] if len(got_u) > 1 else '?'} particle and "
                              f"{got_b[-1] if got_b else '?'} bond slots, but the scene has {n} and {b}; "
                              "a state belongs to the scene it was made from")
        raise ConfigError(f"state: leading shape {got_u[:-2]} for {members} members; give one state, or a batch "
                          f"with a leading axis of {members}")


def _check_forcing_shapes(scene: Scene, forcing: Forcing):
    n = scene.n_particles
    for name, shape in (("body_force", (n, 2)), ("body_moment", (n,)), ("boundary_velocity", (n, 2))):
        v = getattr(forcing, name)
        if v is not None and tuple(np.shape(v)) != shape:
            raise ConfigError(f"forcing.{name}: shape {tuple(np.shape(v))}, expected {shape} (particle capacity)")


def _positive(name: str, value) -> float:
    if isinstance(value, bool) or not (isinstance(value, (int, float)) and value > 0 and math.isfinite(value)):
        raise ConfigError(f"{name} = {value!r}: must be a positive number of seconds")
    return float(value)


# ----------------------------------------------------------------------------- the plan
@dataclasses.dataclass
class Plan:
    """What :func:`prepare` decided: the static configuration (buffers sized), timestep, frames."""

    config: Config
    dt: float
    dt_estimate: float
    limited_by: str
    n_frames: int
    estimate_s: float
    members: int | None  # None: a single run (no member axis); else the ensemble's size

    @property
    def n_chunks(self) -> int:
        return self.n_frames // self.config.frames_per_chunk


def prepare(scene: Scene, params: Sequence[Params], forcing: Forcing, config: Config, *, duration: float,
            dt: float | None, output_interval: float | None, dt_fraction: float = 0.5, force: bool = False,
            members: int | None = None, say: Callable[[str], None] = lambda s: None) -> Plan:
    """Host: check the inputs, estimate the stable timestep, lay out the frames, size the buffers.

    ``params`` holds one :class:`Params` per member (one for a single run); the timestep is
    ``dt_fraction`` x the smallest estimate over them unless ``dt`` is given (which must not exceed
    it unless ``force``).  Raises :class:`ConfigError` or :class:`TimestepError` naming the value.
    """
    duration = _positive("duration", duration)
    if output_interval is not None:  # checked before the estimate (which compiles)
        output_interval = _positive("output_interval", output_interval)
    if not (isinstance(dt_fraction, (int, float)) and 0 < dt_fraction <= 1):
        raise ConfigError(f"dt_fraction = {dt_fraction!r}: must be in (0, 1] (a fraction of the stable estimate)")
    if dt is not None:
        dt = _positive("dt", dt)
    _check_forcing_shapes(scene, forcing)
    t0 = _time.perf_counter()
    ests = {}
    for p in params:  # members that share their Params (a seed ensemble) share the estimate
        if p not in ests:
            ests[p] = stable_timestep(scene, p, forcing, config)
    est = min(ests.values(), key=lambda e: e.dt_max)
    t_est = _time.perf_counter() - t0
    if dt is None:
        if not math.isfinite(est.dt_max):
            raise ConfigError("dt: no stable-timestep estimate for this scene (nothing limits it); give dt explicitly")
    elif dt > est.dt_max and not force:
        who = "" if members is None else " (the smallest over the members)"
        raise TimestepError(
            f"dt = {dt:.6g} s is above the stable-timestep estimate {est.dt_max:.6g} s{who} "
            f"({est.limited_by}); use dt <= {est.dt_max:.6g} s or force=True (--force) to run anyway",
            dt=dt, dt_estimate=est.dt_max)
    dt_run, n_frames, config = frame_schedule(config, duration, dt_fraction * est.dt_max if dt is None else dt,
                                              output_interval, exact_dt=dt is not None)
    say(f"timestep: dt = {dt_run:.4g} s (stable estimate {est.dt_max:.4g} s, {est.limited_by}); {n_frames} frames "
        f"of {config.steps_per_frame} steps [{t_est:.1f} s]")
    if config.contact:
        t1 = _time.perf_counter()
        config = contact.sized_config(config, scene)
        say(f"contact buffers: {config.contact_capacity} pairs, {config.contact_narrow_capacity} narrow-phase, "
            f"{config.contact_clip_capacity} clip and {config.contact_wide_capacity} full-clip slots, skin "
            f"{config.contact_skin:.4g} m [{_time.perf_counter() - t1:.1f} s]")
    return Plan(config=config, dt=dt_run, dt_estimate=est.dt_max, limited_by=est.limited_by, n_frames=n_frames,
                estimate_s=t_est, members=members)


# ----------------------------------------------------------------------------- member axis
def _tree_member(tree, m: int):
    return jax.tree_util.tree_map(lambda x: x[m], tree)


def _fetch(tree):
    """Device -> host numpy.  In a multi-process run (``jax.distributed``) the members live on the
    devices of every process: an all-gather brings all of them to each process."""
    if jax.process_count() > 1 and any(isinstance(x, jax.Array) and not x.is_fully_addressable
                                       for x in jax.tree_util.tree_leaves(tree)):
        from jax.experimental import multihost_utils

        return jax.tree_util.tree_map(np.asarray, multihost_utils.process_allgather(tree, tiled=True))
    return jax.device_get(tree)


def _member_sharding(devices, multi: bool):
    """The sharding of the member axis over ``devices`` and a function that places a pytree with
    it (``axes``: a pytree prefix of 0 (sharded over members) / None (replicated); default all 0).
    In a multi-process run the values are this process's host copies (the same on every process)."""
    mesh = jax.sharding.Mesh(np.array(devices), ("member",))
    sharded = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("member"))
    replicated = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())

    def place(tree, axes=0):
        if axes is None or axes == 0:
            sh = sharded if axes == 0 else replicated
            return jax.tree_util.tree_map(lambda x: jax.device_put(np.asarray(x) if multi else x, sh), tree)
        shardings = jax.tree_util.tree_map(lambda a: sharded if a == 0 else replicated, axes,
                                           is_leaf=lambda a: a is None)
        return jax.tree_util.tree_map(lambda sh, x: jax.device_put(np.asarray(x) if multi else x, sh),
                                      shardings, tree, is_leaf=lambda a: a is None)

    return sharded, place


def _host_frames(frames, members: int | None) -> dict:
    """Device frames -> host numpy, time first: ``[F, ...]`` or ``[F, M, ...]`` for an ensemble."""
    host = _fetch(frames)
    if members is None:
        return {k: np.asarray(v) for k, v in host.items()}
    return {k: np.swapaxes(np.asarray(v), 0, 1) for k, v in host.items()}


def _with_floe_ids(frames: dict, scene_np: Scene, members: int | None) -> dict:
    if members is None:
        return add_floe_ids(frames, scene_np)
    if "damage" not in frames:
        return frames
    per = [add_floe_ids({"damage": frames["damage"][:, m], "bond_intact": frames["bond_intact"][:, m]},
                        scene_np)["floe_id"] for m in range(members)]
    return {**frames, "floe_id": np.stack(per, axis=1)}


def _member_frames(frames: dict, m: int | None) -> dict:
    return frames if m is None else {k: v[:, m] for k, v in frames.items()}


def _slice_frames(frames: dict, keep: np.ndarray) -> dict:
    return {k: v[keep] for k, v in frames.items()}


def _drop_restart(frames: dict) -> dict:
    return {k: v for k, v in frames.items() if not k.startswith(RESTART_PREFIX)}


# ----------------------------------------------------------------------------- interrupts
class _Interrupts:
    """Ctrl-C / SIGTERM during the chunk loop: the first one asks the loop to stop after the chunk
    in flight (it is finished, written and checkpointed); a second Ctrl-C stops at once.  Outside
    the main thread (where Python allows no handlers) the default behaviour stays."""

    def __init__(self, say: Callable[[str], None], what: str = "the chunk in flight"):
        self.requested = None
        self.say = say
        self.what = what
        self._old = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame):
        if self.requested is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.requested = signal.Signals(signum).name
        print(f"\nseaice_jax: {self.requested} received: finishing {self.what}, then writing and stopping "
              "(Ctrl-C again to stop at once)", file=sys.stderr, flush=True)

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)
        return False


# ----------------------------------------------------------------------------- progress
class _progress:
    """A progress line on stderr (tqdm) with simulated time, steps/s and particle-steps/s.

    On a terminal it redraws in place; otherwise (a log file) it prints a new line at most every
    ``log_every_s`` wall seconds, so a log keeps a readable history."""

    def __init__(self, show: bool, t_end: float, n_particles: int, t_start: float = 0.0, log_every_s: float = 30.0):
        self.bar = None
        self.log = None
        self.t = t_start / 3600.0
        self.t_end = t_end / 3600.0
        if not show:
            return
        if sys.stderr.isatty():
            from tqdm import tqdm

            # a resumed run starts the bar at its start time (absolute simulated time on both ends)
            self.bar = tqdm(total=round(self.t_end, 6), initial=round(self.t, 6), unit="h", unit_scale=False,
                            file=sys.stderr,
                            bar_format="{l_bar}{bar}| {n:.3f}/{total:.3f} h simulated [{elapsed}<{remaining}{postfix}]")
        else:
            self.log = {"every": log_every_s, "last": -math.inf, "t0": _time.perf_counter(), "h0": self.t}

    def update(self, t: float, steps_per_s: float, n_particles: int, broken: int):
        rate = (f"{steps_per_s:.3g} steps/s, {steps_per_s * n_particles:.3g} particle-steps/s, "
                f"{broken} broken bonds")
        h = t / 3600.0
        if self.bar is not None:
            self.bar.update(round(h - self.t, 6))
            self.bar.set_postfix_str(rate, refresh=False)
        elif self.log is not None:
            now = _time.perf_counter()
            if now - self.log["last"] >= self.log["every"] or h >= self.t_end - 1e-9:
                wall = now - self.log["t0"]
                left = (self.t_end - h) * wall / max(h - self.log["h0"], 1e-12)
                print(f"  {h:.3f}/{self.t_end:.3f} h simulated, {wall:.0f} s wall (about {left:.0f} s left); {rate}",
                      file=sys.stderr, flush=True)
                self.log["last"] = now
        self.t = h

    def close(self):
        if self.bar is not None:
            self.bar.close()


# ----------------------------------------------------------------------------- the loop
@dataclasses.dataclass
class Outcome:
    """What :func:`drive` returns: the final state, the frames kept, the plan (its config grown if
    a buffer overflowed) and the run's statistics."""

    state: State
    frames: list
    plan: Plan
    stats: dict
    stopped_early: bool = False


def drive(plan: Plan, scene: Scene, params: Sequence[Params], forcing: Forcing, state: State | None = None, *,
          primed: bool = False, writer=None, keep_frames: bool = True, show: bool = False,
          checkpoint: str | Path | None = None, checkpoint_every_s: float = 600.0,
          on_chunk: Callable[[dict], bool] | None = None, devices=None, resume_hint: str | None = None,
          cohesion_u=None, restart_fields: bool | None = None,
          say: Callable[[str], None] = lambda s: None) -> Outcome:
    """The chunk loop, for a single run (``plan.members is None``) or an ensemble.

    Args:
      plan: from :func:`prepare`.
      scene, forcing: shared by the members; params: one :class:`Params` per member.
      state: the initial state (single run), or a batch with a leading member axis (ensemble), or
        None (at rest; broadcast over the members).
      primed: ``state`` already holds the forces of its configuration (a checkpoint or a restart
        frame): they are not recomputed (recomputing would advance the contact history again).
      writer: an ``io.TrajectoryWriter`` (frames streamed chunk by chunk, restart fields included).
      keep_frames: keep every frame in memory (else only the first and the last).
      show: progress line and stage lines on stderr.
      checkpoint: file for exact restart points (single runs), every ``checkpoint_every_s`` wall s.
      on_chunk: called with the host frames of every chunk (``[F, ...]``, ``[F, M, ...]`` for an
        ensemble); returning True ends the run after that chunk (a caller's stopping rule).
      devices: shard the members over these devices (default: all local devices when the members
        divide evenly over them).
      resume_hint: the command that continues the run, printed when it is interrupted.
      cohesion_u: per-member uniform draws of the per-particle cohesion ``[M, N]`` (an ensemble
        over the seed of the draw; default: the scene's draw for every member).
      restart_fields: observe the restart fields of every frame (default: when there is a writer;
        under ``jax.distributed`` every process must compile the same program, so the caller says).

    Raises:
      DivergenceError (with ``step``, ``time``, ``particle``, ``member`` and the frames before it);
      RunInterrupted after Ctrl-C / SIGTERM (with the frames so far).
    """
    config, dt, nb = plan.config, plan.dt, plan.members
    batched = nb is not None
    dtype = config.dtype
    scene_np = scene.to_numpy()
    d_scene, d_forcing = scene.astype(dtype), forcing.astype(dtype)
    if batched:
        d_params = stack([p.astype(dtype) for p in params])
    else:
        (p0,) = params
        d_params = p0.astype(dtype)
    d_dt = jnp.asarray(dt, dtype)
    scene_axes = None  # vmap axes of the scene: shared by the members, but for a per-member cohesion draw
    if cohesion_u is not None:
        if not batched or np.shape(cohesion_u) != (nb, scene.n_particles):
            raise ConfigError(f"cohesion_u: shape {np.shape(cohesion_u)}, expected (members, particles) = "
                              f"({nb}, {scene.n_particles})")
        d_scene = dataclasses.replace(d_scene, cohesion_u=jnp.asarray(cohesion_u, dtype))
        leaves, treedef = jax.tree_util.tree_flatten(d_scene)
        scene_axes = jax.tree_util.tree_unflatten(
            treedef, [0 if leaf is d_scene.cohesion_u else None for leaf in leaves])
    if state is None:
        state = initial_state(scene, dtype)
    else:
        state = rebase_clock(state, dt)
    if batched and np.ndim(state.u) == 2:
        state = prepare_state(config, state, d_scene)
        state = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (nb,) + jnp.shape(x)), state)
    elif batched:
        state = jax.vmap(lambda s: prepare_state(config, s, d_scene))(state)
    else:
        state = prepare_state(config, state, d_scene)

    sharding = None
    multi = jax.process_count() > 1  # jax.distributed: the devices of every process
    host_scene = d_scene  # this process's copy, for host-side work (buffer resizing)
    if batched:
        devices = list(devices) if devices is not None else jax.devices()
        if len(devices) > 1 and nb % len(devices) == 0:
            sharding, place = _member_sharding(devices, multi)
            d_params, state = place(d_params), place(state)
            if multi:  # every input of the program must be a global array: the shared ones replicated
                d_scene = place(d_scene, scene_axes)
                d_forcing, d_dt = place(d_forcing, None), place(d_dt, None)
        elif multi:
            raise ConfigError(f"a multi-process ensemble of {nb} members over {len(devices)} devices: the members "
                              f"must divide evenly over the devices of all processes")
    elif multi:
        raise ConfigError("a single run under jax.distributed: run an ensemble (members shard over the processes)")

    restart = writer is not None if restart_fields is None else bool(restart_fields)

    def compile_chunk(cfg, st):
        raw = make_chunk(cfg, restart=restart)
        fn = jax.vmap(raw, in_axes=(0, 0, scene_axes, None, None)) if batched else raw
        return jax.jit(fn).lower(st, d_params, d_scene, d_forcing, d_dt).compile(), raw

    t_c0 = _time.perf_counter()
    # Ctrl-C during compilation: XLA finishes compiling (it cannot be stopped safely from Python),
    # then the run stops cleanly before its first step
    with _Interrupts(say, "the compilation") as irq_compile:
        compiled, chunk_fn = compile_chunk(config, state)
        if config.integrator == "verlet" and not primed:
            unprimed = state

            def primed_state(cfg, st):
                pf = make_prime(cfg)
                return jax.jit(jax.vmap(pf, in_axes=(0, 0, scene_axes, None, None)) if batched else pf)(
                    st, d_params, d_scene, d_forcing, d_dt)

            state = primed_state(config, unprimed)
            # the first forces with too small contact buffers: grow them and prime again
            while config.contact and contact_buffers.overflowed(_fetch(state) if multi else state):
                config = contact_buffers.grow(config, _fetch(state) if multi else state)
                print("seaice_jax: a contact buffer overflowed at the first forces; priming again with capacity "
                      f"{config.contact_capacity} pairs", file=sys.stderr)
                unprimed = contact_buffers.resize_history(config, _fetch(unprimed) if multi else unprimed, host_scene)
                if multi:
                    unprimed = place(unprimed)
                compiled, chunk_fn = compile_chunk(config, unprimed)
                state = primed_state(config, unprimed)
        jax.block_until_ready(state)
    compile_s = _time.perf_counter() - t_c0
    if irq_compile.requested is not None:
        if writer is not None:
            writer.close()
        hint = f"; start it again with: {resume_hint}" if resume_hint else ""
        raise RunInterrupted(f"run interrupted ({irq_compile.requested}) during compilation, before its first "
                             f"step: nothing was run{hint}", outcome=None)
    memory = _program_bytes(compiled)
    mem_txt = "" if memory is None else (f"; XLA buffers {memory / 2**20:.1f} MiB" +
                                         ("" if not batched else f", {memory / nb / 2**20:.2f} MiB per member"))
    say(f"compiled the chunk ({config.frames_per_chunk} frames x {config.steps_per_frame} steps"
        f"{'' if not batched else f', {nb} members'}) [{compile_s:.1f} s]{mem_txt}")

    obs = lambda s: observe(config, s, d_scene, restart)  # noqa: E731
    first = jax.jit(jax.vmap(obs) if batched else obs)(state)
    first = jax.tree_util.tree_map(lambda x: x[None], first) if not batched else \
        jax.tree_util.tree_map(lambda x: x[:, None], first)
    first = _with_floe_ids(_host_frames(first, nb), scene_np, nb)
    if writer is not None:
        writer.append(first, config)
    kept = [_drop_restart(first)]
    last = kept[0]

    n_active = scene.n_active * (nb or 1)
    t_start = float(np.max(_fetch(state.time)))
    t_end = t_start + plan.n_frames * config.steps_per_frame * dt
    schedule = {"dt": dt, "dt_estimate": plan.dt_estimate, "output_interval": config.steps_per_frame * dt,
                "t_end": t_end, "out": None if writer is None else str(writer.path)}
    if writer is not None:
        writer.set_schedule(schedule)
    bar = _progress(show, t_end, n_active, t_start=t_start)
    real_bonds = np.asarray(scene_np.bond_active)
    t_run0 = t_ckpt = _time.perf_counter()
    steps_done, grown, grown_ahead, resized, stopped_early = 0, 0, 0, 0, False
    host_s = 0.0  # wall seconds on the host after the chunks: frames fetched, floes labelled, output written
    good_state = state  # the last state that finished a chunk without diverging
    chunk_log = []  # per chunk: simulated time, wall seconds since the start, steps, broken bonds
    interrupted = None
    try:
        with _Interrupts(say) as irq:
            for _ in range(plan.n_chunks):
                saved, grown_before = state, grown
                if compiled is None:  # buffers resized after the last chunk: compiled only when needed
                    compiled, chunk_fn = compile_chunk(config, state)
                state, frames = compiled(state, d_params, d_scene, d_forcing, d_dt)
                h_state = _fetch(state) if multi else state  # what the host reads of the state
                while config.contact and contact_buffers.overflowed(h_state):
                    # a capacity change is a deliberate host-side reallocation and recompilation;
                    # grow() takes the largest need over the members, so all of them fit
                    config = contact_buffers.grow(config, h_state)
                    print(f"seaice_jax: a contact buffer overflowed at t = {float(np.max(_fetch(saved.time))):.6g} s; "
                          f"redoing the chunk with capacity {config.contact_capacity} pairs, skin "
                          f"{config.contact_skin:.4g} m", file=sys.stderr)
                    saved = contact_buffers.resize_history(config, _fetch(saved) if multi else saved, host_scene)
                    if multi:
                        saved = place(saved)
                    compiled, chunk_fn = compile_chunk(config, saved)
                    grown += 1
                    state, frames = compiled(saved, d_params, d_scene, d_forcing, d_dt)
                    h_state = _fetch(state) if multi else state
                jax.block_until_ready((state, frames))  # so that the host time below is the host's
                t_h0 = _time.perf_counter()
                frames = _with_floe_ids(_host_frames(frames, nb), scene_np, nb)
                host_s += _time.perf_counter() - t_h0
                bad = np.atleast_1d(np.asarray(h_state.bad_step))
                if np.any(bad >= 0):
                    m = int(np.argmin(np.where(bad >= 0, bad, np.iinfo(np.int64).max)))
                    bad_step = int(bad[m])
                    step_axis = frames["step"] if not batched else frames["step"][:, 0]
                    good = frames = _slice_frames(frames, step_axis < bad_step)
                    if len(good["time"]):
                        if writer is not None:
                            writer.append(good, config)
                        kept.append(_drop_restart(good))
                        last = kept[-1]
                    _raise_divergence(h_state, m if batched else None, bad_step, plan, scene_np, last,
                                      kept if keep_frames else [kept[0], {k: v[-1:] for k, v in last.items()}],
                                      params, config, writer)
                steps_done += config.frames_per_chunk * config.steps_per_frame
                # after the chunk: buffers near overflow grow now (a recompile, not a redone chunk);
                # slot buffers far above the need shrink, but not right after a growth (the need of a
                # breaking pack rises: shrinking then grew again in the next chunk, a redo each time)
                resize = contact_buffers.ahead(config, h_state) if config.contact else None
                if resize is not None:
                    grown_ahead += 1
                elif config.contact and grown_before == grown:
                    resize = contact_buffers.right_size(config, h_state)
                    resized += resize is not None
                if resize is not None:
                    config = resize
                    h_state = contact_buffers.resize_history(config, h_state, host_scene)
                    state = place(h_state) if multi else h_state
                    compiled = None  # recompiled before the next chunk, so a run's last chunk costs none
                good_state = h_state
                t_h0 = _time.perf_counter()
                if writer is not None:
                    writer.append(frames, config)
                host_s += _time.perf_counter() - t_h0
                frames = _drop_restart(frames)
                if keep_frames:
                    kept.append(frames)
                last = frames
                if checkpoint is not None and _time.perf_counter() - t_ckpt >= checkpoint_every_s:
                    ckpt.save(checkpoint, h_state, config, schedule)
                    t_ckpt = _time.perf_counter()
                elapsed = _time.perf_counter() - t_run0
                n_broken = int(np.sum(real_bonds & ~frames["bond_intact"][-1]))
                chunk_log.append({"time_s": float(np.max(frames["time"][-1])), "wall_s": elapsed,
                                  "steps": steps_done, "broken_bonds": n_broken})
                bar.update(float(np.max(frames["time"][-1])), steps_done / max(elapsed, 1e-12), n_active, n_broken)
                if on_chunk is not None and on_chunk(frames):
                    stopped_early = True
                    break
                if irq.requested is not None:
                    interrupted = irq.requested
                    break
    finally:
        bar.close()
        if writer is not None:
            writer.close()
        if checkpoint is not None:
            ckpt.save(checkpoint, good_state, config, schedule)
    wall = _time.perf_counter() - t_run0
    plan = dataclasses.replace(plan, config=config)
    stats = {
        "dt": dt, "dt_estimate": plan.dt_estimate, "estimate": plan.limited_by, "steps": steps_done,
        "frames": plan.n_frames + 1, "compile_s": compile_s, "estimate_s": plan.estimate_s, "wall_s": wall,
        "steps_per_s": steps_done / wall if wall > 0 else float("nan"),
        "particle_steps_per_s": steps_done * n_active / wall if wall > 0 else float("nan"),
        "n_particles": scene.n_active, "n_bonds": scene.n_active_bonds, "precision": config.precision,
        "chunks": chunk_log, "device": jax.devices()[0].device_kind, "physics": config.describe(),
        "members": nb or 1, "sharded_over": 1 if sharding is None else len(sharding.mesh.devices.ravel()),
        "buffer_growths": grown, "buffer_growths_ahead": grown_ahead, "buffer_shrinks": resized, "n_traces": chunk_fn_traces(chunk_fn),
        "output_s": host_s, "steps_s": wall - host_s,
        "program_bytes": memory, "program_bytes_per_member": None if memory is None else memory / (nb or 1),
    }
    frames_list = kept if keep_frames else [kept[0], {k: v[-1:] for k, v in last.items()}]
    out = Outcome(state=_fetch(state) if multi else state, frames=frames_list, plan=plan, stats=stats, stopped_early=stopped_early)
    if interrupted is not None:
        t_now = float(np.max(_fetch(state.time)))
        where = "" if writer is None else f"; the frames so far are in {writer.path}"
        hint = f"; continue with: {resume_hint}" if resume_hint else ""
        raise RunInterrupted(f"run interrupted ({interrupted}) at t = {t_now:.6g} s = {t_now / 3600:.4g} h after "
                             f"{steps_done} steps{where}{hint}", outcome=out)
    return out


def _program_bytes(compiled) -> int | None:
    """Bytes XLA assigns to a compiled program (temporaries + arguments + outputs), or None where
    the backend does not say."""
    try:
        m = compiled.memory_analysis()
        return int(m.temp_size_in_bytes + m.argument_size_in_bytes + m.output_size_in_bytes)
    except Exception:  # not every backend / version reports it
        return None


def largest_batch(bytes_per_member: float, budget_bytes: float, fixed_bytes: float = 0.0) -> int:
    """The most members whose program fits ``budget_bytes`` (from a measured ``bytes_per_member``,
    e.g. ``stats["program_bytes_per_member"]``, and the members' shared ``fixed_bytes``)."""
    if not bytes_per_member > 0:
        raise ConfigError(f"bytes_per_member = {bytes_per_member!r}: must be > 0")
    return max(0, int((budget_bytes - fixed_bytes) // bytes_per_member))


def chunk_fn_traces(fn) -> int | None:
    n = getattr(fn, "n_traces", None)
    return None if n is None else n[0]


def rebase_clock(state: State, dt: float) -> State:
    """A state whose clock ``time = time0 + step dt`` was counted with another ``dt`` (the final
    state of a run at another step, e.g. a run continued at a new ``dt``) restarts its count:
    ``time0 = time``, ``step = 0``.  The step computes ``t = time0 + (step + 1) dt``, so without this
    the frame times, the forcing's time and a divergence report would all be wrong.  A state counted
    with this ``dt`` (an exact restart: a checkpoint, a restart frame) is returned unchanged, so
    that it continues bit for bit."""
    time, time0, step = (np.asarray(x) for x in _fetch((state.time, state.time0, state.step)))
    counted = time0 + step.astype(time.dtype) * np.asarray(dt, time.dtype)
    if np.all(np.abs(counted - time) <= 1e-12 * np.maximum(np.abs(time), abs(float(dt)))):
        return state
    return state.replace(time0=jnp.asarray(time, state.time.dtype), step=jnp.zeros_like(state.step))


def prepare_state(config: Config, state: State, d_scene) -> State:
    """``step.prepare`` (the history of the traced terms, added where missing)."""
    return _prepare_terms(config, state, d_scene)


def _raise_divergence(state, member, bad_step, plan, scene_np, last, frames_list, params, config, writer):
    dt = plan.dt
    st = state if member is None else _tree_member(state, member)
    p = int(st.bad_particle)
    t_bad = float(st.time0) + bad_step * dt
    u_last = last["u"][-1] if member is None else last["u"][-1][member]
    xy = np.asarray(scene_np.x_ref[p]) + np.asarray(u_last[p], np.float64)
    traj = frames_to_trajectory([_member_frames(f, member) for f in frames_list], scene_np,
                                params[member or 0].to_dict(), json_dict(config))
    # the frames kept: in the output file all of them (in memory perhaps only the first and last)
    kept = traj.n_frames if writer is None else int(writer.n)
    where = f"; the {kept} frames up to t = {traj.times[-1]:.6g} s are kept"
    if writer is not None:
        where += f" in {writer.path}"
    who = "" if member is None else f"ensemble member {member}: "
    raise DivergenceError(
        f"{who}run diverged at step {bad_step} (t = {t_bad:.6g} s = {t_bad / 3600:.4g} h): particle {p} "
        f"(last good position x = {xy[0]:.6g} m, y = {xy[1]:.6g} m) became non-finite or faster than "
        f"max_speed = {config.max_speed:g} m/s; dt = {dt:.6g} s against a stable estimate of "
        f"{plan.dt_estimate:.6g} s{where}",
        step=bad_step, time=t_bad, particle=p, trajectory=traj, member=member,
    )


# ----------------------------------------------------------------------------- entry points
def _stage_printer(show: bool):
    def say(msg):  # one line per setup stage, with its wall time
        if show:
            print(f"  {msg}", file=sys.stderr, flush=True)

    return say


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
    resume_hint: str | None = None,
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
      state: initial state (default: at rest); e.g. from :func:`restart_state`.
      out: netCDF file to stream frames to (written chunk by chunk to a temporary file beside it,
        renamed to ``out`` at the end, also after a divergence or an interrupt; memory stays flat
        when ``keep_frames=False``).  Every frame carries what an exact restart from it needs
        (:func:`restart`).  An existing ``out`` is refused before any work unless ``overwrite``.
      keep_frames: keep every frame in memory (else only the first and the last).
      progress: print progress to stderr (default: when stderr is a terminal or ``out`` is given).
      force: run even if ``dt`` is above the stable estimate.
      metadata: extra global attributes for the output file (e.g. the command line).
      checkpoint: file for exact restart points (:mod:`seaice_jax.checkpoint`), written at the end of
        a chunk at most every ``checkpoint_every_s`` wall seconds and at the end of the run (also
        when it stops on a divergence or an interrupt).  Resume with :func:`resume`.
      primed: the given ``state`` already holds the forces of its configuration (a checkpoint's or
        a restart frame's state): they are not recomputed.
      resume_hint: the command that continues this run, printed if it is interrupted.

    Returns:
      a :class:`~seaice_jax.trajectory.Trajectory` (with ``final_state`` and ``stats``).

    Raises:
      TimestepError, ConfigError, DivergenceError (its ``trajectory`` holds the frames before the
      divergence; the output file keeps them too), RunInterrupted (Ctrl-C or SIGTERM: the chunk in
      flight is finished and written first).
    """
    params = (params or Params()).validate()
    forcing = forcing or Forcing()
    config = config or Config.for_scene(scene, forcing)
    if out is not None:
        io.check_output_path(out, overwrite)
    if state is not None:
        _check_state_shapes(scene, state)
    show = progress if progress is not None else (sys.stderr.isatty() or out is not None)
    say = _stage_printer(show)
    plan = prepare(scene, [params], forcing, config, duration=duration, dt=dt, output_interval=output_interval,
                   dt_fraction=dt_fraction, force=force, say=say)
    writer = _writer(out, scene, plan, [params], forcing, metadata, overwrite)
    try:
        res = drive(plan, scene, [params], forcing, state, primed=primed, writer=writer, keep_frames=keep_frames,
                    show=show, checkpoint=checkpoint, checkpoint_every_s=checkpoint_every_s,
                    resume_hint=resume_hint or _default_hint(out), say=say)
    except RunInterrupted as e:
        e.trajectory = None if e.outcome is None else _trajectories(e.outcome, scene, [params])[0]
        raise
    return _trajectories(res, scene, [params])[0]


def run_ensemble(
    scene: Scene,
    params: Sequence[Params],
    forcing: Forcing | None = None,
    *,
    duration: float,
    dt: float | None = None,
    output_interval: float | None = None,
    config: Config | None = None,
    state: State | None = None,
    force: bool = False,
    devices=None,
    out: str | Path | None = None,
    keep_frames: bool = True,
    progress: bool | None = False,
    dt_fraction: float = 0.5,
    metadata: dict | None = None,
    varied: dict | None = None,
    primed: bool = False,
    overwrite: bool = False,
    resume_hint: str | None = None,
    cohesion_u=None,
):
    """Run ``len(params)`` members side by side in one compiled, ``vmap``-ed rollout.

    Every member shares the scene, forcing, timestep and static configuration; anything in
    ``Params`` may differ (cohesion range, drag, beam modulus, ...) and so may the scene's
    per-particle cohesion draw (``Params.cohesion_seed``).  The protocol is :func:`run`'s: the
    timestep is ``dt_fraction`` x the smallest stable estimate over the members; a contact buffer
    that overflows in any member is grown for all and the chunk redone; a divergence stops the
    ensemble with the member, step, time and particle; Ctrl-C finishes the chunk in flight.

    Args:
      scene, forcing: shared by every member.
      params: one :class:`Params` per member.
      duration, dt, output_interval, force, dt_fraction, keep_frames, progress, metadata, overwrite,
        primed: as :func:`run`.
      state: initial states with a leading member axis (e.g. from :func:`restart_state` on an
        ensemble's output), or one state for all, or None (at rest).
      devices: shard the members over these devices (default: all devices -- those of every process
        under ``jax.distributed`` -- when the batch size is a multiple of their number, else one
        device).  Multi-host: call ``jax.distributed.initialize(...)`` in every process, then this
        function with the same arguments in every process; each process steps its share of the
        members, every process gets all the trajectories back, and process 0 writes ``out``.
      out: netCDF file with a ``member`` dimension (every frame variable ``[time, member, ...]``)
        and one variable per varied Params field.
      varied: ``{name: [value per member]}`` written to the output (default: the Params fields
        that differ between members).
      cohesion_u: the members' uniform draws of the per-particle cohesion ``[M, N]`` (an ensemble
        over the draw's seed, :func:`cohesion_draws`); default: the scene's draw for all.

    Returns:
      ``(trajectories, stats)``: one Trajectory per member, and the run's statistics (``members``,
      ``member_particle_steps_per_s``, ``sharded_over``, ``n_traces``).
    """
    if not params:
        raise ConfigError("run_ensemble: empty list of Params")
    params = [p.validate() for p in params]
    nb = len(params)
    forcing = forcing or Forcing()
    config = config or Config.for_scene(scene, forcing)
    if out is not None and jax.process_index() == 0:
        io.check_output_path(out, overwrite)
    if state is not None:
        _check_state_shapes(scene, state, nb if np.ndim(state.u) == 3 else None)
    show = (bool(progress) if progress is not None else (sys.stderr.isatty() or out is not None)) \
        and jax.process_index() == 0
    say = _stage_printer(show)
    plan = prepare(scene, params, forcing, config, duration=duration, dt=dt,
                   output_interval=output_interval or duration / 24.0, dt_fraction=dt_fraction, force=force,
                   members=nb, say=say)
    # under jax.distributed every process runs this function on the same inputs; the first one writes
    lead = jax.process_index() == 0
    writer = _writer(out if lead else None, scene, plan, params, forcing, metadata, overwrite, varied=varied,
                     cohesion_u=cohesion_u)
    try:
        res = drive(plan, scene, params, forcing, state, primed=primed, writer=writer, keep_frames=keep_frames,
                    show=show, devices=devices, resume_hint=resume_hint or _default_hint(out),
                    cohesion_u=cohesion_u, restart_fields=out is not None, say=say)
    except RunInterrupted as e:
        e.trajectories = None if e.outcome is None else _trajectories(e.outcome, scene, params)
        raise
    stats = dict(res.stats)
    stats["member_particle_steps_per_s"] = stats["particle_steps_per_s"]
    return _trajectories(res, scene, params), stats


def _default_hint(out) -> str | None:
    return None if out is None else f"seaice_jax.driver.restart({str(out)!r}, ...) or `seaice-jax run CONFIG --restart {out}`"


def varied_fields(params: Sequence[Params]) -> dict:
    """``{name: [value per member]}`` of the Params fields that differ between members."""
    dicts = [p.to_dict() for p in params]
    return {k: [d[k] for d in dicts] for k in dicts[0] if len({d[k] for d in dicts}) > 1}


def cohesion_draws(scene: Scene, seeds: Sequence[int]) -> np.ndarray:
    """``[len(seeds), N]`` uniform draws in [0, 1) of the per-particle cohesion, one per seed
    (``numpy.random.default_rng(seed)``; padding slots 0), for :func:`run_ensemble`'s ``cohesion_u``."""
    active = np.asarray(scene.active, bool)
    out = np.zeros((len(seeds), scene.n_particles))
    for k, seed in enumerate(seeds):
        out[k, active] = np.random.default_rng(int(seed)).random(int(active.sum()))
    return out


def _writer(out, scene, plan, params, forcing, metadata, overwrite, varied=None, cohesion_u=None):
    if out is None:
        return None
    meta = {"dt": plan.dt, "dt_estimate": plan.dt_estimate, "forcing": forcing.describe(),
            "physics": plan.config.describe()}
    meta.update(metadata or {})
    members = None
    if plan.members is not None:
        members = {"params": [p.to_dict() for p in params],
                   "varied": varied if varied is not None else varied_fields(params), "cohesion_u": cohesion_u}
    return io.TrajectoryWriter(out, scene.to_numpy(), params[0].to_dict(), json_dict(plan.config), meta,
                               overwrite=overwrite, members=members)


def _trajectories(res: Outcome, scene: Scene, params: Sequence[Params]) -> list:
    scene_np = scene.to_numpy()
    cfg = json_dict(res.plan.config)
    if res.plan.members is None:
        return [frames_to_trajectory(res.frames, scene_np, params[0].to_dict(), cfg, final_state=res.state,
                                     stats=res.stats)]
    return [frames_to_trajectory([_member_frames(f, m) for f in res.frames], scene_np, params[m].to_dict(), cfg,
                                 final_state=_tree_member(res.state, m), stats=res.stats)
            for m in range(res.plan.members)]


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


@dataclasses.dataclass
class RestartPoint:
    """A frame of a run's output made ready to continue from (:func:`restart_state`).

      scene; state (forces, clock and contact history; a leading member axis for an ensemble);
      config (the run's, with its buffers as they were at that frame); schedule (``dt`` [s],
      ``output_interval`` [s], ``t_end`` [s], ``time`` [s] of the frame, ``params``);
      member_params (the members' Params, or None); cohesion_u (the members' draws ``[M, N]``, or None).
    """

    scene: Scene
    state: State
    config: Config
    schedule: dict
    member_params: list | None
    cohesion_u: np.ndarray | None


def restart_state(path: str | Path, frame: int = -1, *, config: Config | None = None) -> RestartPoint:
    """The exact state of frame ``frame`` of a run's output, to continue from (a
    :class:`RestartPoint`).  With ``config`` given, its physics switches are checked against the
    file's and its ``frames_per_chunk`` is used."""
    rec = io.read_restart(path, frame)
    file_cfg = Config(**rec["config"])
    if config is not None:
        for name in ("bonds", "wind", "ocean_drag", "spin_drag", "contact", "fracture", "fracture_mode",
                     "beam_section", "precision", "integrator"):
            if getattr(config, name) != getattr(file_cfg, name):
                raise ConfigError(f"restart from {str(path)!r}: config.{name} = {getattr(config, name)!r} but the run "
                                  f"in the file has {getattr(file_cfg, name)!r}; a restart continues the same run")
        file_cfg = file_cfg.replace(frames_per_chunk=config.frames_per_chunk)
    scene = rec["scene"]
    dtype = file_cfg.dtype
    members = rec["members"]

    def build(m):
        kin = {k: (v if m is None else v[m]) for k, v in rec["frame"].items()}
        st = State(
            u=jnp.asarray(kin["u"], dtype), theta=jnp.asarray(kin["theta"], dtype),
            vel=jnp.asarray(kin["vel"], dtype), omega=jnp.asarray(kin["omega"], dtype),
            force=jnp.asarray(kin["force"], dtype), torque=jnp.asarray(kin["torque"], dtype),
            bond_intact=jnp.asarray(kin["bond_intact"]), time=jnp.asarray(kin["time"], dtype),
            time0=jnp.asarray(kin["time0"], dtype), step=jnp.asarray(kin["step"], jnp.int32),
            bad_step=jnp.asarray(-1, jnp.int32), bad_particle=jnp.asarray(-1, jnp.int32), extra={},
        )
        extra = {}
        if file_cfg.fracture:
            extra["fracture"] = {"sigma_1": jnp.asarray(kin["sigma_1"], dtype),
                                 "sigma_2": jnp.asarray(kin["sigma_2"], dtype)}
        if file_cfg.contact:
            hist = rec["contact"][0 if m is None else m]
            extra["contact"] = contact_buffers.restored_history(file_cfg, scene, dtype, hist, kin["skin"])
        return st.replace(extra=extra)

    if members is None:
        state = build(None)
    else:
        per = [build(m) for m in range(members)]
        state = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *per)
    member_params = None if members is None else [Params(**d) for d in rec["member_params"]]
    return RestartPoint(scene, state, file_cfg, rec["schedule"], member_params, rec["cohesion_u"])


def restart(path: str | Path, frame: int = -1, *, params: Params | None = None, forcing: Forcing | None = None,
            t_end: float | None = None, config: Config | None = None, **kw):
    """Continue the run in output file ``path`` from its frame ``frame`` (default: the last).

    The state comes back exactly (forces, clock, contact history, the buffers of that frame), with
    the run's timestep and frame interval, so a run of ``2T`` and a run of ``T`` restarted for
    ``T`` are the same run, bit for bit (same device and dtype).  ``t_end`` [s] is the run's end
    time (default: the schedule recorded in the file); the forcing is not stored in the file and
    must be given again (``forcing``; default none).  ``params`` default to the file's (an
    ensemble's members always take theirs).  ``kw`` go to :func:`run` or :func:`run_ensemble`
    (``out`` -- a new file --, ``progress``, ...).

    Returns what :func:`run` (single run) or :func:`run_ensemble` (an ensemble's output) returns.
    """
    rp = restart_state(path, frame, config=config)
    scene, state, cfg, sched, member_params = rp.scene, rp.state, rp.config, rp.schedule, rp.member_params
    t0 = sched["time"]
    t_end = sched["t_end"] if t_end is None else float(t_end)
    if not t_end - t0 > 0.5 * sched["dt"]:
        raise ConfigError(f"restart from {str(path)!r} frame {frame}: nothing left to run (frame time {t0:.6g} s, "
                          f"end time {t_end:.6g} s)")
    common = dict(duration=t_end - t0, dt=sched["dt"], output_interval=sched["output_interval"], config=cfg,
                  state=state, force=True, primed=True)
    if member_params is not None:
        return run_ensemble(scene, member_params, forcing, cohesion_u=rp.cohesion_u, **common, **kw)
    if params is None:
        params = Params(**sched["params"])
    return run(scene, params, forcing, **common, **kw)
