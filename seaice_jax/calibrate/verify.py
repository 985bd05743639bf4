"""The full, non-smooth verification run: the specimen with fracture on, loaded to failure."""

from __future__ import annotations

import math
import time
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from .. import bonds
from .. import contact as contact_mod
from .. import driver
from ..errors import ConfigError, DivergenceError
from ..forcing import Forcing
from ..params import Params
from ..state import initial_state
from ..step import make_context
from ..timestep import stable_timestep
from .errors import F64, CalibrationError, _require_x64
from .problem import Problem, make_problem, predict
from .specimen import Specimen, specimen_config


def verify(specimen: Specimen, params: Params, load: str = "tension", *, strain_rate: float = 1e-8,
           start_fraction: float = 0.7, end_fraction: float = 2.0, frame_strain: float | None = None,
           frames_per_segment: int = 100, contact: bool = False, relaxation_damping: float = 0.0,
           dt_fraction: float = 0.5, problem: Problem | None = None, stop_after_drop: float = 0.5,
           from_rest: bool = False, beam_section: str | None = None, fracture_mode: str = "nonlocal",
           progress: Callable[[str], None] | None = None) -> dict:
    """The full, non-smooth run: the specimen with fracture on, loaded to failure at ``strain_rate``.

    The run starts *on the quasi-static path*: at ``start_fraction`` x the predicted first-failure
    strain, from the linear static solution and with its velocity field (``strain_rate`` x the
    unit-strain displacement and rotation fields), so there is no start-up transient to wait out;
    the grips then move at constant speed (``Forcing.boundary_velocity``) towards ``end_fraction``
    x the predicted strain (``from_rest=True``: the free particles start at rest instead, the
    classic start with a loading transient).  The run goes through the host driver
    (``driver.drive``: compiled once, contact buffers grown if they overflow) in chunks of
    ``frames_per_segment`` frames, one frame every ``frame_strain`` of strain (default
    predicted strain / 1000, so the sampled peak is within 0.1 % of the true one), and stops at the
    end of the segment in which the stress has dropped below ``stop_after_drop`` x its peak.  Timestep: ``dt_fraction`` x :func:`stable_timestep`.

    ``fracture_mode``: ``"nonlocal"`` (the paper, the default) or ``"local"`` (each bond tested on its
    own fibre stresses, ``fracture.update_bonds``); the prediction the run starts from is the
    non-local one either way (a local run may break bonds before ``start_fraction``: start lower).

    Effective stress of every frame: the bond forces on the grips (the reactions, from the frame's
    bond mask, positions and velocities, so damping forces count) / (width x thickness), both grips
    averaged; reported as a positive magnitude for the load.  Nominal strain = change of grip
    separation / gauge length.

    Returns:
      dict: ``strain``, ``stress``, ``broken_bonds`` arrays, ``peak_stress`` [Pa], ``strain_at_peak``,
      ``predicted_strength``, ``predicted_strain``, ``gap`` = peak / predicted - 1,
      ``first_break_strain``, ``modulus_measured`` (slope of the frames before the first broken
      bond), run statistics.
    """
    _require_x64()
    if load not in ("tension", "compression"):
        raise ConfigError(f"verify: load = {load!r}: expected 'tension' or 'compression'")
    say = progress or (lambda s: None)
    sign = 1.0 if load == "tension" else -1.0
    if beam_section is None:  # the problem's (the fit's) section, else the default
        beam_section = problem.config.beam_section if problem is not None else "circular"
    prob = problem or make_problem(specimen, beam_section=beam_section)
    p64 = params.astype(F64)
    pred = jax.jit(lambda p: predict(prob, p))(p64)
    lam_pred = float(pred[load]["strain"])
    strength_pred = float(pred["tensile_strength" if load == "tension" else "compressive_strength"])
    E = float(pred["modulus"])
    u1 = np.asarray(pred["response"]["u"])
    th1 = np.asarray(pred["response"]["theta"])
    sc = specimen.scene
    fixed = np.asarray(sc.fixed) & np.asarray(sc.active)
    lam0 = start_fraction * lam_pred
    lam1 = end_fraction * lam_pred
    forcing = Forcing(boundary_velocity=sign * strain_rate * u1 * fixed[:, None])
    cfg = specimen_config(specimen, forcing, fracture=True, contact=contact, relaxation_damping=relaxation_damping,
                          beam_section=beam_section, fracture_mode=fracture_mode)
    if contact:
        cfg = contact_mod.sized_config(cfg, sc)
    t_e = time.perf_counter()
    est = stable_timestep(sc, params, forcing, cfg)
    dt = dt_fraction * est.dt_max
    t_est = time.perf_counter() - t_e
    frame_strain = frame_strain or lam_pred / 1000.0
    spf = max(1, round(frame_strain / strain_rate / dt))
    dt = frame_strain / strain_rate / spf  # whole steps per frame
    cfg = cfg.replace(steps_per_frame=int(spf))
    n_total = math.ceil((lam1 - lam0) / frame_strain)
    n_seg = math.ceil(n_total / frames_per_segment)
    say(f"verify {load}: predicted first failure at strain {lam_pred:.4e} ({strength_pred / 1e3:.2f} kPa); "
        f"start at {start_fraction:g} x, rate {strain_rate:g}/s, dt {dt:.4g} s ({est.limited_by}), "
        f"{spf} steps/frame, up to {n_total} frames; {cfg.describe()}")
    d_sc = sc.astype(F64)
    st = initial_state(sc, F64, velocity=sign * strain_rate * u1, omega=sign * strain_rate * th1)
    # grips too (initial_state zeroes the velocity of fixed particles; the step drives them)
    st = st.replace(u=jnp.asarray(sign * lam0 * u1), theta=jnp.asarray(sign * lam0 * th1),
                    vel=jnp.asarray(sign * strain_rate * u1), omega=jnp.asarray(sign * strain_rate * th1))
    if from_rest:
        st = st.replace(vel=jnp.asarray(sign * strain_rate * u1 * fixed[:, None]), omega=jnp.zeros_like(st.omega))

    cfg_nf = specimen_config(specimen, beam_section=beam_section)
    ctx = make_context(cfg_nf, p64, d_sc, Forcing().astype(F64))
    n = sc.n_particles
    top_m = np.zeros(n, bool)
    bot_m = np.zeros(n, bool)
    top_m[: len(specimen.top)] = specimen.top
    bot_m[: len(specimen.bottom)] = specimen.bottom
    area = specimen.width * float(params.thickness)
    real = jnp.asarray(sc.bond_active)

    def grip_stress(u, th, v, om, intact):
        bl = bonds.beam_loads(ctx.beam, d_sc, u, th, v, om)
        f, _ = bonds.scatter_loads(bl, d_sc, intact, u.shape[0])
        return 0.5 * (-jnp.sum(jnp.where(top_m, f[:, 1], 0.0)) + jnp.sum(jnp.where(bot_m, f[:, 1], 0.0))) / area

    @jax.jit
    def frame_obs(fr):
        s = jax.vmap(grip_stress)(fr["u"], fr["theta"], fr["vel"], fr["omega"], fr["bond_intact"])
        nb = jnp.sum(real[None, :] & ~fr["bond_intact"], axis=1)
        return s, nb, fr["time"]

    s0 = float(jax.jit(grip_stress)(st.u, st.theta, st.vel, st.omega, st.bond_intact))
    strains, stresses, broken = [lam0], [sign * s0], [0]
    t0 = time.perf_counter()
    seg = [0]

    def on_chunk(frames):  # the stopping rule: the stress has dropped after the first break
        s, nb, tt = jax.device_get(frame_obs({k: jnp.asarray(frames[k]) for k in
                                              ("u", "theta", "vel", "omega", "bond_intact", "time")}))
        seg[0] += 1
        strains.extend(lam0 + strain_rate * np.asarray(tt))
        stresses.extend(sign * np.asarray(s))
        broken.extend(np.asarray(nb).tolist())
        peak = max(stresses)
        say(f"  segment {seg[0]}/{n_seg}: strain {strains[-1]:.4e}, stress {stresses[-1] / 1e3:.2f} kPa "
            f"(peak {peak / 1e3:.2f}), broken bonds {broken[-1]}, {time.perf_counter() - t0:.1f} s")
        return bool(stresses[-1] < stop_after_drop * peak and broken[-1] > 0)

    plan = driver.Plan(config=cfg.replace(frames_per_chunk=int(frames_per_segment)), dt=dt, dt_estimate=est.dt_max,
                       limited_by=est.limited_by, n_frames=n_seg * int(frames_per_segment), estimate_s=t_est,
                       members=None)
    try:
        res = driver.drive(plan, sc, [params], forcing, st, keep_frames=False, on_chunk=on_chunk)
    except DivergenceError as e:
        raise CalibrationError(f"verify {load}: {e}") from None
    state, cfg = res.state, res.plan.config
    steps, compile_s = res.stats["steps"], res.stats["compile_s"]
    wall = time.perf_counter() - t0
    strains, stresses, broken = np.array(strains), np.array(stresses), np.array(broken)
    kp = int(np.argmax(stresses))
    fb = np.flatnonzero(broken > 0)
    # modulus: least-squares slope of the pre-failure frames (before the first broken bond)
    n_lin = max(3, int(fb[0]) if len(fb) else kp)
    slope = float(np.polyfit(strains[:n_lin], stresses[:n_lin], 1)[0])
    return {
        "load": load, "fracture_mode": cfg.fracture_mode, "strain_rate": strain_rate, "start_fraction": start_fraction, "from_rest": from_rest,
        "contact": bool(cfg.contact),
        "relaxation_damping": relaxation_damping,
        "strain": strains, "stress": stresses, "broken_bonds": broken,
        "peak_stress": float(stresses[kp]), "strain_at_peak": float(strains[kp]),
        "predicted_strength": strength_pred, "predicted_strain": lam_pred,
        "gap": float(stresses[kp]) / strength_pred - 1.0,
        "first_break_strain": float(strains[fb[0]]) if len(fb) else None,
        "first_break_over_predicted": float(strains[fb[0]] / lam_pred) if len(fb) else None,
        "broken_bonds_at_peak": int(broken[kp]), "broken_bonds_final": int(broken[-1]),
        "n_bonds": int(np.asarray(sc.bond_active).sum()), "modulus_predicted": E, "modulus_measured": slope,
        "stress_at_start_over_linear": float(stresses[0] / (E * lam0)) if lam0 > 0 else None,
        "dt": dt, "dt_estimate": est.dt_max, "estimate_s": t_est, "steps": steps, "wall_s": wall,
        "compile_s": compile_s, "physics": cfg.describe(),
        "first_particle": int(pred[load]["branch_particle"][int(np.argmin(np.asarray(pred[load]["branch_strain"])))]),
        "final_positions": np.asarray(sc.x_ref) + np.asarray(state.u), "final_angles": np.asarray(state.theta),
        "final_bond_intact": np.asarray(state.bond_intact),
    }
