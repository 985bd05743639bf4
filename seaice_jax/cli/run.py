"""``seaice-jax run``: run a scene from a TOML configuration (or a scene file); frames stream to netCDF.

    seaice-jax run [CONFIG.toml | SCENE.nc] [--out FILE.nc [--overwrite]] [--hours H] [--output-interval S]
                   [--dt S] [--precision float32|float64] [--force] [--quiet]

Without CONFIG, ``run`` runs the default scene shipped with the package (a bonded sheet pushed by
wind against a fixed wall; ``seaice_jax/scenes/default.toml``).  Every flag, input file and output
path is checked before any compile (the flags and --out before the scene is even built): one line,
exit status 2; a given frame interval must divide the run.  Exit status 3 when the run diverges.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import time
from pathlib import Path

import jax
import numpy as np

from .. import forcing as forcing_mod
from .. import runconfig
from ..driver import restart, resume, run
from ..errors import ConfigError, DivergenceError, RunInterrupted


def add_run_parser(sub):
    """Add the ``run`` sub-command to an argparse sub-parsers object; returns its parser (``func=run_command``)."""
    p = sub.add_parser("run", help="run a scene from a TOML configuration (default: the built-in sheet)",
                       description="Run a scene; frames stream to a netCDF file.")
    p.add_argument("config", nargs="?", help="run configuration (TOML), or a scene file (netCDF from `seaice-jax "
                   "init`: run with fracture and contact under a wind ramp to --wind); default: the shipped default scene")
    p.add_argument("--out", help="output netCDF file (default: the config's run.out)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output file (default: refuse)")
    p.add_argument("--hours", type=float, help="simulated duration [h] (default: the config's run.hours)")
    p.add_argument("--wind", type=_vector, metavar="U,V", help="wind [m/s] reached after a 24 h ramp from rest "
                   "(replaces the config's [wind]; a scene file's default: 22,0)")
    p.add_argument("--dt", type=float, help="timestep [s] (default: --dt-fraction x the stable estimate)")
    p.add_argument("--output-interval", type=float, metavar="S", help="simulated seconds between two frames, a "
                   "divisor of the run (default: the config's run.output_interval_s, else 1/48 of the run)")
    p.add_argument("--dt-fraction", type=float, help="the automatic timestep as a fraction of the stable estimate "
                   "(default: the config's run.dt_fraction, else 0.5)")
    p.add_argument("--precision", choices=("float32", "float64"), help="floating precision (default: config, else float64)")
    p.add_argument("--force", action="store_true", help="run even if --dt is above the stable estimate")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--summary-json", help="also write the run summary to this JSON file")
    p.add_argument("--checkpoint", help="write exact restart points to this file (every --checkpoint-every "
                   "wall seconds, and when the run ends or stops)")
    p.add_argument("--checkpoint-every", type=float, default=600.0, help="wall seconds between restart points (default 600)")
    p.add_argument("--frames-per-chunk", type=int, help="frames per compiled chunk: the host checks, writes "
                   "and reports progress once per chunk (default: the config's run.frames_per_chunk, else 1: "
                   "progress per frame)")
    p.add_argument("--resume", help="continue the run saved in this checkpoint file to its end time (same "
                   "dt, frames and buffers); writes a new output file (--out)")
    p.add_argument("--restart", metavar="RUN.nc[:FRAME]", help="continue the run (single or ensemble) in this "
                   "output file from its frame FRAME (default: the last), exactly, to --hours (the run's end time: "
                   "the config's run.hours by default); writes a new output file (--out)")
    p.set_defaults(func=run_command)
    return p


def _vector(text: str) -> tuple[float, float]:
    try:
        u, v = (float(c) for c in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected two numbers U,V in m/s, e.g. 22,0") from None
    if not all(map(math.isfinite, (u, v))):
        raise argparse.ArgumentTypeError(f"{text!r}: expected finite numbers")
    return u, v


def check_flags(args):
    """The numeric flags, before any work: one-line ConfigErrors naming the flag and the value."""
    checks = (("hours", "--hours", "positive"), ("dt", "--dt", "positive"),
              ("output_interval", "--output-interval", "positive"), ("checkpoint_every", "--checkpoint-every",
                                                                    "positive"),
              ("dt_fraction", "--dt-fraction", "fraction"), ("frames_per_chunk", "--frames-per-chunk", "count"),
              ("memory_budget", "--memory-budget", "positive"))
    for attr, flag, kind in checks:
        v = getattr(args, attr, None)
        if v is None:
            continue
        if kind == "count":
            if v < 1:
                raise ConfigError(f"{flag} = {v}: must be >= 1")
            continue
        if not math.isfinite(v):
            raise ConfigError(f"{flag} = {v!r}: must be a finite number")
        if not v > 0:
            raise ConfigError(f"{flag} = {v!r}: must be > 0")
        if kind == "fraction" and v > 1:
            raise ConfigError(f"{flag} = {v!r}: must be in (0, 1] (a fraction of the stable estimate; to run above "
                              "it give --dt and --force)")


def check_outputs(args, out, out_flag: str):
    """Every file the command will write, before any work (the run's output, the summary, the
    restart points): one-line ConfigErrors naming the flag and the path."""
    if out is not None:
        runconfig.check_output(out, args.overwrite, out_flag)
    for flag, path in (("--summary-json", getattr(args, "summary_json", None)),
                       ("--checkpoint", getattr(args, "checkpoint", None))):
        if path is not None:
            runconfig.check_output(path, True, flag)


#: XLA's persistent compilation cache of the command line (``SEAICE_JAX_CACHE``: a folder, or "off")
DEFAULT_COMPILE_CACHE = Path.home() / ".cache" / "seaice_jax" / "xla"


def use_compile_cache() -> str | None:
    """The command line (an application; the library never does this) keeps compiled programs in
    XLA's persistent cache, so a second run of the same scene and settings skips most of its
    compile (on 2 CPU cores a contact + fracture chunk takes 20-40 s to compile).  The folder is
    ``$SEAICE_JAX_CACHE`` (``off``: no cache), default ``~/.cache/seaice_jax/xla``.  A cached
    program is the same executable: results do not change."""
    import os

    where = os.environ.get("SEAICE_JAX_CACHE", str(DEFAULT_COMPILE_CACHE))
    if where.lower() in ("off", "none", "0", ""):
        return None
    try:
        Path(where).mkdir(parents=True, exist_ok=True)
    except OSError:
        return None  # an unwritable cache folder only costs compile time
    jax.config.update("jax_compilation_cache_dir", where)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    return where


def run_config(args, spec):
    """The Config of a parsed run configuration under the CLI's ``--precision`` and
    ``--frames-per-chunk`` (float64 is switched on here: the application, not the library, chooses)."""
    precision = args.precision or spec.precision or "float64"
    if precision == "float64":
        jax.config.update("jax_enable_x64", True)
    use_compile_cache()
    config = spec.config(precision)
    if args.frames_per_chunk is not None:
        if args.frames_per_chunk < 1:
            raise ConfigError(f"--frames-per-chunk = {args.frames_per_chunk}: must be >= 1")
        config = config.replace(frames_per_chunk=args.frames_per_chunk)
    return config


def run_command(args) -> int:
    """Run ``seaice-jax run`` from parsed arguments; returns the exit status (0 ok, 3 diverged,
    130 interrupted with the frames so far written)."""

    check_flags(args)
    if args.resume and args.restart:
        raise ConfigError("--resume and --restart: give one (a checkpoint file, or a run's output file)")
    for flag, text in (("--resume", args.resume), ("--restart", args.restart)):
        if text:
            src = _restart_source(text)[0] if flag == "--restart" else Path(text)
            if src.is_dir():
                raise ConfigError(f"{flag} = {str(src)!r}: is a directory, expected a file")
            if not src.is_file():
                raise ConfigError(f"{flag} = {str(src)!r}: does not exist")
    if args.out is not None:  # before reading the configuration (a scene may take a while to build)
        check_outputs(args, args.out, "--out")
    cfg_path = Path(args.config) if args.config else runconfig.default_config_path()
    if args.wind is not None and runconfig.is_netcdf(cfg_path):
        spec = runconfig.from_dict(runconfig.scene_file_config(cfg_path, wind=args.wind), cfg_path)
    else:
        spec = runconfig.load(cfg_path)
        if args.wind is not None:
            spec.forcing = forcing_mod.Forcing(wind=forcing_mod.ramp(*args.wind, 24 * 3600.0), ocean=spec.forcing.ocean)
    config = run_config(args, spec)
    hours = args.hours if args.hours is not None else spec.hours
    dt = args.dt if args.dt is not None else spec.dt
    out = args.out if args.out is not None else spec.out
    if args.out is None:  # before any work: an existing file is never lost, an unwritable path is said now
        check_outputs(args, out, "run.out")
    interval = args.output_interval if args.output_interval is not None else spec.output_interval_s
    if not (args.restart or args.resume):  # a continued run keeps its own frame schedule
        where = ("--output-interval" if args.output_interval is not None
                 else f"{Path(spec.source).name}:run.output_interval_s")
        runconfig.check_frames(hours * 3600.0, interval, where,
                               "" if args.output_interval is not None else ", with --output-interval S")
    print(f"seaice-jax run {cfg_path}", file=sys.stderr)
    print(f"  scene: {spec.scene.n_active} particles ({spec.scene.n_free} free), "
          f"{spec.scene.n_active_bonds} bonds; {spec.forcing.describe()}", file=sys.stderr)
    print(f"  {config.describe()}", file=sys.stderr)
    t0 = time.perf_counter()
    meta = {"command_line": " ".join(shlex.quote(a) for a in sys.argv)}
    hint = None
    if out is not None:
        nxt = Path(out).with_name(Path(out).stem + "_continued" + Path(out).suffix)
        hint = f"seaice-jax run {shlex.quote(str(cfg_path))} --restart {shlex.quote(str(out))} --out {shlex.quote(str(nxt))}"
    try:
        if args.restart:
            src, frame = _restart_source(args.restart)
            if out is not None and Path(out).resolve() == src.resolve():
                raise ConfigError(f"--restart {args.restart}: give a new --out file ({str(src)!r} is the run's output)")
            res = restart(src, frame, params=spec.params, forcing=spec.forcing, t_end=hours * 3600.0, config=config,
                          out=out, keep_frames=False, progress=not args.quiet, metadata=meta,
                          overwrite=args.overwrite, resume_hint=hint)
            if isinstance(res, tuple):  # an ensemble's output
                trajs, s = res
                print(f"summary: {len(trajs)} members to t = {trajs[0].times[-1] / 3600:.4g} h in {out}; "
                      f"{s['steps']} steps, {s['particle_steps_per_s']:.4g} particle-steps/s", file=sys.stderr)
                return 0
            traj = res
        elif args.resume:
            if out == spec.out and out is not None:
                raise ConfigError(f"--resume: give a new --out file (the config's run.out {out!r} holds the "
                                  "first part of the run)")
            traj = resume(spec.scene, spec.params, spec.forcing, args.resume, out=out, keep_frames=False,
                          frames_per_chunk=args.frames_per_chunk,
                          progress=not args.quiet, metadata=meta, checkpoint=args.checkpoint,
                          checkpoint_every_s=args.checkpoint_every, overwrite=args.overwrite, resume_hint=hint)
        else:
            traj = run(
                spec.scene, spec.params, spec.forcing, duration=hours * 3600.0, dt=dt,
                output_interval=interval, config=config, out=out, keep_frames=False,
                progress=not args.quiet, force=args.force or spec.force, metadata=meta,
                dt_fraction=args.dt_fraction if args.dt_fraction is not None else spec.dt_fraction,
                checkpoint=args.checkpoint, checkpoint_every_s=args.checkpoint_every, overwrite=args.overwrite,
                resume_hint=hint,
            )
    except DivergenceError as e:
        print(f"seaice-jax: {e}", file=sys.stderr)
        return 3
    except RunInterrupted as e:
        print(f"seaice-jax: {e}", file=sys.stderr)
        return 130
    s = traj.stats
    speed = np.hypot(*traj.velocities[-1].T)
    free = np.asarray(traj.scene.active) & ~np.asarray(traj.scene.fixed)
    broken = int(np.sum(np.asarray(traj.scene.bond_active) & ~traj.bond_intact[-1]))
    summary = {
        "config": str(cfg_path), "out": out, "simulated_h": float(traj.times[-1] / 3600.0), "steps": s["steps"],
        "dt_s": s["dt"], "dt_estimate_s": s["dt_estimate"], "precision": s["precision"], "device": s["device"],
        "particles": s["n_particles"], "bonds": s["n_bonds"], "broken_bonds": broken,
        "estimate_s": round(s["estimate_s"], 3), "compile_s": round(s["compile_s"], 3),
        "steps_wall_s": round(s["steps_s"], 3), "output_wall_s": round(s["output_s"], 3),
        "run_wall_s": round(s["wall_s"], 3),
        "total_wall_s": round(time.perf_counter() - t0, 3), "steps_per_s": round(s["steps_per_s"], 1),
        "particle_steps_per_s": float(f"{s['particle_steps_per_s']:.4g}"),
        "chunks": s.get("chunks", []),
        "max_speed_m_s": float(speed[free].max()) if free.any() else 0.0,
        "mean_speed_m_s": float(speed[free].mean()) if free.any() else 0.0,
    }
    summary.update(_what_broke(traj))
    print("summary:", file=sys.stderr)
    for k, v in summary.items():
        if k != "chunks":  # per-chunk timings go to --summary-json only
            print(f"  {k:22s} {v}", file=sys.stderr)
    if args.summary_json:
        Path(args.summary_json).write_text(json.dumps(summary, indent=2))
    return 0


def _what_broke(traj) -> dict:
    """What broke, from the frames: bonds broken, when the first broke, the floes at the end (bonded
    clusters of free particles; single particles counted apart) -- printed as one line.  A run that
    starts from a state with broken bonds (``--restart`` / ``--resume`` after break-up) has no first
    break of its own: ``first_break_h`` is then None and ``broken_at_start`` says how many were."""
    real = np.asarray(traj.scene.bond_active)
    broken = (real[None] & ~np.asarray(traj.bond_intact)).sum(axis=1)
    at_start = int(broken[0])  # the first frame is the run's start state
    out = {"first_break_h": None, "broken_at_start": at_start, "floes": None, "single_particle_floes": None}
    if broken[-1] > 0 and at_start == 0:
        # the first chunk (a frame, by default) that ends with a broken bond; a run that streams to
        # a file keeps only its first and last frames in memory, but every chunk in its log
        chunks = [c for c in traj.stats.get("chunks", []) if c["broken_bonds"] > 0]
        t_first = chunks[0]["time_s"] if chunks else traj.times[int(np.argmax(broken > 0))]
        out["first_break_h"] = float(t_first / 3600.0)
    if "floe_id" in traj.diagnostics:
        free = np.asarray(traj.scene.active) & ~np.asarray(traj.scene.fixed)
        ids = np.asarray(traj.diagnostics["floe_id"][-1])[free]
        ids = ids[ids >= 0]
        if ids.size:
            _, sizes = np.unique(ids, return_counts=True)
            out["floes"], out["single_particle_floes"] = int(sizes.size), int((sizes == 1).sum())
    if broken[-1] == 0:
        msg = f"nothing broke: all {int(real.sum())} bonds intact after {traj.times[-1] / 3600:.3g} h"
    else:
        if at_start:
            msg = (f"{int(broken[-1])} of {int(real.sum())} bonds broken, {at_start} of them before this run's "
                   f"start (t = {traj.times[0] / 3600:.3g} h)")
        else:
            msg = f"{int(broken[-1])} of {int(real.sum())} bonds broke (the first by t = {out['first_break_h']:.3g} h)"
        if out["floes"] is not None:
            msg += f"; the ice is now {out['floes']} floes ({out['single_particle_floes']} of one particle)"
    print(f"what broke: {msg}", file=sys.stderr)
    return out


def _restart_source(text: str) -> tuple[Path, int]:
    """``RUN.nc[:FRAME]`` -> (path, frame); FRAME may be negative (-1: the last)."""
    path, sep, frame = text.rpartition(":")
    if sep and frame.lstrip("-").isdigit():
        return Path(path), int(frame)
    return Path(text), -1
