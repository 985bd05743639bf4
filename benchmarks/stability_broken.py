"""The measured stability boundary of broken (contact-dominated) states, against the estimate.

    python benchmarks/stability_broken.py [--nx 20 --ny 15] [--spinup-h 3] [--steps 3000]

A pack of unbonded Voronoi floes (``sj.sheet(nx, ny)`` without bonds) is driven by a 22 m/s wind
against the fixed east wall for ``--spinup-h`` hours at a safe timestep (0.25 x the estimate), so
that every floe is pressed against its neighbours.  From that state, runs of ``--steps`` steps at
``dt = f x estimate`` are repeated with ``f`` bisected: a run is **unstable** if it diverges (a
non-finite or > max_speed state) or if its kinetic energy at the end exceeds ``--growth`` (default
10) times that of the run at the safe timestep.  An explicit instability grows exponentially, so
on a pack at rest the two outcomes are far apart (108 floes: 0.35 x at 1.25, 51 x at 1.41); on a pack
still creeping the energy can rise gradually with dt before anything explodes (300 floes: 0.9 x at
f = 1, 5 x at 2, 26 x at 4), so the ratios at every tried ``f`` are recorded, and ``--growth 2``
gives the stricter reading (the largest dt that does not change the pack's energy much).  Printed: the estimate and its parts, the stable /
unstable ``f`` bracket, and the kinetic energy at each tried ``f``.  Results go to ``--out``, by
default ``out/benchmarks/stability_broken.json`` at the repository root (git-ignored); the committed
records are ``benchmarks/results/stability_<state>.json``, written only when named with ``--out``.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _common import environment  # noqa: E402

OUT = HERE.parent / "out" / "benchmarks"  # the default: git-ignored


def kinetic_energy(traj, params, scene):
    import numpy as np

    m = params.rho_i * params.thickness * np.asarray(scene.area)
    inertia = params.rho_i * params.thickness * np.asarray(scene.second_moment)
    v, w = traj.velocities[-1], traj.spins[-1]
    return float(0.5 * np.sum(m * np.sum(v * v, axis=1)) + 0.5 * np.sum(inertia * w * w))


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--nx", type=int, default=20)
    ap.add_argument("--ny", type=int, default=15)
    ap.add_argument("--spinup-h", type=float, default=3.0)
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--growth", type=float, default=10.0)
    ap.add_argument("--equal-steps", dest="equal_time", action="store_false",
                    help="run --steps steps at every f (default: the same simulated time, --steps x the estimate)")
    ap.add_argument("--bisections", type=int, default=6)
    ap.add_argument("--fmax", type=float, default=8.0, help="largest dt / estimate tried")
    ap.add_argument("--also", type=float, nargs="*", default=[], help="further dt / estimate values to try "
                    "(e.g. the fraction a run uses), reported with the others")
    ap.add_argument("--checkpoint", help="start from this restart point of `seaice-jax run --checkpoint` "
                    "(e.g. Nares after break-up) instead of the spun-up pack; needs --config")
    ap.add_argument("--config", help="the run configuration (TOML) of --checkpoint")
    ap.add_argument("--out", default=str(OUT / "stability_broken.json"),
                    help="JSON file (default: out/benchmarks/stability_broken.json; the committed records are "
                         "benchmarks/results/stability_<state>.json)")
    return ap


def output_paths(args) -> list[Path]:
    """Every file a run with these arguments writes."""
    return [Path(args.out)]


def main(argv=None):
    args = build_parser().parse_args(argv)

    import jax
    import numpy as np

    jax.config.update("jax_enable_x64", True)  # the application chooses; the library never does
    import seaice_jax as sj
    from seaice_jax.errors import DivergenceError

    if args.checkpoint:
        from seaice_jax import checkpoint, runconfig

        if not args.config:
            raise SystemExit("--checkpoint needs --config (the run's TOML)")
        spec = runconfig.load(args.config)
        loose, params, forcing = spec.scene, spec.params, spec.forcing
        state, config, sched = checkpoint.load(args.checkpoint)
        config = config.replace(steps_per_frame=1, frames_per_chunk=1, contact_rebuild_steps=0)
        label = f"{args.checkpoint} at t = {float(state.time) / 3600:.3g} h"
    else:
        sheet = sj.sheet(args.nx, args.ny)
        loose = sj.scene_from_polygons(sj.scene.build.polygons_of(sheet), fixed=sheet.fixed, bonds="none")
        forcing = sj.Forcing(wind=sj.forcing.constant(22.0, 0.0))
        params = sj.Params()
        config = sj.Config.for_scene(loose, forcing)
        label = f"pressed pack of {loose.n_active} floes"
    est = sj.stable_timestep(loose, params, forcing, config)
    print(f"{label}; estimate: {est}", file=sys.stderr)
    if not args.checkpoint:
        t0 = time.perf_counter()
        spin = sj.run(loose, params, forcing, duration=args.spinup_h * 3600.0, dt=0.25 * est.dt_max,
                      output_interval=args.spinup_h * 3600.0, config=config, progress=False)
        state = spin.final_state
        print(f"spin-up {args.spinup_h} h in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    h = state.extra["contact"]
    n_touch = int(np.sum(np.asarray(h.f_n) > 0))
    broken = int(np.sum(np.asarray(loose.bond_active) & ~np.asarray(state.bond_intact)))
    print(f"start: {n_touch} pairs in contact, {broken} broken bonds", file=sys.stderr)

    def trial(f):
        dt = f * est.dt_max
        # the same simulated time for every f (--steps steps at f = 1), so that a state that is still
        # evolving (ice breaking up and speeding up) is compared at the same moment
        t = args.steps * est.dt_max if args.equal_time else args.steps * dt
        try:
            tr = sj.run(loose, params, forcing, duration=t, dt=dt, output_interval=t,
                        config=config, state=state, progress=False, force=True, primed=bool(args.checkpoint))
        except DivergenceError:
            return float("inf")
        return kinetic_energy(tr, params, loose)

    ke_ref = trial(0.25)
    tried = {0.25: ke_ref}

    def unstable(f):
        """Run at ``f``, record its kinetic energy, and say whether it grew past the threshold."""
        tried[f] = trial(f)
        print(f"  f = {f:.4g}: KE {tried[f]:.4g} J ({tried[f] / ke_ref:.3g} x the safe run)", file=sys.stderr)
        return tried[f] > args.growth * ke_ref

    for f in args.also:
        unstable(f)
    lo, hi, f = 0.25, None, 0.5
    while hi is None and f <= args.fmax:  # bracket by doubling
        if unstable(f):
            hi = f
        else:
            lo, f = f, 2.0 * f
    if args.also and args.bisections == 0:
        hi = None
    for _ in range(args.bisections if hi is not None else 0):
        f = 0.5 * (lo + hi)
        if unstable(f):
            hi = f
        else:
            lo = f
    rec = {"benchmark": "stability_broken", **environment(jax), "start": label, "pairs_in_contact": n_touch,
           "broken_bonds": broken, "particles": loose.n_active, "steps": args.steps,
           "spinup_h": args.spinup_h, "equal_time": args.equal_time, "estimate": str(est), "dt_estimate_s": est.dt_max,
           "dt_contact_s": est.dt_contact, "stable_f": lo, "unstable_f": hi,
           "stable_dt_s": lo * est.dt_max, "unstable_dt_s": None if hi is None else hi * est.dt_max,
           "growth_threshold": args.growth,
           "kinetic_energy_J": {f"{k:.6g}": v for k, v in sorted(tried.items())},
           "kinetic_energy_ratio": {f"{k:.6g}": v / ke_ref for k, v in sorted(tried.items())}}
    print(json.dumps(rec, indent=1))
    (path,) = output_paths(args)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(rec, indent=2))


if __name__ == "__main__":
    main()
