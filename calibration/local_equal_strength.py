"""Local fracture calibrated to the non-local model's uniaxial strengths, so that the two failure
rules can be compared at equal strength (issue 12: "non-local against local failure ... with the
local variant calibrated to the same uniaxial strengths").

    python calibration/local_equal_strength.py --out calibration/local_equal_strength.json   # ~10-20 min, 2 cores

1. The specimen of ``seaice-jax calibrate`` (154 km x 308 km, the scene pipeline), with its cell
   area set to that of the channel run being compared (``--channel-particles``: the channel's
   20,800 km^2 of ice over that many cells), since the measured strength depends on the particle size.
2. The non-local model (the paper's; Table 1): the full fracture run (``calibrate.verify``) in
   tension and in compression gives the peak strengths ``T_nl`` and ``C_nl``.
3. The local model (each bond tested on its own fibre stresses): one strength scale ``s`` multiplies
   the whole envelope (``c_min``, ``c_max``, ``sigma_Nt``, ``sigma_Nc``; ``mu`` unchanged), so its
   shape stays Table 1's.  ``s`` is fitted so that the local tensile peak equals ``T_nl``: fixed-point
   steps ``s <- s T_nl / T_local(s)`` (the peak is close to proportional to ``s``) until within
   ``--tolerance``; the compressive peak at that ``s`` is then measured and reported against ``C_nl``
   (one scale cannot match both unless the two rules have the same tension/compression ratio).

The result (``--out``, default ``out/calibration/local_equal_strength.json``) holds every run's
peak, strain at peak, broken bonds, wall time, and the fitted Params for the local model as a
``[params]`` table to paste into a run configuration.
"""
from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "out" / "calibration" / "local_equal_strength.json"
CHANNEL_ICE_AREA_M2 = 20_800e6  # experiments/channel/README.md: the ice region of the channel
SCALED = ("c_min", "c_max", "sigma_Nt", "sigma_Nc")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--channel-particles", type=int, default=500,
                    help="cells of the channel run to compare with (sets the specimen's cell area; default 500)")
    ap.add_argument("--tolerance", type=float, default=0.02, help="relative tolerance on the tensile peak (0.02)")
    ap.add_argument("--max-steps", type=int, default=5, help="fixed-point steps on s at most (5)")
    ap.add_argument("--strain-rate", type=float, default=1e-8, help="grip strain rate [1/s] (1e-8, as calibrate)")
    ap.add_argument("--out", default=None, help=f"result JSON (default {DEFAULT_OUT.relative_to(ROOT)})")
    return ap


def output_paths(args) -> list[Path]:
    return [Path(args.out) if args.out is not None else DEFAULT_OUT]


def scaled(params, s: float):
    return params.replace(**{k: getattr(params, k) * s for k in SCALED})


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.channel_particles < 50:
        raise SystemExit(f"local_equal_strength: --channel-particles = {args.channel_particles}: need at least 50")
    import jax

    jax.config.update("jax_enable_x64", True)  # the calibration runs in float64 (a script, not the library)
    from seaice_jax.calibrate.specimen import build_specimen
    from seaice_jax.calibrate.verify import verify
    from seaice_jax.params import Params

    out = output_paths(args)[0]
    t_all = time.perf_counter()
    cell = CHANNEL_ICE_AREA_M2 / args.channel_particles
    n_spec = int(round(154e3 * 308e3 / cell))
    spec = build_specimen(n_particles=n_spec)
    print(f"specimen: {spec.info['n_particles']} particles of {spec.info['mean_cell_area_m2'] / 1e6:.2f} km^2 "
          f"(channel with {args.channel_particles} cells: {cell / 1e6:.2f} km^2), {spec.info['n_bonds']} bonds")
    base = Params()
    runs = []

    def run(mode, load, s):
        t0 = time.perf_counter()
        local = mode == "local"
        r = verify(spec, scaled(base, s), load, strain_rate=args.strain_rate, fracture_mode=mode,
                   start_fraction=0.1 if local else 0.7, end_fraction=3.0 if local else 2.0,
                   frame_strain=None, progress=None)
        rec = {"mode": mode, "load": load, "strength_scale": s, "peak_stress_Pa": r["peak_stress"],
               "strain_at_peak": r["strain_at_peak"], "first_break_strain": r["first_break_strain"],
               "broken_bonds_at_peak": r["broken_bonds_at_peak"], "broken_bonds_final": r["broken_bonds_final"],
               "n_bonds": r["n_bonds"], "modulus_measured_Pa": r["modulus_measured"],
               "predicted_nonlocal_strength_Pa": r["predicted_strength"], "steps": int(r["steps"]),
               "wall_s": time.perf_counter() - t0}
        runs.append(rec)
        print(f"  {mode:8s} {load:11s} s = {s:.4f}: peak {r['peak_stress'] / 1e3:8.2f} kPa at strain "
              f"{r['strain_at_peak']:.3e}, {r['broken_bonds_at_peak']} bonds broken at the peak; {rec['wall_s']:.0f} s",
              flush=True)
        return r["peak_stress"]

    t_nl = run("nonlocal", "tension", 1.0)
    c_nl = run("nonlocal", "compression", 1.0)
    s, t_loc = 1.0, run("local", "tension", 1.0)
    steps = 0
    while abs(t_loc / t_nl - 1.0) > args.tolerance and steps < args.max_steps:
        s *= t_nl / t_loc
        t_loc = run("local", "tension", s)
        steps += 1
    converged = abs(t_loc / t_nl - 1.0) <= args.tolerance
    c_loc = run("local", "compression", s)
    fitted = scaled(base, s)
    res = {
        "what": "local fracture's envelope scaled by one factor s so that its uniaxial tensile peak equals the "
                "non-local model's (Table 1) on the same specimen",
        "command": "python calibration/local_equal_strength.py " + " ".join(argv or []),
        "specimen": {k: v for k, v in spec.info.items() if isinstance(v, (int, float, str))},
        "channel_particles": args.channel_particles,
        "nonlocal": {"tension_peak_Pa": t_nl, "compression_peak_Pa": c_nl, "ratio_C_over_T": c_nl / t_nl},
        "local": {"strength_scale": s, "converged": converged, "tension_peak_Pa": t_loc, "compression_peak_Pa": c_loc,
                  "ratio_C_over_T": c_loc / t_loc, "tension_over_nonlocal": t_loc / t_nl,
                  "compression_over_nonlocal": c_loc / c_nl},
        "fitted_params_local": {k: float(getattr(fitted, k)) for k in SCALED},
        "runs": runs, "tolerance": args.tolerance, "wall_s": time.perf_counter() - t_all,
        "device": str(jax.devices()[0]), "precision": "float64",
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1) + "\n")
    print(f"local strength scale s = {s:.4f} ({'converged' if converged else 'NOT converged'}): tension "
          f"{t_loc / 1e3:.2f} vs {t_nl / 1e3:.2f} kPa, compression {c_loc / 1e3:.2f} vs {c_nl / 1e3:.2f} kPa; "
          f"{res['wall_s'] / 60:.1f} min; wrote {out}")
    print("[params]  # local fracture at the non-local model's tensile strength\n" +
          "\n".join(f"{k} = {v:.6g}" for k, v in res["fitted_params_local"].items()))
    return 0 if converged and math.isfinite(c_loc) else 3


if __name__ == "__main__":
    raise SystemExit(main())
