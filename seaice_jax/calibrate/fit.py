"""The optax fit: the optimiser and the loop that fits chosen parameters to the targets.

:func:`fit` -- an optax loop over chosen parameters in log space (:mod:`.coords`) to the targets,
with a progress line per iteration, stop criteria, a clear error for an unreachable target, and an
identifiability report (:mod:`.diagnose`).  The optimiser (:func:`make_optimizer`) is
``optax.chain(clip_by_global_norm, rprop)`` by default, or ``chain(clip_by_global_norm, adam,
decaying step)``: on this small deterministic problem Adam's momentum overshoots and its
normalised steps do not shrink near the answer, rprop's per-coordinate step halves on every sign
change (13-54 against 22-240 iterations on the synthetic tests).  Both start with
:func:`relative_dead_zone`.
"""

from __future__ import annotations

import math
import time
from typing import Callable

import jax.numpy as jnp
import numpy as np
import optax

from ..errors import ConfigError
from ..params import Params
from .calibrator import Calibrator
from .coords import BOUNDS, from_params, to_params
from .diagnose import _check_poisson_reachable, _diagnose, _summary, _unreachable_message
from .errors import F64, CalibrationError, _require_x64
from .problem import Problem, make_problem
from .records import FitOptions, FitResult
from .roots import BRANCHES
from .targets import _PRED_KEY, Targets


def relative_dead_zone(threshold: float):
    """An optax transformation that zeroes the gradient components below ``threshold`` x the largest
    one.  Sign-based and normalising optimisers (rprop, Adam) take full-size steps on any non-zero
    component: an inactive branch that the soft-min still gives a vanishing weight (``1e-30``) would
    otherwise be pushed away at the full step for as long as its sign holds."""

    def update(updates, state, params=None):
        gmax = jnp.max(jnp.abs(updates))
        return jnp.where(jnp.abs(updates) >= threshold * gmax, updates, 0.0), state

    return optax.GradientTransformation(lambda params: optax.EmptyState(), update)


def make_optimizer(opts: FitOptions):
    """The optax transformation of :func:`fit`.

    ``"rprop"`` (default): ``chain(clip_by_global_norm(clip_norm), rprop(learning_rate,
    max_step_size=4 learning_rate))``: sign steps whose size grows by 1.2 while a coordinate's
    gradient keeps its sign and halves when it flips (robust on this small, deterministic,
    anisotropic problem).  ``"adam"``: ``chain(clip_by_global_norm(clip_norm), scale_by_adam(b1,
    b2), step)`` with the step ``-max(lr_min, learning_rate * lr_decay^k)``.  Both start with
    :func:`relative_dead_zone`.
    """
    clip = optax.chain(relative_dead_zone(opts.dead_zone), optax.clip_by_global_norm(opts.clip_norm))
    if opts.optimizer == "adam":
        return optax.chain(clip, optax.scale_by_adam(b1=opts.adam_b1, b2=opts.adam_b2),
                           optax.scale_by_schedule(lambda k: -jnp.maximum(opts.lr_min,
                                                                          opts.learning_rate * opts.lr_decay ** k)))
    if opts.optimizer == "rprop":
        return optax.chain(clip, optax.rprop(opts.learning_rate, min_step_size=1e-7,
                                             max_step_size=4 * opts.learning_rate))
    raise ConfigError(f"fit.optimizer = {opts.optimizer!r}: expected 'adam' or 'rprop'")


def _lr(opts: FitOptions, k: int) -> float:
    return max(opts.lr_min, opts.learning_rate * opts.lr_decay**k)


def fit(specimen_or_problem, targets: Targets, start: Params | None = None, options: FitOptions | None = None,
        *, progress: Callable[[str], None] | None = None, check_reachable: bool = True) -> FitResult:
    """Fit ``options.parameters`` of ``start`` (default Table 1) to ``targets`` with optax.

    Each iteration: one value-and-gradient (one forward and one adjoint linear solve, warm-
    started), one optimiser step (:func:`make_optimizer`) in log space, projection on
    :data:`BOUNDS`.  Stops when every target is met within its tolerance (exact predictions), or
    raises :class:`CalibrationError` with the reason when a target cannot be reached: the Poisson
    ratio outside the range the network spans (checked first), a parameter pinned at its bound,
    no progress for ``options.patience`` iterations, or ``max_iterations`` spent.

    Returns:
      :class:`FitResult`.
    """
    _require_x64()
    opts = options or FitOptions()
    problem = specimen_or_problem if isinstance(specimen_or_problem, Problem) else make_problem(specimen_or_problem)
    start = (start or Params()).validate()
    names = tuple(opts.parameters)
    say = progress or (lambda s: None)
    if "poisson_ratio" in dict(targets.items()) and "beam_radius_ratio" not in names:
        say("note: a poisson_ratio target without beam_radius_ratio among the fitted parameters")
    cal = Calibrator(problem, targets, names, start, opts.weights)
    z = jnp.asarray(from_params(start, names, start))
    y = cal.A @ z
    lo = jnp.asarray([math.log(BOUNDS[n][0]) for n in names])
    hi = jnp.asarray([math.log(BOUNDS[n][1]) for n in names])
    if bool(jnp.any(z < lo) | jnp.any(z > hi)):
        raise ConfigError(f"fit: the start lies outside the bounds {BOUNDS}")
    if check_reachable:
        _check_poisson_reachable(problem, targets, start, names, say)

    tx = make_optimizer(opts)
    state = tx.init(y)
    x0 = jnp.zeros((problem.nf, 3), F64)
    history = []
    t0 = time.perf_counter()
    best = (math.inf, -1)
    converged = False
    reason = ""
    keys = [k for k, _ in targets.items()]
    k = 0
    for k in range(opts.max_iterations):
        tau = opts.branch_temperature * max(0.0, 1.0 - k / max(opts.anneal_iterations, 1))
        (loss, aux), g = cal.value_and_grad(y, x0, tau)
        z = cal.A_inv @ y
        g_z = cal.A.T @ g  # d loss / d z (for the bound test and the report)
        x0 = aux["q"]
        pred = {"modulus": float(aux["modulus"]), "poisson": float(aux["poisson"]),
                "tensile_strength": float(aux["tensile_strength"]),
                "compressive_strength": float(aux["compressive_strength"])}
        rel = {kk: pred[_PRED_KEY[kk]] / v - 1.0 for kk, v in targets.items()}
        met = all(abs(rel[kk]) <= targets.tol(kk) for kk in keys)
        p_now = to_params(start, names, np.asarray(z))
        rec = {"iteration": k, "loss_soft": float(loss), "tau": tau,
               "lr": _lr(opts, k) if opts.optimizer == "adam" else None,
               "grad_norm": float(jnp.linalg.norm(g)), "cg_iterations": int(aux["cg_iterations"]),
               "cg_residual": float(aux["residual"]), "wall_s": time.perf_counter() - t0,
               "params": {n: _value_of(p_now, n, start) for n in names}, "predictions": pred,
               "relative_errors": rel,
               "branches": {load: BRANCHES[int(np.argmin(np.asarray(aux[load + "_branch_strain"])))]
                            for load in ("tension", "compression")}}
        history.append(rec)
        say(_progress_line(rec, names, keys))
        if not np.all(np.isfinite(np.asarray(g))) or not math.isfinite(float(loss)):
            raise CalibrationError(f"fit: non-finite loss or gradient at iteration {k} ({rec})")
        if met:
            converged = True
            break
        exact_loss = 0.5 * sum(float(cal.w[i]) * _res_value(rel[kk], kk) ** 2 for i, kk in enumerate(keys))
        if k >= opts.anneal_iterations and exact_loss < 0.99 * best[0]:
            best = (exact_loss, k)  # progress is judged once the branch soft-min is off
        pinned = _pinned(np.asarray(z), np.asarray(g_z), np.asarray(lo), np.asarray(hi), names)
        if best[1] >= 0 and k - best[1] >= opts.patience:
            reason = f"no progress for {opts.patience} iterations"
            break
        if pinned and best[1] >= 0 and k - best[1] >= max(10, opts.patience // 3):
            reason = "parameter(s) pinned at their bounds: " + ", ".join(pinned)
            break
        updates, state = tx.update(g, state, y)
        y = cal.A @ jnp.clip(cal.A_inv @ optax.apply_updates(y, updates), lo, hi)
    wall = time.perf_counter() - t0
    z = cal.A_inv @ y
    params = to_params(start, names, np.asarray(z))
    params = Params.from_dict({f: float(np.asarray(getattr(params, f))) for f in Params.names()})
    last = history[-1]
    result = FitResult(params=params, predictions=dict(last["predictions"]), targets=targets, converged=converged,
                       iterations=len(history), wall_s=wall, history=history, branches={},
                       identifiability={}, message="", start=start, names=names)
    result.branches, result.identifiability = _diagnose(cal, problem, np.asarray(z), x0, params, names, start)
    if converged and result.identifiability["inactive"]:
        # a parameter that decides nothing has drifted wherever the branch soft-min pushed it (it may
        # run far off: its gradient is tiny but of constant sign, and the step ignores its size);
        # put it back to its start value if the predictions stay the same there
        z_start = from_params(start, names, start)
        z_try = np.asarray(z).copy()
        inact = list(result.identifiability["inactive"])
        for nm in inact:
            z_try[names.index(nm)] = z_start[names.index(nm)]
        params_try = to_params(start, names, z_try)
        params_try = Params.from_dict({f: float(np.asarray(getattr(params_try, f))) for f in Params.names()})
        br, idt = _diagnose(cal, problem, z_try, x0, params_try, names, start)
        a = np.asarray(result.identifiability["log_predictions"])
        b = np.asarray(idt["log_predictions"])
        if np.all(np.abs(a - b) < 1e-12):
            z, params = jnp.asarray(z_try), params_try
            result.params, result.branches, result.identifiability = params, br, idt
            result.identifiability["reset_to_start"] = inact
    if not converged:
        if not reason:
            reason = f"max_iterations = {opts.max_iterations} spent"
        raise CalibrationError(_unreachable_message(result, reason))
    result.message = _summary(result)
    return result


def _res_value(rel, key):
    return math.log1p(rel) if key != "poisson_ratio" else rel


def _value_of(p, name, base):
    if name == "cohesion_scale":
        return float(np.asarray(p.c_min)) / float(base.c_min)
    return float(np.asarray(getattr(p, name)))


def _pinned(z, g, lo, hi, names):
    out = []
    for i, n in enumerate(names):
        if (z[i] <= lo[i] + 1e-9 and g[i] > 0) or (z[i] >= hi[i] - 1e-9 and g[i] < 0):
            out.append(f"{n} = {math.exp(z[i]):.4g} (bound)")
    return out


def _progress_line(rec, names, keys) -> str:
    short = {"modulus": "E", "poisson_ratio": "nu", "tensile_strength": "T", "compressive_strength": "C"}
    errs = " ".join(f"{short[k]} {100 * rec['relative_errors'][k]:+.2f}%" for k in keys)
    ps = " ".join(f"{n}={v:.4g}" for n, v in rec["params"].items())
    return (f"it {rec['iteration']:4d}  loss {rec['loss_soft']:.3e}  [{errs}]  {ps}  "
            f"(T: {rec['branches']['tension']}, C: {rec['branches']['compression']}; cg {rec['cg_iterations']}; "
            f"{rec['wall_s']:.1f} s)")
