"""Stability at the extremes (issue 13): does every extreme setting either run stably or stop
with a clear divergence message that keeps the frames so far?

    python benchmarks/extremes.py [--cases intact broken modulus spacing wind thickness float32 allbreak]
        [--steps 4000] [--fraction 0.9] [--intact-extra 0.99] [--broken-extra 1.25 1.5 2 8 64 300]
        [--spinup-steps 8000] [--allbreak-steps 300] [--no-cache] [--out FILE.json] [--write-results]

Results: a table on stdout (progress lines on stderr) and a JSON record in
``out/benchmarks/extremes.json`` under the repository root (git-ignored; ``--out``);
``--write-results`` writes ``benchmarks/results/extremes_<platform>.json`` instead (the committed
record, ``extremes_cpu.json`` on this CPU).  Each run's netCDF output goes to a temporary folder and is
read back there (so that a divergence's kept frames are checked on disk), then deleted.

Scene: ``sj.sheet(6, 4, spacing=1000.0, wall="east")`` (24 jittered Voronoi polygons of 1 km, the
east column fixed, 50 bonds), a steady wind towards the wall (``forcing.constant(22, 0)``), ocean
at rest, Table 1 parameters, float64 unless a row says float32.  ``dt = f x
stable_timestep(scene, params, forcing, config).dt_max`` (re-estimated for every setting).  ``run``
takes ``dt <= estimate`` as it is and refuses a larger one with a ``TimestepError`` unless
``force=True`` (and refuses ``dt_fraction > 1`` with a ``ConfigError``): both refusals are recorded
on the intact 1.1 x row, then the row is run with ``dt`` given and ``force=True``.

Cases (``--cases`` picks groups; rows in this order):

* ``intact``: the bonded sheet (``Config.for_scene``: beams, wind, ocean and spin drag; no
  fracture, no contact) at f = 0.9, 0.99 (``--intact-extra``), 1.0, 1.1;
* ``broken``: the same polygons without bonds (``bonds="none"``, contact on), first pressed
  against the wall by the wind (``--spinup-steps`` at 0.5 x the estimate), then from that state
  at f = 0.9, 1.0, 1.1 and at ``--broken-extra`` (1.25 to 300 x: where contact goes wrong);
* ``modulus``: the intact sheet with ``E_b`` x 100 and / 100, at ``--fraction`` (0.9) x its estimate
  (so are the rows below: 1.0 x is the boundary itself, see the intact rows);
* ``spacing``: the intact sheet of 10 m and of 20 km particles (``sheet(spacing=...)``);
* ``wind``: a 60 m/s wind on the full model (fracture on, hence contact on), with particles of 1 km
  and of 5 km (a 25 km fetch to the wall, enough to break bonds), and on the broken pack (from rest);
* ``thickness``: the intact sheet of ice 0.1 m and 10 m thick;
* ``float32``: the intact sheet shifted by (1e6 m, 1e6 m), run in float64 and in float32 at the same
  dt: max |x32 - x64| over the max displacement of the float64 run (last frame, free particles);
* ``allbreak``: the full model with cohesion 1-2 Pa and cut-offs +-10 Pa, started from a random
  1 cm prestrain of the free particles, so that every bond fails within the first fracture tests;
  one frame per step, so the frames say at which step the bonds went.

Every row records the setting, dt and the estimate (and what limits it), steps, the outcome and
the wall time (estimate, compilation and run; with the compilation cache, which is on by default in
a fresh temporary folder, a row that repeats an earlier row's program reuses its compilation).
Outcomes:

* ``stable``: finite, no free particle faster than 1.5 x the free-drift speed
  ``v_fd = U sqrt(rho_a C_a / (rho_o C_o))`` of the wind at any frame, and, in the intact and
  broken groups, a maximum kinetic energy at most 10 x that of the group's 0.9 x row (the criterion
  of ``stability_broken.py``; the reference is taken as at least 1e-9 KE_fd, so that two packs at
  rest do not differ by round-off);
* ``finite but unphysical``: the run ended without a divergence, but failed one of those bounds
  (an instability that the divergence test -- non-finite or faster than ``Config.max_speed`` =
  50 m/s -- does not catch);
* ``diverged``: ``DivergenceError``; its message (exact, one line), step, time and particle are
  kept, with the frames in the error and in the output file read back, and ``clean`` says whether
  the message names the step and time (the start time + step x dt) and the number of frames that the
  file has, the file's frames equal the error's, are finite and end before the divergence;
* ``error``: any other exception (a finding: it should not happen).

Besides the maximum speed the rows record the kinetic energy at the end and its maximum over the
frames (against ``KE_fd``, the free ice all at ``v_fd``) and the mean velocity of the free ice along
the wind over ``v_fd`` (momentum per mass).

Cost on the 2-core CPU: 5 to 7 minutes (315 s for the committed record, another simulation
running); the two contact programs take up to a minute each to compile.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _common import environment  # noqa: E402
from stability_broken import kinetic_energy  # noqa: E402

ROOT = HERE.parent
RESULTS = HERE / "results"  # the committed records (--write-results)
OUT = ROOT / "out" / "benchmarks"  # the default: git-ignored
GROUPS = ("intact", "broken", "modulus", "spacing", "wind", "thickness", "float32", "allbreak")
NX, NY, SPACING = 6, 4, 1000.0
WIND = 22.0  # m/s towards +x, the east wall
SPEED_BOUND = 1.5  # x the free-drift speed: faster is "unphysical"
GROWTH = 10.0  # max kinetic energy over the reference row's (as stability_broken's --growth): more is "unphysical"
AT_REST = 1e-9  # x KE_fd: below this a reference counts as at rest
SHIFT = 1.0e6  # m, the float32 case
FRAME_STEPS = 10  # steps per frame (bonded rows); the full-model rows write every step


def _log(msg):
    print(msg, file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------- scenes and rows
def free_drift_speed(params, wind: float) -> float:
    return wind * math.sqrt(params.rho_a * params.C_a / (params.rho_o * params.C_o))


def kinematics(traj, scene, params, wind: float) -> dict:
    """Maximum speed, kinetic energy and along-wind momentum of the free ice over the frames."""
    import numpy as np

    free = np.asarray(scene.active) & ~np.asarray(scene.fixed)
    m = params.rho_i * params.thickness * np.asarray(scene.area)
    inertia = params.rho_i * params.thickness * np.asarray(scene.second_moment)
    v, w = traj.velocities[:, free], traj.spins[:, free]
    ke = 0.5 * np.sum(m[free] * np.sum(v * v, axis=2), axis=1) + 0.5 * np.sum(inertia[free] * w * w, axis=1)
    v_fd = free_drift_speed(params, wind)
    ke_fd = 0.5 * float(np.sum(m[free])) * v_fd ** 2
    speed = np.linalg.norm(v, axis=2)
    return {"max_speed_m_s": float(np.max(speed)), "v_free_drift_m_s": v_fd,
            "max_speed_over_v_fd": float(np.max(speed)) / v_fd if v_fd > 0 else math.inf,
            "ke_end_J": kinetic_energy(traj, params, scene), "ke_max_J": float(np.max(ke)), "ke_free_drift_J": ke_fd,
            "mean_u_over_v_fd": float(np.sum(m[free] * v[-1, :, 0]) / np.sum(m[free]) / v_fd) if v_fd > 0 else 0.0,
            "finite": bool(np.all(np.isfinite(traj.positions)) and np.all(np.isfinite(traj.velocities)))}


class Runner:
    """Runs one row: ``run`` to a netCDF file in ``tmp``, the outcome and the file read back."""

    def __init__(self, tmp: Path):
        self.tmp = tmp
        self.rows = []

    def attempt(self, case, setting, scene, params, forcing, config, *, fraction, steps, frame_steps=FRAME_STEPS,
                est=None, state=None, primed=False, wind=WIND, dtype="float64", extra=None, keep=False, reference=None):
        """One row; ``reference``: a stable row of the same scene at a safe dt, whose maximum kinetic
        energy this run's may not exceed ``GROWTH`` times (unless both are at rest, below
        ``AT_REST`` x KE_fd) to count as stable."""
        import numpy as np

        import seaice_jax as sj
        from seaice_jax.errors import DivergenceError

        t0 = time.perf_counter()
        if est is None:
            est = sj.stable_timestep(scene, params, forcing, config)
        dt = fraction * est.dt_max
        path = self.tmp / f"row{len(self.rows):02d}.nc"
        row = {"case": case, "setting": setting, "particles": int(scene.n_active), "bonds": int(scene.n_active_bonds),
               "dtype": dtype, "physics": config.describe(), "dt_s": dt, "dt_estimate_s": est.dt_max,
               "fraction": fraction,
               "limited_by": est.limited_by, "dt_bonds_s": est.dt_elastic, "dt_contact_s": est.dt_contact,
               "dt_drag_s": est.dt_drag, "estimate": str(est), "forced": fraction > 1, "steps": int(steps),
               "frame_steps": int(frame_steps), **(extra or {})}
        traj = None
        try:
            traj = sj.run(scene, params, forcing, duration=steps * dt, dt=dt, output_interval=frame_steps * dt,
                          config=config, state=state, primed=primed, force=fraction > 1, out=path, progress=False)
        except DivergenceError as e:
            row["wall_s"] = time.perf_counter() - t0
            msg = str(e)
            disk = sj.read_trajectory(path)
            kept = e.trajectory
            same = disk.n_frames == kept.n_frames and np.array_equal(disk.positions, kept.positions)
            t_start = 0.0 if state is None else float(state.time)
            clean = (same and "\n" not in msg and f"diverged at step {e.step} " in msg
                     and math.isclose(e.time, t_start + e.step * dt, rel_tol=1e-9, abs_tol=1e-9 * dt)
                     and f"(t = {e.time:.6g} s" in msg and f"the {disk.n_frames} frames up to" in msg
                     and str(path) in msg and disk.n_frames >= 1 and bool(np.all(np.isfinite(disk.positions)))
                     and float(disk.times[-1]) < e.time)
            row.update(outcome="diverged", clean=bool(clean), message=msg, step=int(e.step), time_s=float(e.time),
                       particle=int(e.particle), frames_in_error=int(kept.n_frames), frames_on_disk=int(disk.n_frames),
                       file_matches_error=bool(same), last_kept_time_s=float(disk.times[-1]),
                       steps_run=int(e.step))
        except Exception as e:  # noqa: BLE001 -- any other failure is a finding, recorded
            row["wall_s"] = time.perf_counter() - t0
            row.update(outcome="error", message=f"{type(e).__name__}: {e}".splitlines()[0])
        else:
            row["wall_s"] = time.perf_counter() - t0
            disk = sj.read_trajectory(path)
            k = kinematics(traj, scene, params, wind)
            sane = k["finite"] and k["max_speed_over_v_fd"] <= SPEED_BOUND
            if reference is not None and reference.get("outcome") == "stable":
                growth = k["ke_max_J"] / max(reference["ke_max_J"], AT_REST * reference["ke_free_drift_J"])
                row.update(reference=reference["setting"], ke_max_over_reference=growth)
                sane = sane and growth <= GROWTH
            row.update(outcome="stable" if sane else "finite but unphysical", **k,
                       frames=int(traj.n_frames), frames_on_disk=int(disk.n_frames),
                       steps_run=int(traj.stats["steps"]), compile_s=traj.stats["compile_s"],
                       estimate_s=traj.stats["estimate_s"], steps_per_s=traj.stats["steps_per_s"])
        if path.exists():
            path.unlink()
        self.rows.append(row)
        _log(f"  {case} / {setting}: {row['outcome']} (dt {dt:.4g} s = {fraction:g} x {est.dt_max:.4g} s, "
             f"{row['wall_s']:.1f} s){' -- ' + row['message'] if 'message' in row else ''}")
        return row, (traj if keep else None)


def sheet(spacing=SPACING, shift=0.0):
    import seaice_jax as sj
    from seaice_jax.scene import polygons_of

    sc = sj.sheet(NX, NY, spacing=spacing, wall="east")
    if shift:
        polys = [p + shift for p in polygons_of(sc)]
        sc = sj.scene_from_polygons(polys, fixed=sc.fixed, bonds=[tuple(b) for b in bond_pairs(sc)])
    return sc


def bond_pairs(scene):
    import numpy as np

    act = np.asarray(scene.bond_active)
    return np.stack([np.asarray(scene.bond_i)[act], np.asarray(scene.bond_j)[act]], axis=1)


def wind_forcing(u=WIND):
    import seaice_jax as sj

    return sj.Forcing(wind=sj.forcing.constant(u, 0.0))


# ----------------------------------------------------------------------------- the groups
def intact(r: Runner, args):
    import seaice_jax as sj
    from seaice_jax.errors import ConfigError, TimestepError

    sc, f, p = sheet(), wind_forcing(), sj.Params()
    cfg = sj.Config.for_scene(sc, f)
    est = sj.stable_timestep(sc, p, f, cfg)
    ref = None
    for frac in sorted({0.9, 1.0, 1.1, *args.intact_extra}):
        extra = {}
        if frac > 1:  # the documented refusals first
            for how, kw in (("dt", {"dt": frac * est.dt_max}), ("dt_fraction", {"dt_fraction": frac})):
                try:
                    sj.run(sc, p, f, duration=100 * frac * est.dt_max, config=cfg, progress=False, **kw)
                    extra[f"refused_{how}"] = "not refused"
                except (TimestepError, ConfigError) as e:
                    extra[f"refused_{how}"] = f"{type(e).__name__}: {e}"
        row, _ = r.attempt("intact", f"{frac:g} x estimate", sc, p, f, cfg, fraction=frac, steps=args.steps, est=est,
                           extra=extra, reference=ref)
        ref = ref or row


def broken(r: Runner, args):
    import jax.numpy as jnp
    import numpy as np

    import seaice_jax as sj
    from seaice_jax.scene import polygons_of

    base = sheet()
    loose = sj.scene_from_polygons(polygons_of(base), fixed=base.fixed, bonds="none")
    f, p = wind_forcing(), sj.Params()
    cfg = sj.Config.for_scene(loose, f)
    est = sj.stable_timestep(loose, p, f, cfg)
    t0 = time.perf_counter()
    dt = 0.5 * est.dt_max
    spin = sj.run(loose, p, f, duration=args.spinup_steps * dt, dt=dt, output_interval=FRAME_STEPS * dt, config=cfg,
                  progress=False)
    # a new run segment: step 0 at the spin-up's end.  (Passed as it is, the state's step count
    # (8000) would go on with the new dt: time = time0 + step dt, so the frames' clock and a
    # divergence's step and time would be wrong -- what io.read_state and driver.restart avoid.)
    state = spin.final_state
    state = state.replace(time0=state.time, step=jnp.zeros_like(state.step))
    touching = int(np.sum(np.asarray(state.extra["contact"].f_n) > 0))
    spin_s = time.perf_counter() - t0
    _log(f"  broken: spin-up {args.spinup_steps} steps at 0.5 x {est.dt_max:.4g} s in {spin_s:.1f} s, "
         f"{touching} pairs in contact, max speed {np.abs(spin.velocities[-1]).max():.3g} m/s")
    extra = {"spinup_steps": args.spinup_steps, "spinup_wall_s": spin_s, "pairs_in_contact_at_start": touching}
    ref = None
    for frac in (0.9, 1.0, 1.1, *args.broken_extra):
        row, _ = r.attempt("broken", f"{frac:g} x estimate", loose, p, f, cfg, fraction=frac, steps=args.steps,
                           est=est, state=state, primed=True, extra=extra, reference=ref)
        ref = ref or row


def modulus(r: Runner, args):
    import seaice_jax as sj

    sc, f, p = sheet(), wind_forcing(), sj.Params()
    for k, label in ((100.0, "E_b x 100"), (0.01, "E_b / 100")):
        pk = p.replace(E_b=p.E_b * k)
        r.attempt("modulus", label, sc, pk, f, sj.Config.for_scene(sc, f), fraction=args.fraction, steps=args.steps)


def spacing(r: Runner, args):
    import seaice_jax as sj

    f, p = wind_forcing(), sj.Params()
    for s, label in ((10.0, "particles of 10 m"), (20000.0, "particles of 20 km")):
        sc = sheet(spacing=s)
        r.attempt("spacing", label, sc, p, f, sj.Config.for_scene(sc, f), fraction=args.fraction, steps=args.steps)


def full_model(r: Runner, case, setting, params, forcing, args, *, steps, wind, state=None, extra=None,
               spacing=SPACING):
    """The sheet with fracture (and so contact) on, one frame per step."""
    import numpy as np

    import seaice_jax as sj

    sc = sheet(spacing)
    cfg = sj.Config.for_scene(sc, forcing, fracture=True)
    row, traj = r.attempt(case, setting, sc, params, forcing, cfg, fraction=args.fraction, steps=steps, frame_steps=1,
                          state=state, wind=wind, extra=extra, keep=True)
    if traj is not None:
        real = np.asarray(sc.bond_active)
        intact_n = (traj.bond_intact & real).sum(axis=1)
        gone = np.flatnonzero(intact_n == 0)
        row.update(bonds_intact_by_step=[int(n) for n in intact_n[:6]], bonds_intact_end=int(intact_n[-1]),
                   all_broken_at_step=int(gone[0]) if len(gone) else None,
                   pairs_in_contact_end=int(np.sum(np.asarray(traj.final_state.extra["contact"].f_n) > 0)))
        _log(f"    intact bonds at steps 0..5: {row['bonds_intact_by_step']}, at the end {row['bonds_intact_end']}; "
             f"{row['pairs_in_contact_end']} pairs in contact at the end")
    return row


def wind(r: Runner, args):
    import seaice_jax as sj
    from seaice_jax.scene import polygons_of

    f = wind_forcing(60.0)
    full_model(r, "wind", "60 m/s wind, fracture + contact", sj.Params(), f, args, steps=args.steps, wind=60.0)
    full_model(r, "wind", "60 m/s wind, fracture + contact, particles of 5 km", sj.Params(), f, args,
               steps=args.steps, wind=60.0, spacing=5000.0)
    base = sheet()
    loose = sj.scene_from_polygons(polygons_of(base), fixed=base.fixed, bonds="none")
    r.attempt("wind", "60 m/s wind, broken pack (no bonds, contact)", loose, sj.Params(), f,
              sj.Config.for_scene(loose, f), fraction=args.fraction, steps=args.steps, wind=60.0)


def thickness(r: Runner, args):
    import seaice_jax as sj

    sc, f = sheet(), wind_forcing()
    for h in (0.1, 10.0):
        p = sj.Params(thickness=h)
        r.attempt("thickness", f"ice {h:g} m thick", sc, p, f, sj.Config.for_scene(sc, f), fraction=args.fraction,
                  steps=args.steps)


def float32(r: Runner, args):
    import numpy as np

    import seaice_jax as sj

    sc, f, p = sheet(shift=SHIFT), wind_forcing(), sj.Params()
    est = sj.stable_timestep(sc, p, f, sj.Config.for_scene(sc, f))
    disp = {}
    for prec in ("float64", "float32"):
        cfg = sj.Config.for_scene(sc, f, precision=prec)
        row, traj = r.attempt("float32", f"{prec}, coordinates of 1e6 m", sc, p, f, cfg, fraction=args.fraction,
                              steps=args.steps, est=est, dtype=prec, keep=True)
        if traj is not None:
            disp[prec] = (traj.positions[-1] - traj.positions[0], row)
    if len(disp) == 2:
        free = np.asarray(sc.active) & ~np.asarray(sc.fixed)
        a, b = disp["float64"][0][free], disp["float32"][0][free]
        rel = float(np.abs(a - b).max() / np.abs(a).max())
        disp["float32"][1].update(max_displacement_m=float(np.abs(a).max()), max_diff_m=float(np.abs(a - b).max()),
                                  rel_diff_vs_float64=rel)
        _log(f"    float32 against float64: max |dx| {np.abs(a - b).max():.3g} m of a displacement of "
             f"{np.abs(a).max():.3g} m (relative {rel:.3g})")


def allbreak(r: Runner, args):
    import jax.numpy as jnp
    import numpy as np

    import seaice_jax as sj

    sc = sheet()
    weak = sj.Params().replace(c_min=1.0, c_max=2.0, sigma_Nt=10.0, sigma_Nc=-10.0)
    rng = np.random.default_rng(0)
    free = np.asarray(sc.active) & ~np.asarray(sc.fixed)
    u0 = np.where(free[:, None], rng.normal(size=(sc.n_particles, 2)) * 0.01, 0.0)
    state = sj.initial_state(sc, jnp.float64).replace(u=jnp.asarray(u0))
    full_model(r, "allbreak", "every bond breaks (c 1-2 Pa, cut-offs +-10 Pa, 1 cm prestrain)", weak, wind_forcing(),
               args, steps=args.allbreak_steps, wind=WIND, state=state)


CASES = {"intact": intact, "broken": broken, "modulus": modulus, "spacing": spacing, "wind": wind,
         "thickness": thickness, "float32": float32, "allbreak": allbreak}


# ----------------------------------------------------------------------------- output
def _short(row) -> str:
    if row["outcome"] == "diverged":
        return (f"diverged at step {row['step']} (t = {row['time_s']:.4g} s); {row['frames_on_disk']} frames kept "
                f"on disk{'' if row['clean'] else ' -- NOT CLEAN'}")
    if row["outcome"] == "error":
        return row["message"]
    s = (f"{row['outcome']}: max speed {row['max_speed_m_s']:.2g} m/s ({row['max_speed_over_v_fd']:.2g} v_fd), "
         f"KE end {row['ke_end_J'] / row['ke_free_drift_J']:.2g} KE_fd")
    if "ke_max_over_reference" in row:
        s += f", KE max / reference {row['ke_max_over_reference']:.2g}"
    if "rel_diff_vs_float64" in row:
        s += f"; vs float64 {row['rel_diff_vs_float64']:.2g} rel."
    if "bonds_intact_end" in row:
        s += (f"; bonds {row['bonds']} -> {row['bonds_intact_by_step'][1]} after step 1, "
              f"{row['bonds_intact_end']} at the end; {row['pairs_in_contact_end']} pairs in contact")
    return s


def markdown(record) -> str:
    lines = ["| case | setting | dt [s] | estimate [s] (limited by) | dt / est. | steps | outcome | wall [s] |",
             "|---|---|---:|---|---:|---:|---|---:|"]
    for row in record["rows"]:
        lines.append(f"| {row['case']} | {row['setting']}{' (float32)' if row['dtype'] == 'float32' else ''} "
                     f"| {row['dt_s']:.4g} | {row['dt_estimate_s']:.4g} ({row['limited_by']}) | {row['fraction']:g} "
                     f"| {row.get('steps_run', '-')} / {row['steps']} | {_short(row)} | {row['wall_s']:.1f} |")
    msgs = [f"* {row['case']} / {row['setting']}: `{row['message']}`" for row in record["rows"] if "message" in row]
    refusals = [f"* {row['case']} / {row['setting']}, {k.removeprefix('refused_')}: `{v}`"
                for row in record["rows"] for k, v in row.items() if k.startswith("refused_")]
    out = "\n".join(lines)
    if refusals:
        out += "\n\nRefusals (before the row was run with `force=True`):\n\n" + "\n".join(refusals)
    if msgs:
        out += "\n\nMessages:\n\n" + "\n".join(msgs)
    return out + "\n"


def _plain(x):
    """JSON-safe: numpy scalars to Python, non-finite floats (an absent limit) to None."""
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if hasattr(x, "item") and not isinstance(x, (str, bytes)):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", nargs="+", default=list(GROUPS), choices=GROUPS, help="groups of rows to run")
    ap.add_argument("--steps", type=int, default=4000, help="steps of a row (default 4000)")
    ap.add_argument("--fraction", type=float, default=0.9,
                    help="dt / estimate of the modulus, spacing, wind, thickness, float32 and allbreak rows "
                         "(default 0.9: inside the estimate, which at 1.0 x is only marginally stable)")
    ap.add_argument("--intact-extra", type=float, nargs="*", default=[0.99],
                    help="further dt / estimate values of the intact sheet")
    ap.add_argument("--spinup-steps", type=int, default=8000, help="spin-up of the broken pack, at 0.5 x the estimate")
    ap.add_argument("--broken-extra", type=float, nargs="*", default=[1.25, 1.5, 2.0, 8.0, 64.0, 300.0],
                    help="further dt / estimate values of the broken pack")
    ap.add_argument("--allbreak-steps", type=int, default=300)
    ap.add_argument("--no-cache", action="store_true",
                    help="no compilation cache (default: a fresh one in a temporary folder, for this invocation)")
    ap.add_argument("--out", default=None, help="JSON file (default: out/benchmarks/extremes.json, or "
                    "benchmarks/results/extremes_<platform>.json with --write-results)")
    ap.add_argument("--write-results", action="store_true",
                    help="write benchmarks/results/extremes_<platform>.json (the committed record)")
    return ap


def output_paths(args, platform: str = "cpu") -> list[Path]:
    """Every file a run with these arguments writes (``platform``: JAX's, e.g. "cpu")."""
    if args.out:
        return [Path(args.out)]
    return [RESULTS / f"extremes_{platform}.json" if args.write_results else OUT / "extremes.json"]


def main(argv=None):
    args = build_parser().parse_args(argv)

    import jax

    jax.config.update("jax_enable_x64", True)  # the application chooses; the library never does
    with tempfile.TemporaryDirectory(prefix="seaice_extremes_") as tmp:
        if not args.no_cache:
            jax.config.update("jax_compilation_cache_dir", str(Path(tmp) / "xla_cache"))
            jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
            jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
        env = environment(jax)
        r = Runner(Path(tmp))
        t0 = time.perf_counter()
        for name in args.cases:
            _log(f"{name}:")
            CASES[name](r, args)
        total = time.perf_counter() - t0
    record = {"benchmark": "extremes", "env": env, **env, "dtype": "float64 (float32 where a row says so)",
              "argv": sys.argv[1:] if argv is None else list(argv), "scene": f"sj.sheet({NX}, {NY}, spacing=...)",
              "steps": args.steps, "fraction": args.fraction, "speed_bound_x_v_fd": SPEED_BOUND,
              "compilation_cache": not args.no_cache, "total_wall_s": total, "rows": r.rows}
    table = markdown(record)
    print(table)
    print(f"total {total:.0f} s", file=sys.stderr)
    (path,) = output_paths(args, env["platform"])
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_plain(record), indent=1))
    _log(f"wrote {path}")
    return record


if __name__ == "__main__":
    main()
