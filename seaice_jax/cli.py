"""The ``seaice-jax`` command line.

    seaice-jax run [CONFIG.toml] [--out FILE.nc] [--hours H] [--dt S] [--precision float32|float64]
                   [--force] [--quiet]

    seaice-jax init IMAGE --particles N [--landmask MASK] [--pixel-size M] --out scene.nc
    seaice-jax init --scene channel|nares --out scene.nc
    seaice-jax calibrate calibration/CONFIG.toml [--out fitted.toml]
    seaice-jax plot RUN.nc [--frame K] [--out FIG.png]

Without CONFIG, ``run`` runs the default scene shipped with the package (a bonded sheet pushed by
wind against a fixed wall; ``seaice_jax/scenes/default.toml``).
"""

from __future__ import annotations

import argparse
import json
import shlex
import math
import sys
import time
from pathlib import Path


def _run_parser(sub):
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
                   "and reports progress once per chunk (default: the config's run.frames_per_chunk, else 8)")
    p.add_argument("--resume", help="continue the run saved in this checkpoint file to its end time (same "
                   "dt, frames and buffers); writes a new output file (--out)")
    return p


def _vector(text: str) -> tuple[float, float]:
    import argparse

    try:
        u, v = (float(c) for c in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected two numbers U,V in m/s, e.g. 22,0") from None
    if not all(map(math.isfinite, (u, v))):
        raise argparse.ArgumentTypeError(f"{text!r}: expected finite numbers")
    return u, v


def _cmd_run(args) -> int:
    import jax

    from . import runconfig
    from .errors import ConfigError, DivergenceError
    from .rollout import run

    cfg_path = Path(args.config) if args.config else runconfig.default_config_path()
    if args.wind is not None and runconfig.is_netcdf(cfg_path):
        spec = runconfig.from_dict(runconfig.scene_file_config(cfg_path, wind=args.wind), cfg_path)
    else:
        spec = runconfig.load(cfg_path)
        if args.wind is not None:
            from . import forcing as forcing_mod

            spec.forcing = forcing_mod.Forcing(wind=forcing_mod.ramp(*args.wind, 24 * 3600.0), ocean=spec.forcing.ocean)
    precision = args.precision or spec.precision or "float64"
    if precision == "float64":
        jax.config.update("jax_enable_x64", True)  # the application (not the library) chooses
    config = spec.config(precision)
    if args.frames_per_chunk is not None:
        if args.frames_per_chunk < 1:
            raise ConfigError(f"--frames-per-chunk = {args.frames_per_chunk}: must be >= 1")
        config = config.replace(frames_per_chunk=args.frames_per_chunk)
    hours = args.hours if args.hours is not None else spec.hours
    dt = args.dt if args.dt is not None else spec.dt
    out = args.out if args.out is not None else spec.out
    if out is not None:  # before any work: an existing file is never lost
        from .io import check_output_path

        check_output_path(out, args.overwrite, "--out" if args.out is not None else "run.out")
    print(f"seaice-jax run {cfg_path}", file=sys.stderr)
    print(f"  scene: {spec.scene.n_active} particles ({spec.scene.n_free} free), "
          f"{spec.scene.n_active_bonds} bonds; {spec.forcing.describe()}", file=sys.stderr)
    print(f"  {config.describe()}", file=sys.stderr)
    t0 = time.perf_counter()
    meta = {"command_line": " ".join(shlex.quote(a) for a in sys.argv)}
    try:
        if args.resume:
            from .rollout import resume

            if out == spec.out and out is not None:
                raise ConfigError(f"--resume: give a new --out file (the config's run.out {out!r} holds the "
                                  "first part of the run)")
            traj = resume(spec.scene, spec.params, spec.forcing, args.resume, out=out, keep_frames=False,
                          frames_per_chunk=args.frames_per_chunk,
                          progress=not args.quiet, metadata=meta, checkpoint=args.checkpoint,
                          checkpoint_every_s=args.checkpoint_every, overwrite=args.overwrite)
        else:
            traj = run(
                spec.scene, spec.params, spec.forcing, duration=hours * 3600.0, dt=dt,
                output_interval=spec.output_interval_s, config=config, out=out, keep_frames=False,
                progress=not args.quiet, force=args.force or spec.force, metadata=meta,
                dt_fraction=args.dt_fraction if args.dt_fraction is not None else spec.dt_fraction,
                checkpoint=args.checkpoint, checkpoint_every_s=args.checkpoint_every, overwrite=args.overwrite,
            )
    except DivergenceError as e:
        print(f"seaice-jax: {e}", file=sys.stderr)
        return 3
    s = traj.stats
    import numpy as np

    speed = np.hypot(*traj.velocities[-1].T)
    free = np.asarray(traj.scene.active) & ~np.asarray(traj.scene.fixed)
    broken = int(np.sum(np.asarray(traj.scene.bond_active) & ~traj.bond_intact[-1]))
    summary = {
        "config": str(cfg_path), "out": out, "simulated_h": float(traj.times[-1] / 3600.0), "steps": s["steps"],
        "dt_s": s["dt"], "dt_estimate_s": s["dt_estimate"], "precision": s["precision"], "device": s["device"],
        "particles": s["n_particles"], "bonds": s["n_bonds"], "broken_bonds": broken,
        "compile_s": round(s["compile_s"], 3), "run_wall_s": round(s["wall_s"], 3),
        "total_wall_s": round(time.perf_counter() - t0, 3), "steps_per_s": round(s["steps_per_s"], 1),
        "particle_steps_per_s": float(f"{s['particle_steps_per_s']:.4g}"),
        "chunks": s.get("chunks", []),
        "max_speed_m_s": float(speed[free].max()) if free.any() else 0.0,
        "mean_speed_m_s": float(speed[free].mean()) if free.any() else 0.0,
    }
    print("summary:", file=sys.stderr)
    for k, v in summary.items():
        if k != "chunks":  # per-chunk timings go to --summary-json only
            print(f"  {k:22s} {v}", file=sys.stderr)
    if args.summary_json:
        Path(args.summary_json).write_text(json.dumps(summary, indent=2))
    return 0


def _plot_parser(sub):
    p = sub.add_parser("plot", help="figure of one frame of a run's output (speed, damage, stresses)")
    p.add_argument("output", help="a run's netCDF output")
    p.add_argument("--frame", type=int, default=-1, help="frame index (default: the last)")
    p.add_argument("--out", help="PNG file (default: OUTPUT with .png)")
    return p


def _cmd_plot(args) -> int:
    from .io import read_trajectory
    from .plots import frame_figure

    from .errors import ConfigError

    traj = read_trajectory(args.output)
    if not -traj.n_frames <= args.frame < traj.n_frames:
        raise ConfigError(f"--frame = {args.frame}: {args.output} has {traj.n_frames} frames "
                          f"(0 to {traj.n_frames - 1}, or -1 for the last)")
    out = args.out or str(Path(args.output).with_suffix(".png"))
    frame_figure(traj, args.frame, out)
    print(f"wrote {out}", file=sys.stderr)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="seaice-jax",
        description="Differentiable bonded discrete-element sea-ice model (West et al. 2022) in JAX.",
    )
    from . import __version__

    parser.add_argument("--version", action="version", version=f"seaice-jax {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    _run_parser(sub).set_defaults(func=_cmd_run)
    _plot_parser(sub).set_defaults(func=_cmd_plot)
    try:
        from .scene import cli_init
    except ImportError:
        cli_init = None
    if cli_init is not None:
        p = cli_init.add_init_parser(sub)
        if p is not None:
            p.set_defaults(func=cli_init.init_command)
    from . import calibrate

    calibrate.add_calibrate_parser(sub)  # sets func=calibrate_command
    return parser


def main(argv=None) -> int:
    from .errors import SeaIceError

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except SeaIceError as e:
        print(f"seaice-jax: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
