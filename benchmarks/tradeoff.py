"""The speed/accuracy trade measured on the channel's break-up (issue 13, items 2 and 4).

    python benchmarks/tradeoff.py [--runs NAME,...] [--no-terms] [--terms] [--replot] [--write-results]

The idealized channel (``seaice_jax.scene.channel``) at a reduced resolution (base: 500 cells,
Lloyd seed 0, cohesion seed 0), the paper's forcing (``recommended_forcing``: wind 0 -> 22 m/s
southward over 24 h), 24 h simulated, fracture (non-local) and contact on, float64, dt = 0.5 x the
stable estimate, frames every 600 s.  One setting at a time is changed against that base:

* particle count 250 / 500 / 1000 (reference: 1000);
* dt 0.25 / 0.5 / 0.75 x the stable estimate (reference: 0.25);
* float32 against float64 (reference: float64), and float64 with the contact narrow phase in
  float32 (``Config.contact_narrow_precision``);
* contact: the default (broad phase rebuilt every frame of 600 s, skin half the median bounding
  radius), rebuilt every 150 s (reference), skin halved;
* fracture: non-local (the paper's; reference) against local;

and a seed ensemble of the base (cohesion seeds 0, 1, 2; Lloyd seed 1 where run) gives the
seed-to-seed spread (sample standard deviation) of every output.  Outputs per run: time of the
first broken bond (frame resolution, 600 s), broken bond fraction at 18, 21 and 24 h, the number
of floes of free ice at 24 h and their area power-law exponent (truncated-power-law maximum
likelihood, ``scene.quantize.fit_powerlaw_exponent``, between the smallest and the largest floe),
the ice mass exported through two gates across the ice (``diagnostics.exported_area``): the exit of
the straight channel (y = 80 km, what passes the arch) and the middle of the outlet (y = 40 km, the
outlet ice drifting away), and the arch position: the lowest centroid y of the free particles of
the central band (60 <= x <= 80 km) that are at rest (speed below 1 cm/s) at 24 h.  Costs: wall
and CPU seconds (``getrusage`` user + sys of this process) of the stepping, the compilation,
the timestep estimate and the scene build apart; steps, dt, particle-steps.

Every finished run is cached as ``out/tradeoff/runs/NAME.json`` and skipped when the script is
run again; ``--replot`` only redraws the table and the figure from those.  ``--terms`` (also part
of the default run unless ``--no-terms``) measures ms per step of the compiled chunk on the base
scene with each physics term on and off (200 steps, compile apart, median of 3 calls).

Outputs go to ``out/tradeoff/`` (git-ignored): ``tradeoff_channel.json``, ``tradeoff_pareto.png``;
with ``--write-results`` to ``benchmarks/results/`` (the committed records).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import resource
import statistics
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _common import RESULTS, environment  # noqa: E402

OUT = HERE.parent / "out" / "tradeoff"  # the default: git-ignored
CACHE = OUT / "runs"
NAME_JSON = "tradeoff_channel.json"
NAME_PNG = "tradeoff_pareto.png"
KM = 1000.0
HOURS = 24.0
FRAME_S = 600.0
AT_HOURS = (18.0, 21.0, 24.0)  # nothing breaks before 17 h at 500 particles (12 h: 0 in every run)
GATES = {"export_y80_Mt": 80 * KM, "export_y40_Mt": 40 * KM}
BAND = (60 * KM, 80 * KM)  # central band of the straight channel (50-90 km) for the arch
REST_SPEED = 0.01  # m/s

BASE = dict(n=500, seed=0, cohesion_seed=0, dt_fraction=0.5, precision="float64", rebuild_per_frame=1,
            skin_factor=1.0, fracture_mode="nonlocal", narrow_precision="")
# name -> (axis, change against BASE); in the order they run (the cheap ones first)
SETTINGS = {
    "base": ("base", {}),
    "seed_c1": ("seed", {"cohesion_seed": 1}),
    "seed_c2": ("seed", {"cohesion_seed": 2}),
    "n250": ("particles", {"n": 250}),
    "float32": ("precision", {"precision": "float32"}),
    "local": ("fracture", {"fracture_mode": "local"}),
    "dt0.75": ("dt", {"dt_fraction": 0.75}),
    "rebuild150s": ("contact", {"rebuild_per_frame": 4}),
    "n1000": ("particles", {"n": 1000}),
    "dt0.25": ("dt", {"dt_fraction": 0.25}),
    "skin0.5": ("contact", {"skin_factor": 0.5}),
    "seed_l1": ("seed", {"seed": 1, "cohesion_seed": 0}),
    "seed_c3": ("seed", {"cohesion_seed": 3}),
    "narrow32": ("precision", {"narrow_precision": "float32"}),
}
# per axis: the settings from the most accurate (the reference) to the least; "base" is the base run
AXES = {
    "particles": ["n1000", "base", "n250"],
    "dt": ["dt0.25", "base", "dt0.75"],
    "precision": ["base", "float32", "narrow32"],
    "contact": ["rebuild150s", "base", "skin0.5"],
    "fracture": ["base", "local"],
}
OUTPUTS = ["t_first_break_h", *[f"broken_frac_{int(h)}h" for h in AT_HOURS], "floes_24h", "floe_exponent_24h",
           *GATES, "arch_y_km"]


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", default=",".join(SETTINGS),
                    help=f"comma-separated settings to run (default: all, in order: {','.join(SETTINGS)})")
    ap.add_argument("--terms", action="store_true", help="only the cost-per-term table (no simulations)")
    ap.add_argument("--no-terms", action="store_true", help="skip the cost-per-term table")
    ap.add_argument("--term-steps", type=int, default=200)
    ap.add_argument("--replot", action="store_true", help="redraw the record and figure from the cached runs only")
    ap.add_argument("--hours", type=float, default=HOURS, help="simulated hours per run (24)")
    ap.add_argument("--write-results", action="store_true",
                    help="write the record and figure into benchmarks/results/ instead of out/tradeoff/")
    return ap


def output_paths(args) -> list[Path]:
    """Every committed-or-not file a run with these arguments writes (the cached runs under
    out/tradeoff/runs/ aside: always git-ignored)."""
    if args.write_results:
        return [RESULTS / NAME_JSON, RESULTS / NAME_PNG]
    return [OUT / NAME_JSON, OUT / NAME_PNG, OUT / "tradeoff_tables.md"]


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


# ----------------------------------------------------------------------------- one run
def setting(name: str) -> dict:
    return {**BASE, **SETTINGS[name][1]}


def outputs(scene_np, tr, params) -> dict:
    from seaice_jax import diagnostics
    from seaice_jax.scene.quantize import fit_powerlaw_exponent

    times = np.asarray(tr.times)
    ba = np.asarray(scene_np.bond_active, bool)
    n_bonds = int(ba.sum())
    intact = np.asarray(tr.bond_intact, bool) & ba
    n_broken = n_bonds - intact.sum(axis=1)
    first = np.flatnonzero(n_broken > 0)
    out = {"t_first_break_h": float(times[first[0]] / 3600) if len(first) else float("nan")}
    for h in AT_HOURS:
        k = int(np.argmin(np.abs(times - h * 3600)))
        out[f"broken_frac_{int(h)}h"] = float(n_broken[k] / n_bonds)
    areas = diagnostics.floe_areas(scene_np, intact[-1], include_fixed=False)
    out["floes_24h"] = int(len(areas))
    out["floe_exponent_24h"] = (fit_powerlaw_exponent(areas, areas.min() * 0.999, areas.max() * 1.001)
                                if len(areas) >= 3 and areas.max() > areas.min() * 1.01 else float("nan"))
    rho_h = params.rho_i * params.thickness
    for key, y in GATES.items():
        a = diagnostics.exported_area(scene_np, tr.positions, (70 * KM, y), (0.0, -1.0))
        out[key] = float(rho_h * a[-1] / 1e9)
    free = np.asarray(scene_np.active, bool) & ~np.asarray(scene_np.fixed, bool)
    x, v = np.asarray(tr.positions[-1]), np.asarray(tr.velocities[-1])
    rest = free & (x[:, 0] >= BAND[0]) & (x[:, 0] <= BAND[1]) & (np.hypot(v[:, 0], v[:, 1]) < REST_SPEED)
    out["arch_y_km"] = float(x[rest, 1].min() / KM) if rest.any() else float("nan")
    out["broken_frac_series"] = [[float(t / 3600), float(b / n_bonds)] for t, b in zip(times, n_broken)]
    return out


def run_one(name: str, hours: float) -> dict:
    import jax

    import seaice_jax as sj
    from seaice_jax import driver
    from seaice_jax.scene.channel import channel_scene, recommended_forcing

    s = setting(name)
    c0, w0 = _cpu(), time.perf_counter()
    scene, _ = channel_scene(s["n"], seed=s["seed"], cohesion_seed=s["cohesion_seed"])
    scene_s, scene_cpu = time.perf_counter() - w0, _cpu() - c0
    forcing = recommended_forcing()
    params = sj.Params()
    cfg = sj.Config.for_scene(scene, forcing, fracture=True, contact=True, precision=s["precision"],
                              fracture_mode=s["fracture_mode"], contact_narrow_precision=s["narrow_precision"])
    duration = hours * 3600.0
    c1, w1 = _cpu(), time.perf_counter()
    plan = driver.prepare(scene, [params], forcing, cfg, duration=duration, dt=None, output_interval=FRAME_S,
                          dt_fraction=s["dt_fraction"])
    if s["rebuild_per_frame"] != 1:
        r = math.ceil(plan.config.steps_per_frame / s["rebuild_per_frame"])
        dt_run, n_frames, c2 = driver.frame_schedule(plan.config.replace(contact_rebuild_steps=r), duration, plan.dt,
                                                     FRAME_S, exact_dt=False)
        plan = dataclasses.replace(plan, config=c2, dt=dt_run, n_frames=n_frames)
    if s["skin_factor"] != 1.0:
        plan = dataclasses.replace(plan, config=plan.config.replace(
            contact_skin=float(plan.config.contact_skin * s["skin_factor"])))
    prep_s, prep_cpu = time.perf_counter() - w1, _cpu() - c1
    mark = {}

    def say(msg):
        if msg.startswith("compiled the chunk") and "cpu" not in mark:
            mark["cpu"], mark["wall"] = _cpu(), time.perf_counter()

    c3, w3 = _cpu(), time.perf_counter()
    res = driver.drive(plan, scene, [params], forcing, None, writer=None, keep_frames=True, show=False, say=say)
    c4, w4 = _cpu(), time.perf_counter()
    tr = driver._trajectories(res, scene, [params])[0]
    st = res.stats
    scene_np = scene.to_numpy()
    rec = {"name": name, "axis": SETTINGS[name][0], "setting": s, "hours": hours,
           "n_particles": int(scene.n_active), "n_ice": int(np.sum(np.asarray(scene_np.active) & ~np.asarray(scene_np.fixed))),
           "n_bonds": int(scene.n_active_bonds), "dt": st["dt"], "dt_estimate": st["dt_estimate"],
           "dt_limited_by": st["estimate"], "steps": int(st["steps"]),
           "particle_steps": int(st["steps"]) * int(scene.n_active),
           "contact_rebuild_steps": int(res.plan.config.contact_rebuild_steps),
           "contact_skin_m": float(res.plan.config.contact_skin), "buffer_growths": st["buffer_growths"],
           "wall_s": w4 - mark.get("wall", w3), "cpu_s": c4 - mark.get("cpu", c3),
           "compile_wall_s": st["compile_s"], "compile_cpu_s": mark.get("cpu", c4) - c3,
           "estimate_wall_s": prep_s, "estimate_cpu_s": prep_cpu, "scene_wall_s": scene_s, "scene_cpu_s": scene_cpu,
           "drive_wall_s": st["wall_s"], "stopped_early": bool(res.stopped_early),
           "config": driver.json_dict(res.plan.config),
           "environment": environment(jax)}
    rec["cpu_s_per_sim_hour"] = rec["cpu_s"] / hours
    rec["wall_s_per_sim_hour"] = rec["wall_s"] / hours
    rec["outputs"] = outputs(scene_np, tr, params)
    return rec


# ----------------------------------------------------------------------------- cost per term
def terms_table(steps: int) -> dict:
    import jax
    import jax.numpy as jnp

    import seaice_jax as sj
    from seaice_jax import contact
    from seaice_jax.rollout import make_chunk, make_prime
    from seaice_jax.scene.channel import channel_scene, recommended_forcing
    from seaice_jax.state import initial_state
    from seaice_jax.step import prepare

    F64 = jnp.float64
    scene, _ = channel_scene(BASE["n"], seed=0, cohesion_seed=0)
    forcing = recommended_forcing()
    params = sj.Params()
    full = sj.Config.for_scene(scene, forcing, fracture=True, contact=True).replace(
        steps_per_frame=steps, frames_per_chunk=1, contact_rebuild_steps=steps)
    dt = 0.5 * sj.stable_timestep(scene, params, forcing, contact.sized_config(full, scene)).dt_max
    # the intact sheet at rest at t = 0 (the wind ramp starts at 0 m/s): contact has only the pairs
    # touching at the start, so its cost here is that of intact ice, not of the broken pack
    variants = [("all on (bonds, contact, fracture, wind, ocean and spin drag)", {})]
    for f, label in [("contact", "contact"), ("fracture", "fracture"), ("wind", "wind drag")]:
        variants.append((f"{label} off", {f: False}))
    variants.append(("ocean and spin drag off", {"ocean_drag": False, "spin_drag": False}))
    variants.append(("bonds only (contact, fracture, drags, wind off)",
                     dict(contact=False, fracture=False, wind=False, ocean_drag=False, spin_drag=False)))
    variants.append(("nothing (integrator only)", dict(bonds=False, contact=False, fracture=False, wind=False,
                                                       ocean_drag=False, spin_drag=False)))
    sc, fo, pa = scene.astype(F64), forcing.astype(F64), params.astype(F64)
    d_dt = jnp.asarray(dt, F64)
    rows = []
    for label, change in variants:
        cfg = full.replace(**change)
        if cfg.contact:
            cfg = contact.sized_config(cfg, scene)
        st0 = prepare(cfg, initial_state(scene, F64), sc)
        st0 = jax.jit(make_prime(cfg))(st0, pa, sc, fo, d_dt)
        fn = jax.jit(make_chunk(cfg))
        t0 = time.perf_counter()
        compiled = fn.lower(st0, pa, sc, fo, d_dt).compile()
        compile_s = time.perf_counter() - t0
        jax.block_until_ready(compiled(st0, pa, sc, fo, d_dt))
        ts, cs = [], []
        for _ in range(3):
            c, t1 = _cpu(), time.perf_counter()
            out, _ = compiled(st0, pa, sc, fo, d_dt)
            jax.block_until_ready(out)
            ts.append(time.perf_counter() - t1)
            cs.append(_cpu() - c)
        row = {"variant": label, "change": change, "terms": cfg.terms(), "compile_s": compile_s,
               "ms_per_step": 1e3 * statistics.median(ts) / steps, "cpu_ms_per_step": 1e3 * statistics.median(cs) / steps,
               "all_ms_per_step": [1e3 * t / steps for t in ts]}
        rows.append(row)
        print(f"  terms: {label}: {row['ms_per_step']:.3f} ms/step wall, {row['cpu_ms_per_step']:.3f} ms/step CPU "
              f"(compile {compile_s:.1f} s)", flush=True)
    return {"particles": int(scene.n_active), "bonds": int(scene.n_active_bonds), "steps": steps, "dt": dt,
            "state": "intact sheet at rest (t = 0), wind ramp from 0", "rows": rows, "environment": environment(jax)}


# ----------------------------------------------------------------------------- tables
def spreads(runs: dict) -> dict:
    """Sample standard deviation of each output over the seed runs (base included), and the floor
    used where the seeds agree exactly (the output's resolution)."""
    seeds = [r for k, r in runs.items() if k == "base" or SETTINGS[k][0] == "seed"]
    base = runs["base"]
    floor = {"t_first_break_h": FRAME_S / 3600, "floes_24h": 1.0, "floe_exponent_24h": 0.01,
             "arch_y_km": math.sqrt(20800e6 / base["n_particles"]) / KM}  # one particle across
    for h in AT_HOURS:
        floor[f"broken_frac_{int(h)}h"] = 1.0 / base["n_bonds"]
    for key in GATES:
        floor[key] = 20800e6 / base["n_particles"] * 900.0 / 1e9  # one base particle of 1 m ice [Mt]
    out = {}
    for o in OUTPUTS:
        vals = np.array([r["outputs"][o] for r in seeds], float)
        ok = vals[np.isfinite(vals)]
        sd = float(np.std(ok, ddof=1)) if len(ok) >= 2 else float("nan")
        out[o] = {"values": vals.tolist(), "mean": float(np.mean(ok)) if len(ok) else float("nan"), "std": sd,
                  "floor": floor[o], "used": max(sd, floor[o]) if np.isfinite(sd) else floor[o]}
    return {"seeds": [r["name"] for r in seeds], "outputs": out}


def compare(runs: dict, spread: dict) -> list:
    rows = []
    for axis, names in AXES.items():
        have = [n for n in names if n in runs]
        if not have:
            continue
        ref = have[0]
        for n in have:
            r = runs[n]
            diffs = {}
            for o in OUTPUTS:
                a, b = r["outputs"][o], runs[ref]["outputs"][o]
                if np.isfinite(a) and np.isfinite(b):
                    diffs[o] = abs(a - b) / spread["outputs"][o]["used"]
                elif np.isfinite(a) != np.isfinite(b):
                    diffs[o] = float("inf")
                else:
                    diffs[o] = 0.0
            fin = [d for d in diffs.values() if np.isfinite(d)]
            rows.append({"axis": axis, "name": n, "reference": ref, "cpu_s_per_sim_hour": r["cpu_s_per_sim_hour"],
                         "wall_s_per_sim_hour": r["wall_s_per_sim_hour"], "diff_in_spreads": diffs,
                         "mean_diff": float(np.mean(fin)) if fin else float("nan"),
                         "max_diff": float(max(diffs.values())) if diffs else float("nan")})
    return rows


def label(name: str) -> str:
    return {"base": "base (500, dt 0.5, f64, default contact, non-local)", "n1000": "1000 particles",
            "n250": "250 particles", "dt0.25": "dt 0.25 x estimate", "dt0.75": "dt 0.75 x estimate",
            "float32": "float32", "narrow32": "float64, narrow phase float32", "local": "local fracture", "rebuild150s": "contact rebuilt every 150 s",
            "skin0.5": "contact skin x 0.5", "seed_c1": "cohesion seed 1", "seed_c2": "cohesion seed 2",
            "seed_l1": "Lloyd seed 1", "seed_c3": "cohesion seed 3"}.get(name, name)


def figure(path: Path, runs: dict, rows: list, spread: dict):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(15, 6), layout="constrained", width_ratios=[1.4, 1])
    colors = {"particles": "C0", "dt": "C1", "precision": "C2", "contact": "C3", "fracture": "C4"}
    a = ax[0]
    for axis, c in colors.items():
        pts = [r for r in rows if r["axis"] == axis]
        if not pts:
            continue
        a.plot([r["cpu_s_per_sim_hour"] for r in pts], [r["mean_diff"] for r in pts], "-", color=c, lw=0.8,
               alpha=0.6)
        for r in pts:
            ref = r["name"] == r["reference"]
            a.scatter(r["cpu_s_per_sim_hour"], r["mean_diff"], color=c, s=70 if ref else 35,
                      marker="*" if ref else "o", zorder=3, label=axis if r is pts[0] else None)
            if r["name"] != "base":
                on_zero = r["mean_diff"] < 0.05  # several settings sit on the zero line: labels upright
                a.annotate(label(r["name"]) + (" (ref.)" if ref else ""), (r["cpu_s_per_sim_hour"], r["mean_diff"]),
                           fontsize=7, xytext=(0, 6) if on_zero else (4, 4), textcoords="offset points", color=c,
                           rotation=80 if on_zero else 0, ha="center" if on_zero else "left", va="bottom")
    # the seed runs against the base: what a difference of pure chaos looks like
    base = runs["base"]
    for n, r in runs.items():
        if r["axis"] != "seed":
            continue
        d = [abs(r["outputs"][o] - base["outputs"][o]) / spread["outputs"][o]["used"] for o in OUTPUTS
             if np.isfinite(r["outputs"][o]) and np.isfinite(base["outputs"][o])]
        a.scatter(r["cpu_s_per_sim_hour"], np.mean(d), color="0.5", marker="x", s=30, zorder=2)
        a.annotate(label(n) + " vs base", (r["cpu_s_per_sim_hour"], np.mean(d)), fontsize=7, xytext=(4, -9),
                   textcoords="offset points", color="0.4")
    a.annotate("base", (base["cpu_s_per_sim_hour"], 0), fontsize=8, xytext=(4, -12), textcoords="offset points")
    a.axhline(1.0, color="k", lw=0.7, ls=":")
    a.annotate("1 seed spread", (0.01, 1.0), xycoords=("axes fraction", "data"), fontsize=7, va="bottom")
    a.set_xscale("log")
    a.set_yscale("symlog", linthresh=1.0)
    a.set_ylim(-0.05, None)
    a.set_xlabel("CPU seconds of stepping per simulated hour (user + sys; compile apart)")
    a.set_ylabel("mean over the outputs of |run - axis reference| / seed spread (symlog)")
    a.set_title("channel break-up over 24 h: error against cost, one setting changed at a time\n"
                "(star: the axis's most accurate setting; grey x: other seeds of the base)", fontsize=10)
    a.legend(fontsize=8, loc="upper right")
    a = ax[1]
    for n, r in runs.items():
        s_ = np.array(r["outputs"]["broken_frac_series"])
        ls = ":" if r["axis"] == "seed" else "-"
        c = "k" if n == "base" else ("0.45" if r["axis"] == "seed" else colors.get(r["axis"]))
        ls = "--" if n in ("n250", "dt0.75", "skin0.5") else ls
        a.plot(s_[:, 0], 100 * s_[:, 1], ls=ls, color=c, lw=1.8 if n == "base" else 0.9, label=label(n))
    a.set_xlim(12, 24.2)
    a.set_xlabel("time [h] (nothing breaks before 12 h in any run)")
    a.set_ylabel("broken bonds [% of bonds]")
    a.set_title("broken bond fraction against time", fontsize=10)
    a.legend(fontsize=7)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fmt(v, o):
    if not np.isfinite(v):
        return "-"
    if o.startswith("broken"):
        return f"{100 * v:.2f}%"
    if o == "floes_24h" and float(v).is_integer():
        return f"{int(v)}"
    return f"{v:.3g}" if abs(v) < 1e4 else f"{v:.0f}"


def markdown(rec: dict) -> str:
    runs, rows, spread = rec["runs"], rec["comparison"], rec["spread"]
    short = {"t_first_break_h": "first break [h]", **{f"broken_frac_{int(h)}h": f"broken {int(h)} h" for h in AT_HOURS}, "floes_24h": "floes 24 h", "floe_exponent_24h": "FSD exponent",
             "export_y80_Mt": "export y=80 km [Mt]", "export_y40_Mt": "export y=40 km [Mt]", "arch_y_km": "arch y [km]"}
    lines = ["| run | particles | dt [s] (fraction) | steps | particle-steps | CPU s | wall s | CPU s / sim h | "
             "compile s (wall) | buffer regrowths | " + " | ".join(short[o] for o in OUTPUTS) + " |",
             "|---" * (10 + len(OUTPUTS)) + "|"]
    for n, r in runs.items():
        lines.append(f"| {label(n)} | {r['n_particles']} | {r['dt']:.3f} ({r['setting']['dt_fraction']}) | {r['steps']:,} | "
                     f"{r['particle_steps']:.3g} | {r['cpu_s']:.0f} | {r['wall_s']:.0f} | {r['cpu_s_per_sim_hour']:.1f} | "
                     f"{r['compile_wall_s']:.0f} | {r['buffer_growths']} | " + " | ".join(fmt(r["outputs"][o], o) for o in OUTPUTS) + " |")
    lines += ["", "Seed spread (sample standard deviation over " + ", ".join(spread["seeds"]) +
              "; where the seeds agree the resolution of the output is used instead, marked *):", "",
              "| | " + " | ".join(short[o] for o in OUTPUTS) + " |", "|---" * (1 + len(OUTPUTS)) + "|",
              "| mean | " + " | ".join(fmt(spread["outputs"][o]["mean"], o) for o in OUTPUTS) + " |",
              "| spread used | " + " | ".join(
                  fmt(spread["outputs"][o]["used"], o) + ("*" if not spread["outputs"][o]["std"] > spread["outputs"][o]["floor"] else "")
                  for o in OUTPUTS) + " |", "",
              "Difference from the axis reference in seed spreads (|run - reference| / spread):", "",
              "| axis | run | reference | CPU s / sim h | " + " | ".join(short[o] for o in OUTPUTS) + " | mean | max |",
              "|---" * (6 + len(OUTPUTS)) + "|"]
    for r in rows:
        lines.append(f"| {r['axis']} | {label(r['name'])} | {label(r['reference'])} | {r['cpu_s_per_sim_hour']:.1f} | " +
                     " | ".join(f"{r['diff_in_spreads'][o]:.2g}" for o in OUTPUTS) +
                     f" | {r['mean_diff']:.2g} | {r['max_diff']:.2g} |")
    if rec.get("terms"):
        t = rec["terms"]
        lines += ["", f"Cost of each physics term ({t['particles']} particles, {t['bonds']} bonds, {t['steps']} steps "
                  f"of {t['dt']:.3f} s, {t['state']}; median of 3 calls, compile apart):", "",
                  "| configuration | terms traced | ms / step (wall) | ms / step (CPU) | compile s |", "|---|---|---|---|---|"]
        for row in t["rows"]:
            lines.append(f"| {row['variant']} | {', '.join(row['terms']) or 'none'} | {row['ms_per_step']:.3f} | "
                         f"{row['cpu_ms_per_step']:.3f} | {row['compile_s']:.1f} |")
    return "\n".join(lines)


def assemble(hours: float, terms: dict | None) -> dict:
    import jax

    runs = {}
    # a clean checkout has no cache: the committed record holds every run in full, so --replot redraws
    # from it (a cached run of the same name replaces its entry)
    committed = RESULTS / "tradeoff_channel.json"
    saved = json.loads(committed.read_text()).get("runs", {}) if committed.is_file() else {}
    for n in SETTINGS:
        p = CACHE / f"{n}.json"
        if p.exists() or n in saved:
            r = json.loads(p.read_text()) if p.exists() else dict(saved[n])
            if r.get("hours") == hours:
                ser = np.array(r["outputs"]["broken_frac_series"])  # the fractions at AT_HOURS, from the series
                for h in AT_HOURS:
                    r["outputs"][f"broken_frac_{int(h)}h"] = float(ser[np.argmin(np.abs(ser[:, 0] - h)), 1])
                runs[n] = r
    rec = {"environment": environment(jax), "base": BASE, "hours": hours, "frame_s": FRAME_S,
           "definitions": {"t_first_break_h": "time of the first frame (600 s apart) with a broken bond",
                           "broken_frac": "broken / all real bonds (fixed wall particles' bonds included)",
                           "floes_24h": "connected components of free ice particles over intact bonds at 24 h",
                           "floe_exponent_24h": "truncated power-law MLE exponent of the floe areas, p(A) ~ A^-a",
                           "export": "mass of free ice whose centroid crossed the gate (y = 80 or 40 km, towards -y) "
                                     "since t = 0, rho_i x thickness x area",
                           "arch_y_km": f"lowest centroid y of the free particles with {BAND[0]/KM:.0f} <= x <= "
                                        f"{BAND[1]/KM:.0f} km and speed < {REST_SPEED} m/s at 24 h",
                           "cpu_s": "user + sys CPU seconds of this process during the stepping (compile apart)"},
           "runs": runs}
    if "base" in runs:
        rec["spread"] = spreads(runs)
        rec["comparison"] = compare(runs, rec["spread"])
    if terms is None and (OUT / "terms.json").exists():
        terms = json.loads((OUT / "terms.json").read_text())
    if terms is None and committed.is_file():
        terms = json.loads(committed.read_text()).get("terms")
    rec["terms"] = terms
    return rec


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    json_path, png_path = output_paths(args)[:2]
    import jax

    jax.config.update("jax_enable_x64", True)
    CACHE.mkdir(parents=True, exist_ok=True)
    terms = None
    if not args.replot:
        if not args.terms:
            for n in [s for s in args.runs.split(",") if s]:
                if n not in SETTINGS:
                    raise SystemExit(f"tradeoff: unknown run {n!r}; known: {', '.join(SETTINGS)}")
                p = CACHE / f"{n}.json"
                if p.exists() and json.loads(p.read_text()).get("hours") == args.hours:
                    print(f"{n}: cached ({p})", flush=True)
                    continue
                r = run_one(n, args.hours)
                p.write_text(json.dumps(r, indent=1))
                o = r["outputs"]
                print(f"{n}: {r['n_particles']} particles, {r['steps']:,} steps of {r['dt']:.3f} s, "
                      f"{r['cpu_s']:.0f} CPU s / {r['wall_s']:.0f} wall s stepping (compile {r['compile_wall_s']:.0f} s); "
                      f"first break {o['t_first_break_h']:.2f} h, broken 24 h {100 * o['broken_frac_24h']:.2f}%, "
                      f"{o['floes_24h']} floes, export y80 {o['export_y80_Mt']:.3g} Mt, y40 {o['export_y40_Mt']:.3g} Mt, "
                      f"arch y {o['arch_y_km']:.1f} km", flush=True)
        if args.terms or not args.no_terms:
            tp = OUT / "terms.json"
            if tp.exists() and not args.terms:
                print(f"terms: cached ({tp})", flush=True)
            else:
                terms = terms_table(args.term_steps)
                tp.write_text(json.dumps(terms, indent=1))
    rec = assemble(args.hours, terms)
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(rec, indent=1))
    if "comparison" in rec:
        figure(png_path, rec["runs"], rec["comparison"], rec["spread"])
        if not args.write_results:
            (OUT / "tradeoff_tables.md").write_text(markdown(rec) + "\n")
        print(markdown(rec))
    print(f"wrote {json_path}" + (f" and {png_path}" if "comparison" in rec else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
