"""What a fit can and cannot determine: reachability, deciding branches, identifiability, messages.

:func:`_check_poisson_reachable` (before the fit: the Poisson ratios the network spans),
:func:`_diagnose` (after it: the deciding branch of each strength, the sensitivities
``d log(prediction) / d log(parameter)``, the null directions, the parameters that decide
nothing and, :func:`_inactive_bound`, the bound that keeps each inactive), and the texts of a
failed (:func:`_unreachable_message`) and a converged (:func:`_summary`) fit.
"""

from __future__ import annotations

import numpy as np

from .calibrator import Calibrator
from .coords import BOUNDS
from .errors import CalibrationError
from .records import FitResult
from .roots import BRANCHES
from .targets import _PRED_KEY


def _check_poisson_reachable(problem, targets, start, names, say):
    nu_t = targets.poisson_ratio
    if nu_t is None:
        return
    if "beam_radius_ratio" not in names:
        return
    lo_r, hi_r = BOUNDS["beam_radius_ratio"]
    vals = []
    for r in (lo_r, 0.3, hi_r):
        vals.append(float(problem.response(start.replace(beam_radius_ratio=r))["poisson"]))
    nmin, nmax = min(vals), max(vals)
    say(f"Poisson ratio of this specimen for beam_radius_ratio in [{lo_r:g}, {hi_r:g}]: "
        f"{vals[0]:.4f} .. {vals[-1]:.4f}")
    tol = targets.tol("poisson_ratio")
    if nu_t < nmin * (1 - tol) or nu_t > nmax * (1 + tol):
        raise CalibrationError(
            f"target poisson_ratio = {nu_t:g} cannot be reached: this specimen's Poisson ratio stays within "
            f"[{nmin:.4f}, {nmax:.4f}] for beam_radius_ratio in [{lo_r:g}, {hi_r:g}] (it depends on the beam "
            f"radius ratio only, through k_s / k_n = 3 r_b^2 / L0^2, and on the bond network); choose a target "
            f"in that range or drop it")


def _diagnose(cal: Calibrator, problem, z, x0, params, names, base):
    """Deciding branches and the sensitivities d log(prediction) / d log(parameter)."""
    J, pred = cal.diagnose(z, x0)  # [4, n]
    branches = {}
    for load in ("tension", "compression"):
        bs = np.asarray(pred[load + "_branch_strain"])
        bp = np.asarray(pred[load + "_branch_particle"])
        b = int(np.argmin(bs))
        E = float(pred["modulus"])
        branches[load] = {
            "deciding_branch": BRANCHES[b], "first_particle": int(bp[b]),
            "first_particle_fixed": bool(np.asarray(problem.specimen.scene.fixed)[int(bp[b])]),
            "strain": float(bs[b]),
            "branch_strengths_Pa": {BRANCHES[i]: (float(E * bs[i]) if bs[i] < 1.0 else None) for i in range(3)},
        }
    rows = ("modulus", "poisson", "tensile_strength", "compressive_strength")
    sens = {rows[i]: {n: float(J[i, j]) for j, n in enumerate(names)} for i in range(4)}
    tkeys = [_PRED_KEY[k] for k, _ in cal.targets.items()]
    Jt = np.stack([J[rows.index(k)] for k in tkeys]) if tkeys else np.zeros((0, len(names)))
    u, s, vt = np.linalg.svd(Jt, full_matrices=True)
    smax = s.max() if s.size else 1.0
    rank = int(np.sum(s > 1e-6 * smax))
    null = []
    for v in vt[rank:]:
        v = v / np.abs(v).max()
        null.append({n: round(float(v[j]), 4) for j, n in enumerate(names) if abs(v[j]) > 1e-3})
    inactive = {}
    for j, n in enumerate(names):
        if np.all(np.abs(Jt[:, j]) < 1e-9):
            inactive[n] = _inactive_bound(n, branches, params)
    ident = {"sensitivity_dlog_pred_dlog_param": sens, "singular_values": [float(x) for x in s],
             "rank": rank, "n_parameters": len(names), "null_directions": null, "inactive": inactive,
             "log_predictions": [float(x) for x in np.asarray(pred["log_preds"])]}
    return branches, ident


def _inactive_bound(name, branches, params):
    """Why a fitted parameter has no influence, and the bound that keeps it so."""
    bt = branches["tension"]["branch_strengths_Pa"]
    bc = branches["compression"]["branch_strengths_Pa"]
    if name == "sigma_Nt":
        ratio = branches["tension"]
        decided = min(v for v in bt.values() if v is not None)
        cut = bt["tension_cutoff"]
        if cut is None:
            return "the tensile cut-off is never reached in these tests"
        # branch strength is proportional to sigma_Nt: inactive while sigma_Nt > sigma_Nt * decided / cut
        bound = float(params.sigma_Nt) * decided / cut
        return (f"the {ratio['deciding_branch']} branch decides the tensile strength; sigma_Nt only needs to stay "
                f"above {bound:.4g} Pa (now {float(params.sigma_Nt):.4g} Pa): not determined by these targets")
    if name == "sigma_Nc":
        decided = min(v for v in bc.values() if v is not None)
        cut = bc["compression_cutoff"]
        if cut is None:
            return "the compressive cut-off is never reached in these tests"
        bound = float(params.sigma_Nc) * decided / cut
        return (f"the {branches['compression']['deciding_branch']} branch decides the compressive strength; "
                f"sigma_Nc only needs to stay below {bound:.4g} Pa (now {float(params.sigma_Nc):.4g} Pa): not "
                f"determined by these targets")
    if name == "cohesion_scale":
        return "neither strength is decided by the Coulomb branch: the cohesion only needs to stay large enough"
    return "no target depends on it"


def _unreachable_message(res: FitResult, reason: str) -> str:
    rel = res.relative_errors()
    bad = [f"{k} = {v:.6g} (best {res.predictions[_PRED_KEY[k]]:.6g}, {100 * rel[k]:+.2f} %, tolerance "
           f"{100 * res.targets.tol(k):.2g} %)" for k, v in res.targets.items() if abs(rel[k]) > res.targets.tol(k)]
    lines = [f"calibration failed: the target(s) {'; '.join(bad)} cannot be reached with the fitted parameters "
             f"{list(res.names)} ({reason}, after {res.iterations} iterations)."]
    ident = res.identifiability
    if ident.get("inactive"):
        lines.append("Parameters without influence: " + "; ".join(f"{k}: {v}" for k, v in ident["inactive"].items()))
    if ident and len(res.targets.items()) > ident.get("rank", 0):
        lines.append(f"The Jacobian of the targets has rank {ident['rank']} < {len(res.targets.items())} targets: "
                     "these targets cannot all be met by these parameters (fit more parameters, e.g. sigma_Nt / "
                     "sigma_Nc / mu, or drop a target).")
    lines.append(f"Deciding branches: tension {res.branches['tension']['deciding_branch']}, compression "
                 f"{res.branches['compression']['deciding_branch']}.")
    return " ".join(lines)


def _summary(res: FitResult) -> str:
    rel = res.relative_errors()
    s = [f"converged in {res.iterations} iterations ({res.wall_s:.1f} s): " +
         ", ".join(f"{k} {100 * rel[k]:+.3f} %" for k, _ in res.targets.items())]
    s.append(f"tension decided by the {res.branches['tension']['deciding_branch']} branch, compression by the "
             f"{res.branches['compression']['deciding_branch']} branch")
    ident = res.identifiability
    if ident["inactive"]:
        s.append("not determined: " + "; ".join(f"{k} ({v})" for k, v in ident["inactive"].items()))
    if ident.get("reset_to_start"):
        s.append(f"reset to the start value (no influence on any prediction): {', '.join(ident['reset_to_start'])}")
    if ident["null_directions"]:
        s.append("unconstrained combinations (d log param): " + "; ".join(str(d) for d in ident["null_directions"]))
    return ". ".join(s)
