"""The paper's statements about Nares Strait (section 6), checked on our run, and ``results.json``.

    python experiments/nares/paper_checks.py                      # into out/nares/ (git-ignored)
    python experiments/nares/paper_checks.py --write-results      # experiments/nares/results.json + figure

Reads only the committed snapshots (``snapshots/``: ``nares_scene.npz``, ``nares_XXh.npz``,
``nares_frames.json``; see ``snapshots.py``), so it runs in seconds without the run's netCDF output.
Each statement is reported as ``holds`` / ``does not hold`` / ``not evaluated`` at every snapshot
time, with the numbers it was decided on.  The tests and their thresholds are fixed here and named
in the output:

* **landfast ice in the fjords and inlets stays put** -- for each side inlet (:data:`INLETS`, boxes of
  reference positions drawn on ``nares_checks.png``): the fraction of its free particles that moved
  less than :data:`LANDFAST_M` from where they started; holds if that is at least
  :data:`LANDFAST_FRACTION` in every inlet.
* **a stable arch where Kennedy Channel enters the basin** -- the same test on the free ice of Kennedy
  Channel (reference ``y`` above :data:`KENNEDY_Y_M`), with the stricter :data:`ARCH_FRACTION`.
* **an arch-like crack forms upstream of the southern arch** -- a crack that "completely separates the
  ice upstream from the ice downstream" (the paper's definition of an arch, section 1): holds if no floe
  (connected intact bonds among the free particles) holds particles both at the constriction (now
  within :data:`CONSTRICTION_M` upstream of the gate, or beyond it) and in the basin (now more than
  :data:`BASIN_M` upstream).  Reported with the area of the constriction ice still connected to the
  basin.
* **the southern arch fails and floes exit** -- holds if ice has crossed the gate (exported mass > 0,
  rising over the last :data:`RISING_FRAMES` frames of the table) and the exported particles belong to
  at least :data:`MIN_EXIT_FLOES` floes of two or more particles ("several floe-like objects").
* **lower cohesion gives more small floes and more export** -- needs runs at two or more cohesion
  ranges; ``not evaluated`` until their snapshots exist (``--snapshots DIR`` per range).

``results.json`` holds, per cohesion range (and, once run, the 12,753-particle check): the broken bond
fraction, floe count, largest floe, the power-law exponent of the floe areas (``figures.pareto_mle``,
floes of 5 particles or more), the exported mass at 24, 48 and 72 h (``null`` where no frame), the
statements, and a comparison with published observations.
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
DEFAULT_OUT = ROOT / "out" / "nares"  # git-ignored
RESULTS = HERE / "results.json"
FIGURE = HERE / "figures" / "nares_checks.png"
KM = 1e3

#: side inlets and fjords off Kane Basin: boxes (x0, x1, y0, y1) [km] of reference centroids, each the
#: inside of an arm of the ice beyond the narrowing of the coast at its mouth, read off the coastline of
#: the reference scene (``nares_scene.npz``; they are drawn on ``nares_checks.png``)
INLETS = {
    "western inlet at y = 95 km": (5, 32, 86, 104),
    "western inlet at y = 58 km": (8, 28, 48, 69),
    "north-western inlet at x = 70 km": (64, 78, 130, 146),
    "western bay at y = 160 km": (103, 118, 154, 166),
    "western bay at y = 182 km": (112, 128, 176, 188),
    "eastern fjord at y = 160 km": (224, 242, 150, 168),
}
KENNEDY_Y_M = 205e3      # Kennedy Channel: free ice whose reference centroid is north of this
LANDFAST_M = 100.0       # "stays put": moved less than this from its reference position
LANDFAST_FRACTION = 0.90  # of an inlet's free particles
ARCH_FRACTION = 0.95     # of Kennedy Channel's free particles
CONSTRICTION_M = 10e3    # the ice at the southern arch: within this upstream of the gate, or beyond it
BASIN_M = 60e3           # the basin ice: more than this upstream of the gate
RISING_FRAMES = 4
MIN_EXIT_FLOES = 5
XMIN_PARTICLES = 5
MOUTH_M = 5e3            # the ice at an inlet's mouth: free ice outside its box within this of the box's ice
EXPORT_HOURS = (24, 48, 72)
FLOE_MIN_KM2 = 10.0      # floe classes across resolutions: 3.6 / 5.3 particles of the coarse / fine scene


def _module(name, file):
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, HERE / file)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def _free(scene):
    return np.asarray(scene.active, bool) & ~np.asarray(scene.fixed, bool)


def _box(x_ref, box):
    x0, x1, y0, y1 = (v * KM for v in box)
    return (x_ref[:, 0] >= x0) & (x_ref[:, 0] <= x1) & (x_ref[:, 1] >= y0) & (x_ref[:, 1] <= y1)


def landfast(scene, snap, mask) -> dict:
    """The fraction of the particles in ``mask`` that moved less than :data:`LANDFAST_M`."""
    d = np.linalg.norm(snap["positions"] - np.asarray(scene.x_ref, np.float64), axis=1)[mask]
    if not d.size:
        raise SystemExit("paper_checks: a region holds no free particle (is this the Nares scene?)")
    return {"particles": int(mask.sum()), "fraction_landfast": float(np.mean(d < LANDFAST_M)),
            "median_displacement_m": float(np.median(d)), "max_displacement_m": float(d.max())}


def upstream_distance(positions, gate) -> np.ndarray:
    """Distance [m] of each centroid upstream of the gate line (negative beyond it)."""
    sm = _module("nares_snapshots", "snapshots.py")
    return -((positions - np.asarray(gate["a"], np.float64)) @ sm.gate_normal(gate["a"], gate["b"]))


def mouth_distance(scene, snap, mask) -> dict:
    """Where in an inlet the ice that moved lay, and how the ice at its mouth moved.

    Per particle of ``mask``, the distance [m] at t = 0 from its centroid to the nearest free particle
    outside ``mask`` (the ice of the basin or of the next arm: small at the mouth, largest at the head
    of the inlet); the medians of the particles that moved at least :data:`LANDFAST_M` and of those
    that did not (None where there are none); the largest (``inlet_depth_m``).  And the median
    displacement [m] of the free ice outside ``mask`` within :data:`MOUTH_M` of it (the ice that
    shears past the mouth)."""
    from scipy.spatial import cKDTree

    x_ref = np.asarray(scene.x_ref, np.float64)
    outside = _free(scene) & ~mask
    dist, _ = cKDTree(x_ref[outside]).query(x_ref[mask])
    disp = np.linalg.norm(snap["positions"] - x_ref, axis=1)
    moved = disp[mask] >= LANDFAST_M
    d_out, _ = cKDTree(x_ref[mask]).query(x_ref[outside])
    at_mouth = disp[outside][d_out < MOUTH_M]

    def med(sel):
        return float(np.median(dist[sel])) if sel.any() else None

    return {"moved_median_distance_to_mouth_m": med(moved), "stayed_median_distance_to_mouth_m": med(~moved),
            "inlet_depth_m": float(dist.max()), "mouth_particles": int(at_mouth.size),
            "mouth_median_displacement_m": float(np.median(at_mouth)) if at_mouth.size else None}


def check_inlets(scene, snap, boxes=None) -> dict:
    """The landfast test of each inlet of ``boxes`` (default :data:`INLETS`)."""
    free = _free(scene)
    per = {}
    for name, box in (INLETS if boxes is None else boxes).items():
        mask = free & _box(scene.x_ref, box)
        per[name] = {**landfast(scene, snap, mask), **mouth_distance(scene, snap, mask)}
    worst = min(v["fraction_landfast"] for v in per.values())
    return {"statement": "landfast ice in the fjords and inlets stays put",
            "holds": bool(worst >= LANDFAST_FRACTION),
            "test": f"in every inlet at least {LANDFAST_FRACTION:.0%} of the free particles moved < {LANDFAST_M:g} m",
            "lowest_fraction": worst, "inlets": per}


def coast_anchoring(scene, mask, lengths=None) -> dict:
    """How the ice of ``mask`` (an inlet) is held, in the reference configuration: its outline [km]
    (the perimeters of its particles less the edges they share with each other) split into the
    edges bonded to coast particles, those bonded to free ice outside ``mask`` (the mouth), and the
    rest (open water: an edge that no particle shares); and the fraction of its particles bonded to
    the coast.  ``lengths``: :func:`seaice_jax.diagnostics.bond_lengths` of the scene, if computed."""
    from seaice_jax import diagnostics

    lengths = diagnostics.bond_lengths(scene) if lengths is None else np.asarray(lengths)
    mask = np.asarray(mask, bool)
    fixed = np.asarray(scene.fixed, bool)
    real = np.asarray(scene.bond_active, bool)
    i, j = np.asarray(scene.bond_i)[real], np.asarray(scene.bond_j)[real]
    L = lengths[real]
    v = np.asarray(scene.vertices, np.float64)
    # padding repeats the last vertex: its edges have zero length, and the last slot's closes the polygon
    perimeter = np.linalg.norm(np.roll(v, -1, axis=1) - v, axis=-1).sum(axis=1)
    one_in = mask[i] ^ mask[j]
    other = np.where(mask[i], j, i)
    to_coast = one_in & fixed[other]
    to_mouth = one_in & ~fixed[other]
    inner = mask[i] & mask[j]
    outline = float(perimeter[mask].sum() - 2.0 * L[inner].sum())
    coast, mouth = float(L[to_coast].sum()), float(L[to_mouth].sum())
    bonded = np.zeros(mask.size, bool)
    bonded[np.where(mask[i], i, j)[to_coast]] = True
    n = int(mask.sum())
    return {"outline_km": outline / KM, "coast_share": coast / outline, "mouth_share": mouth / outline,
            "open_share": (outline - coast - mouth) / outline, "mouth_km": mouth / KM,
            "coast_bonded_particles": float(bonded[mask].sum() / n) if n else None}


def inlet_anchoring(scene, boxes=None, lengths=None) -> dict:
    """:func:`coast_anchoring` of each inlet of ``boxes`` (default :data:`INLETS`)."""
    free = _free(scene)
    return {name: coast_anchoring(scene, free & _box(scene.x_ref, box), lengths)
            for name, box in (INLETS if boxes is None else boxes).items()}


def check_kennedy(scene, snap) -> dict:
    mask = _free(scene) & (np.asarray(scene.x_ref)[:, 1] > KENNEDY_Y_M)
    r = landfast(scene, snap, mask)
    return {"statement": "a stable arch where Kennedy Channel enters the basin",
            "holds": bool(r["fraction_landfast"] >= ARCH_FRACTION),
            "test": f"at least {ARCH_FRACTION:.0%} of the free ice north of y = {KENNEDY_Y_M / KM:g} km "
                    f"moved < {LANDFAST_M:g} m", **r}


def check_crack(scene, snap, gate) -> dict:
    free = _free(scene)
    lab = snap["floe_labels"]
    up = upstream_distance(snap["positions"], gate)
    low = free & (up < CONSTRICTION_M)
    basin = free & (up > BASIN_M)
    basin_floes = np.unique(lab[basin & (lab >= 0)])
    tied = low & np.isin(lab, basin_floes)
    area = np.asarray(scene.area, np.float64)
    return {"statement": "an arch-like crack forms upstream of the southern arch",
            "holds": bool(low.any() and not tied.any()),
            "test": f"no floe reaches from the constriction (< {CONSTRICTION_M / KM:g} km upstream of the gate, or "
                    f"beyond) to the basin (> {BASIN_M / KM:g} km upstream)",
            "constriction_particles": int(low.sum()), "constriction_particles_tied_to_basin": int(tied.sum()),
            "constriction_area_tied_to_basin_km2": float(area[tied].sum() / 1e6),
            "constriction_area_km2": float(area[low].sum() / 1e6)}


def check_exit(scene, snap, table, gate) -> dict:
    sm = _module("nares_snapshots", "snapshots.py")
    out = sm.exported(scene, snap["positions"], gate)
    lab = snap["floe_labels"]
    counts = np.bincount(lab[lab >= 0])
    exit_floes = np.unique(lab[out & (lab >= 0)])
    multi = [int(f) for f in exit_floes if counts[f] > 1]
    t_h = snap["time_s"] / 3600.0
    rows = [r for r in (table or {}).get("frames", []) if r["time_h"] <= t_h + 1e-6][-(RISING_FRAMES + 1):]
    masses = [r["exported_mass_kg"] for r in rows]
    rising = len(masses) == RISING_FRAMES + 1 and all(b > a for a, b in zip(masses, masses[1:]))
    mass = sm.exported_mass(scene, snap["positions"], snap["rho_h"], gate)
    big = int(exit_floes[np.argmax(counts[exit_floes])]) if exit_floes.size else -1
    return {"statement": "the southern arch fails and floes exit",
            "holds": bool(mass > 0 and rising and len(multi) >= MIN_EXIT_FLOES),
            "test": f"exported mass > 0 and rising over the last {RISING_FRAMES} hourly frames, and the exported "
                    f"particles in >= {MIN_EXIT_FLOES} floes of 2+ particles",
            "exported_mass_kg": mass, "exported_particles": int(out.sum()),
            "exported_mass_last_frames_kg": masses, "rising": bool(rising),
            "floes_beyond_gate": int(exit_floes.size), "multi_particle_floes_beyond_gate": len(multi),
            "largest_floe_beyond_gate_particles": int(counts[big]) if big >= 0 else 0,
            "exported_particles_in_largest_floe": int(np.sum(out & (lab == big))) if big >= 0 else 0}


def summary(scene, snap, table) -> dict:
    fig = _module("nares_figures", "figures.py")
    sm = _module("nares_snapshots", "snapshots.py")
    st = sm.floe_stats(scene, snap["bond_intact"])
    fit = fig.floe_area_fit(scene, snap, XMIN_PARTICLES)
    rows = {round(r["time_h"]): r for r in (table or {}).get("frames", [])}
    return {"time_h": snap["time_s"] / 3600.0, "broken_bond_fraction": st["broken_fraction"],
            "broken_bonds": st["broken_bonds"], "floes": st["floes"],
            "single_particle_floes": st["single_particle_floes"],
            "largest_floe_km2": st["largest_floe_area_km2"], "largest_floe_particles": st["largest_floe_particles"],
            "power_law_alpha": fit["alpha"], "power_law_alpha_se": fit["se"], "power_law_n": fit["n_tail"],
            "power_law_xmin_km2": fit["xmin_km2"],
            # the same tail with its threshold at XMIN_PARTICLES - 1/2 cells: the estimate for areas in
            # whole particles (figures.alpha_table; less biased, tests/test_nares_analysis.py)
            "power_law_alpha_discrete": fig.alpha_table(fit["areas_multi"], fit["cell_km2"],
                                                        (XMIN_PARTICLES,))[0]["alpha_discrete"],
            "exported_mass_kg": {f"{h}h": rows[h]["exported_mass_kg"] if h in rows else None for h in EXPORT_HOURS}}


def observations(latest: dict, first_exit_h: float) -> list[dict]:
    """Our numbers beside published ones, and why the comparison is unfair where it is."""
    t = latest["time_h"]
    exported = [v for v in latest["exported_mass_kg"].values() if v is not None]
    km2 = (exported[-1] if exported else 0.0) / 900.0 / 1e6
    per_day = km2 / max(t - first_exit_h, 1.0) * 24.0
    return [
        {"quantity": "area flux out of Kane Basin",
         "ours": f"{km2:,.0f} km^2 of 1 m ice through the gate by {t:.0f} h: {per_day:,.0f} km^2/day from the first "
                 f"exit at {first_exit_h:.0f} h",
         "observed": "33e3 km^2/yr mean 1996-2002 (Kwok 2005; 90 km^2/day), 87e3 km^2 in 2007 without arches "
                     "(Kwok et al. 2010; 240 km^2/day), at other gates (Robeson Channel, Lincoln Sea)",
         "fair": "no: a synthetic storm (22 m/s held from 24 h, ocean at rest) against annual means over calm and "
                 "arched periods, uniform 1 m ice against 1-4 m, and another gate"},
        {"quantity": "floe area power-law exponent",
         "ours": f"alpha = {latest['power_law_alpha']:.2f} +- {latest['power_law_alpha_se']:.2f} at {t:.0f} h (floes of "
                 f"{XMIN_PARTICLES}+ particles, >= {latest['power_law_xmin_km2']:.1f} km^2; "
                 f"{latest['power_law_alpha_discrete']:.2f} with the threshold at {XMIN_PARTICLES - 0.5:g} "
                 f"particles, the estimate for areas in whole particles)",
         "observed": "area slopes 1.65-2.03 for floes of 50 m^2-5 km^2 (Denton & Timmermans 2022); power laws "
                     "over 2-30 km in MODIS images (Stern et al. 2018)",
         "fair": "partly: our floes are whole particles of 2.76 km^2, so the fit covers 14-10,000 km^2, above the "
                 "observed range; the observations are of summer pack, not of an arch breaking up"},
    ]


def check_snapshot(scene, snap, table, gate) -> dict:
    return {"time_h": snap["time_s"] / 3600.0,
            "statements": [check_inlets(scene, snap), check_kennedy(scene, snap), check_crack(scene, snap, gate),
                           check_exit(scene, snap, table, gate)]}


def cohesion_comparison(runs: list[dict], tables: list) -> dict:
    """Lower cohesion: more single-particle floes and more export, compared at the latest snapshot
    time every range has (the runs may stand at different hours)."""
    s = {"statement": "lower cohesion gives more small floes and more export"}
    if len(runs) < 2:
        return {**s, "holds": None, "evaluated": False,
                "why": f"{len(runs)} cohesion range run; the paper's Fig 7 needs (32, 48), (40, 56) and (48, 64) kPa"}
    order = sorted(range(len(runs)), key=lambda k: runs[k]["c_min_kPa"])
    shared = set.intersection(*[{round(a["time_h"], 3) for a in runs[k]["at"]} for k in order])
    if not shared:
        return {**s, "holds": None, "evaluated": False, "why": "the ranges share no snapshot time"}
    t = max(shared)
    small, exp = [], []
    for k in order:
        small.append(next(a for a in runs[k]["at"] if round(a["time_h"], 3) == t)["single_particle_floes"])
        rows = [r for r in (tables[k] or {}).get("frames", []) if abs(r["time_h"] - t) < 1e-6]
        exp.append(rows[0]["exported_mass_kg"] if rows else None)
    holds_small = all(x > y for x, y in zip(small, small[1:]))
    holds_exp = None if None in exp else all(x > y for x, y in zip(exp, exp[1:]))
    holds = None if holds_exp is None else bool(holds_small and holds_exp)  # None: an export frame is missing
    return {**s, "holds": holds, "evaluated": True, "time_h": t,
            "c_kPa": [[runs[k]["c_min_kPa"], runs[k]["c_max_kPa"]] for k in order],
            "single_particle_floes": small, "more_small_floes": holds_small,
            "exported_mass_kg": exp, "more_export": holds_exp,
            "note": "compared at the latest snapshot time all ranges have" + (
                "" if t >= 72.0 - 1e-6 else f" ({t:g} h; the paper compares at 72 h)")}


def _rel(d) -> str:
    p = Path(d).resolve()
    return str(p.relative_to(ROOT)) if p.is_relative_to(ROOT) else str(d)


def _gate(table, sm) -> dict:
    """The export gate a frame table was made with (``snapshots.GATE`` where it names none)."""
    g = (table or {}).get("gate")
    return {"a": tuple(g["a_m"]), "b": tuple(g["b_m"]), "y_max": g["y_max_m"]} if g else sm.GATE


def evaluate(snapshot_dirs) -> dict:
    fig = _module("nares_figures", "figures.py")
    sm = _module("nares_snapshots", "snapshots.py")
    runs, tables, anchoring = [], [], None
    for d in snapshot_dirs:
        scene, snaps, table = fig.load(d)
        if anchoring is None:  # the ranges share the 72 h run's scene
            anchoring = {"scene": _rel(Path(d) / "nares_scene.npz"), "inlets": inlet_anchoring(scene)}
        tables.append(table)
        gate = _gate(table, sm)
        latest = summary(scene, snaps[-1], table)
        exits = [r["time_h"] for r in (table or {}).get("frames", []) if r["exported_mass_kg"] > 0]
        runs.append({"snapshots": _rel(d), "c_min_kPa": snaps[-1]["c_min"] / 1e3, "c_max_kPa": snaps[-1]["c_max"] / 1e3,
                     "particles": int(_free(scene).sum()), "fixed_particles": int(np.asarray(scene.fixed).sum()),
                     "latest": latest, "run_complete": bool(latest["time_h"] >= 72.0 - 1e-6),
                     "at": [summary(scene, s, table) for s in snaps],
                     "checks": [check_snapshot(scene, s, table, gate) for s in snaps],
                     "observations": observations(latest, min(exits) if exits else latest["time_h"])})
    return {"made_by": "python experiments/nares/paper_checks.py --write-results",
            "date": time.strftime("%Y-%m-%d"),
            "thresholds": {"landfast_m": LANDFAST_M, "landfast_fraction": LANDFAST_FRACTION,
                           "arch_fraction": ARCH_FRACTION, "kennedy_y_m": KENNEDY_Y_M,
                           "constriction_m": CONSTRICTION_M, "basin_m": BASIN_M, "rising_frames": RISING_FRAMES,
                           "min_exit_floes": MIN_EXIT_FLOES, "mouth_m": MOUTH_M, "inlets_km": INLETS},
            "runs": runs,
            "inlet_anchoring": anchoring,
            "cohesion": cohesion_comparison(runs, tables),
            "resolution_check": resolution_check()}


#: the paper's 12,753-particle check: what it costs, measured on 2026-12-23 (this 2-core CPU); started
#: on 2026-12-24 (resolution.toml), its progress is added by resolution_check from the committed table
RESOLUTION_CHECK = {
    "particles": 12753, "run": False,
    "scene": "seaice-jax init --scene nares --particles 13460: 12,741 ice + 712 boundary particles, 38,777 bonds",
    "measured": {"dt_s": 0.293, "dt_estimate_s": 0.4231, "intact_steps_per_s": 102.6,
                 "reference_9280_cells": {"dt_s": 0.347, "intact_steps_per_s": 137.5}},
    "config": "experiments/nares/resolution.toml",
    "cost": "per simulated hour it costs 1.59x the 8,691-particle run (1.34x per step, a 1.18x smaller dt, "
            "measured intact over 0.25 h), about 11-16 h of this CPU alone for 72 h (the 8,691-particle run: 7-10 h "
            "alone, 15.6 h as run); started on 2026-12-24 on one core beside the ensemble on the other"}


RESOLUTION_DIR = HERE / "snapshots_res12753"  # the frame table (and snapshots) of resolution.toml


def resolution_check(res_dir=RESOLUTION_DIR, ref_dir=HERE / "snapshots", ref_summary=HERE / "nares_run_summary.json") -> dict:
    """:data:`RESOLUTION_CHECK`, and where the run of ``resolution.toml`` has a committed frame
    table, its progress against the 8,691-particle run of the same cohesion range (40-56 kPa) at
    every third hour both have: broken bond fraction and floes (the reference's per-hour summary,
    ``nares_run_summary.json``, which has every hour), and from 22 h on, where the reference's frame
    table starts, its single particles, largest floe and exported mass; the first hour with a
    broken bond in each; at the snapshot hours both have, the comparisons of
    :func:`compare_snapshots`; and the paper's statements (:func:`check_snapshot`) at each of the
    finer run's snapshots (``checks_12753``)."""
    out = dict(RESOLUTION_CHECK)
    path = Path(res_dir) / "nares_frames.json"
    if not path.is_file():
        return out
    res = {round(r["time_h"], 3): r for r in json.loads(path.read_text())["frames"]}
    summ = {round(r["time_h"], 3): r for r in json.loads(Path(ref_summary).read_text())["frames"]}
    table = {round(r["time_h"], 3): r for r in json.loads((Path(ref_dir) / "nares_frames.json").read_text())["frames"]}
    n_bonds = next(r["broken_bonds"] / r["broken_fraction"] for r in table.values() if r["broken_bonds"] > 0)
    to_h = max(res)

    def first_break(t):
        hours = [h for h, r in sorted(t.items()) if r["broken_bonds"] > 0 and h <= to_h]
        return hours[0] if hours else None

    def ref_at(h):
        r = {"broken_fraction": summ[h]["broken_bonds"] / n_bonds, "floes": summ[h]["floes"]}
        if h in table:
            r.update({k: table[h][k] for k in ("single_particle_floes", "largest_floe_area_km2", "exported_mass_kg")})
        return r

    keys = ("broken_fraction", "floes", "single_particle_floes", "largest_floe_area_km2", "exported_mass_kg")
    out.update(compare_snapshots(res_dir, ref_dir, checks=True))
    out.update({"run": "in progress" if to_h < 72.0 - 1e-6 else True, "to_h": to_h,
                "table": _rel(path), "reference": [_rel(ref_summary), _rel(Path(ref_dir) / "nares_frames.json")],
                "first_break_h": {"12753": first_break(res), "8691": first_break(summ)},
                "at": [{"time_h": h, "12753": {k: res[h][k] for k in keys}, "8691": ref_at(h)}
                       for h in sorted(res) if h in summ and h > 0 and float(h).is_integer() and h % 3 == 0]})
    return out


def compare_snapshots(res_dir, ref_dir, inlets=None, checks=False) -> dict:
    """The two resolutions at every snapshot hour both folders hold: the total crack length
    (``seaice_jax.diagnostics.crack_length``: the broken bonds' shared edges) with each scene's total
    bond length, the floes split at a fixed area (:func:`floe_classes`), the power-law exponent of
    both above the same area (the coarse scene's lower end), and the share of each inlet's ice that
    stayed put (:func:`check_inlets` over ``inlets``, default :data:`INLETS`) with how each inlet is
    tied to the coast (:func:`inlet_anchoring`); and the finer run's
    :func:`summary` at each of its snapshots (as for each cohesion range), and with ``checks`` the
    paper's statements there (:func:`check_snapshot`, ``checks_12753``; Nares scenes only).  The broken bond fraction of the same cracks scales with
    the particle size (about 1.2x lower on the finer scene), and so does the floe count (the same
    crushed ice in smaller pieces); the crack length and the floes above a fixed area do not, so they
    are the fair comparison.  ``{}`` where ``res_dir`` holds no snapshot."""
    from seaice_jax import diagnostics

    fig = _module("nares_figures", "figures.py")
    if not all((Path(res_dir) / f).is_file() for f in ("nares_scene.npz", "nares_frames.json")) or \
            not list(Path(res_dir).glob("nares_*h.npz")):
        return {}
    (sa, snaps_a, _), (sb, snaps_b, _) = fig.load(res_dir), fig.load(ref_dir)
    la, lb = diagnostics.bond_lengths(sa), diagnostics.bond_lengths(sb)
    at_b = {round(x["time_s"] / 3600.0, 3): x for x in snaps_b}
    pairs = [(round(x["time_s"] / 3600.0, 3), x, at_b[round(x["time_s"] / 3600.0, 3)])
             for x in snaps_a if round(x["time_s"] / 3600.0, 3) in at_b]

    def same_cut(h, a, b):
        """Both scenes' exponent above the coarse scene's lower end (:data:`XMIN_PARTICLES` of its
        particles), so that the tails start at the same area."""
        fb = fig.floe_area_fit(sb, b, XMIN_PARTICLES)
        fa = fig.floe_area_fit(sa, a, XMIN_PARTICLES)
        row = {"time_h": h, "xmin_km2": fb["xmin_km2"]}
        for key, f in (("12753", fa), ("8691", fb)):
            alpha, se, n = fig.pareto_mle(f["areas_multi"], fb["xmin_km2"])
            row[key] = {"alpha": alpha, "se": se, "n": n}
        return row

    def landfast_shares(scene, snap):
        return {k: v["fraction_landfast"] for k, v in check_inlets(scene, snap, inlets)["inlets"].items()}

    table = json.loads((Path(res_dir) / "nares_frames.json").read_text())
    return {"total_bond_length_km": {"12753": float(la.sum() / KM), "8691": float(lb.sum() / KM)},
            "crack_length_km": [{"time_h": h, "12753": diagnostics.crack_length(sa, a["bond_intact"], la) / KM,
                                 "8691": diagnostics.crack_length(sb, b["bond_intact"], lb) / KM} for h, a, b in pairs],
            "floe_classes": [{"time_h": h, "12753": floe_classes(sa, a["bond_intact"]),
                              "8691": floe_classes(sb, b["bond_intact"])} for h, a, b in pairs],
            "power_law_same_cut": [same_cut(h, a, b) for h, a, b in pairs],
            "inlets_fraction_landfast": [{"time_h": h, "12753": landfast_shares(sa, a),
                                          "8691": landfast_shares(sb, b)}
                                         for h, a, b in pairs],
            "inlet_anchoring": {"12753": inlet_anchoring(sa, inlets, la), "8691": inlet_anchoring(sb, inlets, lb)},
            "snapshots_12753": [summary(sa, x, table) for x in snaps_a],
            **({"checks_12753": [check_snapshot(sa, x, table, _gate(table, _module("nares_snapshots", "snapshots.py")))
                                 for x in snaps_a]} if checks else {})}


def floe_classes(scene, bond_intact, min_km2: float = FLOE_MIN_KM2) -> dict:
    """The floes of one frame split at ``min_km2`` [km^2] of area: how many are that large or larger,
    and how many are smaller with their total area, single particles apart.  A count of all floes
    depends on the particle size (a crushed band of ice is more pieces on a finer scene); the count
    of floes above a fixed area, and the area of the small ones, need not."""
    from seaice_jax.diagnostics import floe_areas, floe_labels

    b = np.asarray(bond_intact, bool)
    n, labels = floe_labels(scene, b, include_fixed=False)
    counts = np.bincount(labels[labels >= 0], minlength=n)
    areas = np.asarray(floe_areas(scene, b, include_fixed=False)) / KM**2
    small, single = areas < min_km2, counts == 1
    return {"min_km2": min_km2, "floes": int(n), "floes_at_least_min": int(np.sum(~small)),
            "area_at_least_min_km2": float(areas[~small].sum()),
            "smaller_floes": int(np.sum(small)), "smaller_floes_area_km2": float(areas[small].sum()),
            "single_particle_floes": int(np.sum(single)), "single_particle_area_km2": float(areas[single].sum())}


def draw(scene, snap, checks, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    free = _free(scene)
    x0 = np.asarray(scene.x_ref, np.float64)
    d = np.linalg.norm(snap["positions"] - x0, axis=1)
    fig, ax = plt.subplots(figsize=(8.2, 8.8), constrained_layout=True)
    ax.scatter(x0[~free, 0] / KM, x0[~free, 1] / KM, s=2, c="0.55", lw=0)
    m = ax.scatter(x0[free, 0] / KM, x0[free, 1] / KM, s=3, lw=0, c=np.log10(np.maximum(d[free], 1.0)),
                   cmap="viridis", vmin=0, vmax=5)
    fig.colorbar(m, ax=ax, shrink=0.8, label="displacement since t = 0 [log10 m], drawn at the start position")
    st = {s["statement"]: s for s in checks["statements"]}
    inl = st["landfast ice in the fjords and inlets stays put"]["inlets"]
    for name, (a, b, c, e) in INLETS.items():
        ax.add_patch(Rectangle((a, c), b - a, e - c, fill=False, ec="r", lw=1.2))
        ax.text(a, e + 1.5, f"{inl[name]['fraction_landfast']:.0%}", color="r", fontsize=8)
    ax.axhline(KENNEDY_Y_M / KM, color="orange", ls="--", lw=1)
    ax.text(5, KENNEDY_Y_M / KM + 3, "Kennedy Channel above", color="orange", fontsize=8)
    lines = [f"{'holds' if s['holds'] else 'does not hold'}: {s['statement']}" for s in checks["statements"]]
    ax.set_title(f"Nares, t = {checks['time_h']:.0f} h, c = {snap['c_min'] / 1e3:g}-{snap['c_max'] / 1e3:g} kPa: "
                 "the paper's statements (red: share of each inlet's ice that moved < "
                 f"{LANDFAST_M:g} m)\n" + "\n".join(lines), fontsize=8.5, loc="left")
    ax.set_aspect("equal")
    ax.set_xlabel("x [km]")
    ax.set_ylabel("y [km]")
    fig.savefig(path, dpi=100)
    plt.close(fig)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--snapshots", nargs="+", default=[str(HERE / "snapshots")],
                    help="one snapshots folder per cohesion range (default: experiments/nares/snapshots)")
    ap.add_argument("--write-results", action="store_true",
                    help="write experiments/nares/results.json and figures/nares_checks.png (the committed files)")
    ap.add_argument("--out", default=None, help="the JSON to write (default out/nares/results.json)")
    return ap


def output_paths(args) -> list[Path]:
    if args.write_results:
        return [RESULTS, FIGURE]
    js = Path(args.out) if args.out else DEFAULT_OUT / "results.json"
    return [js, js.with_name("nares_checks.png")]


def main(argv=None):
    args = build_parser().parse_args(argv)
    js, png = output_paths(args)
    res = evaluate(args.snapshots)
    for run in res["runs"]:
        print(f"c = {run['c_min_kPa']:g}-{run['c_max_kPa']:g} kPa, {run['particles']} particles, latest snapshot "
              f"{run['latest']['time_h']:.0f} h{'' if run['run_complete'] else ' (the run is not complete)'}")
        for chk in run["checks"]:
            for s in chk["statements"]:
                print(f"  {chk['time_h']:4.0f} h  {'holds        ' if s['holds'] else 'does not hold'}  {s['statement']}")
    c = res["cohesion"]
    verdict = "not evaluated" if not c["evaluated"] else ("holds" if c["holds"] else "does not hold")
    print(f"  {verdict}  {c['statement']}" + (f" ({c['why']})" if not c["evaluated"] else ""))
    js.parent.mkdir(parents=True, exist_ok=True)
    js.write_text(json.dumps(res, indent=1, default=float) + "\n")
    scene, snaps, _ = _module("nares_figures", "figures.py").load(args.snapshots[0])
    png.parent.mkdir(parents=True, exist_ok=True)
    draw(scene, snaps[-1], res["runs"][0]["checks"][-1], png)
    print(f"wrote {js} and {png}")


if __name__ == "__main__":
    main()
