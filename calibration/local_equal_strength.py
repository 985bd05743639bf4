"""Local fracture calibrated to the non-local model's uniaxial strengths, so that the two failure
rules can be compared at equal strength (issue 12: "non-local against local failure ... with the
local variant calibrated to the same uniaxial strengths").

    python calibration/local_equal_strength.py --out calibration/local_equal_strength.json   # ~10-20 min, 2 cores

1. The specimen of ``seaice-jax calibrate`` (154 km x 308 km, the scene pipeline), with its cell
   area set to that of the channel run being compared (``--channel-particles``: the channel's
   20,800 km^2 of ice over that many cells), since the measured strength depends on the particle size.
2. The non-local model (the paper's; Table 1): the full fracture run (``calibrate.verify``) in
   tension and in compression gives the peak strengths ``T_nl`` and ``C_nl``.
3. The local model (each bond tested on its own fibre stresses): a strength scale ``s`` multiplies
   the envelope (``c_min``, ``c_max``, ``sigma_Nt``, ``sigma_Nc``).  ``--fit tension`` (default): ``s``
   is fitted so that the local tensile peak equals ``T_nl`` (fixed-point steps ``s <- s T_nl / T_loc``),
   with Table 1's ``mu``, and the compressive peak at that ``s`` is measured against ``C_nl``.
   ``--fit both``: the friction ``mu`` sets the envelope's slope, i.e. the ratio of compressive to
   tensile strength ``q(mu) = (sqrt(mu^2 + 1) + mu)^2`` (eq. 8), and ``s`` and ``mu`` are fitted so
   that the local peaks equal ``T_nl`` and ``C_nl``: the Coulomb line gives
   ``T = 2 c / r`` and ``C = 2 c r`` with ``r = sqrt(q)``, so each step models the measured peaks as
   ``T = a s / r``, ``C = b s r`` and solves for the next ``(s, r)``, until both peaks are within
   ``--tolerance`` (each step is one tension and one compression run).  Measured 2026-12-23 (1,140
   particles): it does not converge -- raising ``mu`` from 0.83 to 1.30 (``s`` 3.41 -> 4.77, the
   tensile peak held at 30.6-31.1 kPa) moved the local compressive peak by 1.3 % (77.4 -> 78.4 kPa;
   the target 97.2), so the local rule's compressive strength is not set by its Coulomb slope.

The result (``--out``, default ``out/calibration/local_equal_strength.json``) holds every run's
peak, strain at peak, broken bonds, wall time, and the fitted Params for the local model as a
``[params]`` table to paste into a run configuration.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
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
    ap.add_argument("--fit", choices=("tension", "both"), default="tension",
                    help="tension: fit s to the tensile peak (mu = Table 1's), then measure compression; both: fit "
                         "s and mu to both peaks (does not converge with Table 1's beams, see the docstring)")
    ap.add_argument("--tolerance", type=float, default=0.02, help="relative tolerance on the tensile peak (0.02)")
    ap.add_argument("--max-steps", type=int, default=5, help="fixed-point steps on s at most (5)")
    ap.add_argument("--strain-rate", type=float, default=1e-8, help="grip strain rate [1/s] (1e-8, as calibrate)")
    ap.add_argument("--out", default=None, help=f"result JSON (default {DEFAULT_OUT.relative_to(ROOT)})")
    return ap


def output_paths(args) -> list[Path]:
    return [Path(args.out) if args.out is not None else DEFAULT_OUT]


def local_params(params, s: float, mu: float):
    """Table 1 with the envelope scaled by ``s`` (``c_min``, ``c_max``, ``sigma_Nt``, ``sigma_Nc``) and
    the friction ``mu``."""
    return params.replace(mu=float(mu), **{k: getattr(params, k) * s for k in SCALED})


def coulomb_q(mu: float) -> float:
    """Eq. 8: ``q = (sqrt(mu^2 + 1) + mu)^2``, the Coulomb ratio of uniaxial compressive to tensile strength."""
    return (math.sqrt(mu * mu + 1.0) + mu) ** 2


def mu_of_q(q: float) -> float:
    """The inverse of :func:`coulomb_q`: ``sqrt(q) = sqrt(mu^2 + 1) + mu`` gives ``mu = (sqrt(q) - 1 / sqrt(q)) / 2``."""
    r = math.sqrt(q)
    return 0.5 * (r - 1.0 / r)


def next_step(s: float, mu: float, t_meas: float, c_meas: float, t_target: float, c_target: float):
    """The next ``(s, mu)`` from the peaks measured at ``(s, mu)``.

    Eqs. 8-9: the uniaxial strengths are ``T = 2 c / r`` and ``C = 2 c r`` with
    ``r = sqrt(mu^2 + 1) + mu = sqrt(q)``; the measured peaks are modelled as ``T = a s / r`` and
    ``C = b s r`` (``a``, ``b`` from this measurement), which the returned pair meets exactly."""
    r = math.sqrt(coulomb_q(mu))
    a, b = t_meas * r / s, c_meas / (s * r)
    return math.sqrt((t_target / a) * (c_target / b)), mu_of_q((c_target / b) / (t_target / a))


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

    def run(mode, load, p):
        t0 = time.perf_counter()
        local = mode == "local"
        s = float(p.c_min / base.c_min)
        r = verify(spec, p, load, strain_rate=args.strain_rate, fracture_mode=mode,
                   start_fraction=0.1 if local else 0.7, end_fraction=3.0 if local else 2.0,
                   frame_strain=None, progress=None)
        rec = {"mode": mode, "load": load, "strength_scale": s, "mu": float(p.mu), "peak_stress_Pa": r["peak_stress"],
               "strain_at_peak": r["strain_at_peak"], "first_break_strain": r["first_break_strain"],
               "broken_bonds_at_peak": r["broken_bonds_at_peak"], "broken_bonds_final": r["broken_bonds_final"],
               "n_bonds": r["n_bonds"], "modulus_measured_Pa": r["modulus_measured"],
               "predicted_nonlocal_strength_Pa": r["predicted_strength"], "steps": int(r["steps"]),
               "wall_s": time.perf_counter() - t0}
        runs.append(rec)
        print(f"  {mode:8s} {load:11s} s = {s:.4f}, mu = {float(p.mu):.4f}: peak {r['peak_stress'] / 1e3:8.2f} kPa at strain "
              f"{r['strain_at_peak']:.3e}, {r['broken_bonds_at_peak']} bonds broken at the peak; {rec['wall_s']:.0f} s",
              flush=True)
        return r["peak_stress"]

    t_nl = run("nonlocal", "tension", base)
    c_nl = run("nonlocal", "compression", base)
    s, mu = 1.0, float(base.mu)
    history = []
    both = args.fit == "both"
    for it in range(args.max_steps + 1):
        p = local_params(base, s, mu)
        t_loc = run("local", "tension", p)
        c_loc = run("local", "compression", p) if both else None
        history.append({"strength_scale": s, "mu": mu, "tension_Pa": t_loc, "compression_Pa": c_loc})
        converged = abs(t_loc / t_nl - 1.0) <= args.tolerance and (
            not both or abs(c_loc / c_nl - 1.0) <= args.tolerance)
        if converged or it == args.max_steps:
            break
        if both:
            s, mu = next_step(s, mu, t_loc, c_loc, t_nl, c_nl)
        else:  # the peaks scale with the envelope: T(s) close to s T(1)
            s *= t_nl / t_loc
    if not both:
        c_loc = run("local", "compression", local_params(base, s, mu))
        history[-1]["compression_Pa"] = c_loc
    fitted = local_params(base, s, mu)
    res = {
        "what": "local fracture's envelope scaled by s (c_min, c_max, sigma_Nt, sigma_Nc) and its friction mu "
                "fitted so that its uniaxial tensile and compressive peaks equal the non-local model's (Table 1) "
                "on the same specimen",
        "command": "python calibration/local_equal_strength.py " + " ".join(sys.argv[1:] if argv is None else argv),
        "specimen": {k: v for k, v in spec.info.items() if isinstance(v, (int, float, str))},
        "channel_particles": args.channel_particles,
        "nonlocal": {"tension_peak_Pa": t_nl, "compression_peak_Pa": c_nl, "ratio_C_over_T": c_nl / t_nl},
        "local": {"strength_scale": s, "mu": mu, "converged": converged, "iterations": history, "tension_peak_Pa": t_loc, "compression_peak_Pa": c_loc,
                  "ratio_C_over_T": c_loc / t_loc, "tension_over_nonlocal": t_loc / t_nl,
                  "compression_over_nonlocal": c_loc / c_nl},
        "fitted_params_local": {k: float(getattr(fitted, k)) for k in SCALED + ("mu",)},
        "runs": runs, "tolerance": args.tolerance, "wall_s": time.perf_counter() - t_all,
        "device": str(jax.devices()[0]), "precision": "float64",
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1) + "\n")
    print(f"local strength scale s = {s:.4f}, mu = {mu:.4f} ({'converged' if converged else 'NOT converged'}): tension "
          f"{t_loc / 1e3:.2f} vs {t_nl / 1e3:.2f} kPa, compression {c_loc / 1e3:.2f} vs {c_nl / 1e3:.2f} kPa; "
          f"{res['wall_s'] / 60:.1f} min; wrote {out}")
    print("[params]  # local fracture at the non-local model's tensile strength\n" +
          "\n".join(f"{k} = {v:.6g}" for k, v in res["fitted_params_local"].items()))
    return 0 if converged else 3


if __name__ == "__main__":
    raise SystemExit(main())
