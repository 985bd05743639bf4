"""``seaice-jax ensemble``: one compiled rollout over members that differ in Params and seed.

    seaice-jax ensemble CONFIG.toml --vary c_min,c_max=32e3:48e3,40e3:56e3,48e3:64e3 [--vary E_b=4e8,6e8]
                        [--seeds K] [--out FILE.nc] [--hours H] [--quiet]

Each ``--vary NAMES=VALUES`` gives Params fields (comma-separated) and their values per member
(members comma-separated, the values of one member colon-separated, SI units); several ``--vary``
and ``--seeds K`` (K draws of the per-particle cohesion, seeds 0 to K-1) combine as a product.
Members are sharded over all local devices when they divide evenly.  The output has a ``member``
dimension and one ``member_NAME`` variable per varied field.  Exit status 3 when a member diverges,
130 when interrupted (the frames so far are kept).
"""

from __future__ import annotations

import itertools
import json
import shlex
import sys
import time
from pathlib import Path

import jax
import numpy as np

from .. import runconfig
from ..driver import cohesion_draws, largest_batch, run_ensemble
from ..errors import ConfigError, DivergenceError, RunInterrupted
from ..params import Params
from .run import check_flags, check_outputs, run_config


def add_ensemble_parser(sub):
    """Add the ``ensemble`` sub-command; returns its parser (``func=ensemble_command``)."""
    p = sub.add_parser("ensemble", help="run members that differ in Params fields or cohesion seed, side by side",
                       description="One compiled, vmapped rollout over the members; one netCDF output with a member "
                       "dimension.")
    p.add_argument("config", help="run configuration (TOML) or a scene file (netCDF from `seaice-jax init`)")
    p.add_argument("--vary", action="append", default=[], metavar="NAMES=VALUES",
                   help="Params fields and their values per member, e.g. c_min,c_max=32e3:48e3,40e3:56e3 "
                        "(repeatable; combined as a product)")
    p.add_argument("--seeds", type=int, default=0, metavar="K",
                   help="K draws of the per-particle cohesion (seeds 0..K-1) per combination (default: the scene's draw)")
    p.add_argument("--out", help="output netCDF file (default: the config's run.out with _ensemble)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    p.add_argument("--hours", type=float, help="simulated duration [h] (default: the config's run.hours)")
    p.add_argument("--precision", choices=("float32", "float64"), help="floating precision (default: config, else float64)")
    p.add_argument("--frames-per-chunk", type=int, help="frames per compiled chunk (default: the config's)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--summary-json", help="also write the run summary to this JSON file")
    p.add_argument("--memory-budget", type=float, metavar="GIB", help="report the largest batch whose compiled "
                   "program fits this memory [GiB] (from the measured bytes per member)")
    p.set_defaults(func=ensemble_command)
    return p


def parse_vary(texts: list[str]) -> list[dict]:
    """``--vary`` options -> one dict of Params overrides per member (the product of the options).

    Raises ConfigError naming the option and the bad part (unknown field, wrong count, not a number)."""
    known = set(Params.info())
    axes = []
    for text in texts:
        names_part, sep, values_part = text.partition("=")
        names = [n.strip() for n in names_part.split(",") if n.strip()]
        if not sep or not names or not values_part.strip():
            raise ConfigError(f"--vary {text!r}: expected NAMES=VALUES, e.g. c_min,c_max=32e3:48e3,40e3:56e3")
        unknown = [n for n in names if n not in known]
        if unknown:
            raise ConfigError(f"--vary {text!r}: unknown Params field(s) {unknown}; known: {sorted(known)}")
        members = []
        for group in values_part.split(","):
            vals = group.split(":")
            if len(vals) != len(names):
                raise ConfigError(f"--vary {text!r}: member {group!r} has {len(vals)} value(s) for {len(names)} "
                                  f"field(s) {names} (values of one member are colon-separated)")
            try:
                members.append({n: float(v) for n, v in zip(names, vals)})
            except ValueError:
                raise ConfigError(f"--vary {text!r}: member {group!r}: not a number") from None
        axes.append(members)
    return [dict(kv for d in combo for kv in d.items()) for combo in itertools.product(*axes)] if axes else [{}]


def ensemble_command(args) -> int:
    check_flags(args)  # every flag, output path and --vary value before the configuration is read
    if args.seeds < 0:
        raise ConfigError(f"--seeds = {args.seeds}: must be >= 0")
    overrides = parse_vary(args.vary)
    for ov in overrides:
        Params.from_dict(ov, where="--vary")
    if args.out is not None:
        check_outputs(args, args.out, "--out")
    elif args.summary_json is not None:
        check_outputs(args, None, "--out")
    cfg_path = Path(args.config)
    spec = (runconfig.from_dict(runconfig.scene_file_config(cfg_path), cfg_path) if runconfig.is_netcdf(cfg_path)
            else runconfig.load(cfg_path))
    seeds = list(range(args.seeds)) if args.seeds else [None]
    members, member_seeds = [], []
    for ov, seed in itertools.product(overrides, seeds):
        members.append(spec.params.replace(**ov).validate() if ov else spec.params)
        member_seeds.append(seed)
    if len(members) < 1:
        raise ConfigError("ensemble: no members")
    config = run_config(args, spec)
    hours = args.hours if args.hours is not None else spec.hours
    out = args.out
    if out is None and spec.out is not None:
        p = Path(spec.out)
        out = str(p.with_name(p.stem + "_ensemble" + p.suffix))
    if args.out is None and out is not None:
        runconfig.check_output(out, args.overwrite, "run.out")
    runconfig.check_frames(hours * 3600.0, spec.output_interval_s, f"{cfg_path.name}:run.output_interval_s")
    draws = cohesion_draws(spec.scene, [s for s in member_seeds]) if args.seeds else None
    varied = {k: [m[k] for m in [o for o, _ in itertools.product(overrides, seeds)]] for k in overrides[0]}
    if args.seeds:
        varied["cohesion_seed"] = [float(s) for s in member_seeds]
    print(f"seaice-jax ensemble {cfg_path}: {len(members)} members "
          f"({', '.join(f'{k} in {sorted(set(v))}' for k, v in varied.items()) or 'identical'}) on "
          f"{len(jax.local_devices())} {jax.local_devices()[0].platform} device(s)", file=sys.stderr)
    print(f"  scene: {spec.scene.n_active} particles, {spec.scene.n_active_bonds} bonds; {spec.forcing.describe()}",
          file=sys.stderr)
    print(f"  {config.describe()}", file=sys.stderr)
    t0 = time.perf_counter()
    meta = {"command_line": " ".join(shlex.quote(a) for a in sys.argv)}
    hint = None if out is None else f"seaice-jax run {cfg_path} --restart {out} --out NEW.nc"
    try:
        trajs, s = run_ensemble(spec.scene, members, spec.forcing, duration=hours * 3600.0, dt=spec.dt,
                                output_interval=spec.output_interval_s, config=config, out=out, keep_frames=False,
                                progress=not args.quiet, dt_fraction=spec.dt_fraction, metadata=meta,
                                varied=varied, overwrite=args.overwrite, cohesion_u=draws, resume_hint=hint,
                                force=spec.force)
    except DivergenceError as e:
        print(f"seaice-jax: {e}", file=sys.stderr)
        return 3
    except RunInterrupted as e:
        print(f"seaice-jax: {e}", file=sys.stderr)
        return 130
    active = np.asarray(spec.scene.bond_active)
    summary = {
        "config": str(cfg_path), "out": out, "members": len(members), "varied": varied,
        "simulated_h": float(trajs[0].times[-1] / 3600.0), "steps": s["steps"], "dt_s": s["dt"],
        "precision": s["precision"], "device": s["device"], "sharded_over": s["sharded_over"],
        "particles_per_member": s["n_particles"], "compile_s": round(s["compile_s"], 3),
        "run_wall_s": round(s["wall_s"], 3), "total_wall_s": round(time.perf_counter() - t0, 3),
        "aggregate_particle_steps_per_s": float(f"{s['particle_steps_per_s']:.4g}"),
        "broken_bonds": [int(np.sum(active & ~t.bond_intact[-1])) for t in trajs],
        "program_mib_per_member": None if s["program_bytes_per_member"] is None
        else round(s["program_bytes_per_member"] / 2**20, 3),
    }
    if args.memory_budget is not None and s["program_bytes_per_member"]:
        summary["largest_batch_in_budget"] = largest_batch(s["program_bytes_per_member"], args.memory_budget * 2**30)
    print("summary:", file=sys.stderr)
    for k, v in summary.items():
        print(f"  {k:30s} {v}", file=sys.stderr)
    if args.summary_json:
        Path(args.summary_json).write_text(json.dumps(summary, indent=2))
    return 0
