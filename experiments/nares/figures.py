"""The Nares run's figures after the paper's Figs 6 and 7, from the compact snapshots only
(``snapshots.py``; no netCDF output needed, so they regenerate from the committed files):

    python experiments/nares/figures.py                                  # into out/nares/figures
    python experiments/nares/figures.py --out experiments/nares/figures  # the committed PNGs

* ``nares_fig6_damage.png``: beam damage (broken bonds per particle) at every snapshot time;
* ``nares_fig7a_floes.png``: the floes at the latest snapshot (one colour each; single-particle
  floes, the crushed ice, grey);
* ``nares_fig7d_floe_areas.png``: the floe area distribution at the latest snapshot (log axes;
  single particles counted apart) and the maximum-likelihood power-law exponent above ``xmin``
  (:func:`pareto_mle`);
* ``nares_fig7e_export.png``: the cumulative ice mass exported through the gate against time
  (``nares_frames.json``), normalised by its value at the latest frame;
* with ``--compare DIR ...`` (other cohesion ranges): ``nares_fig7abc_floes.png``,
  ``nares_fig7d_ranges.png``, ``nares_fig7e_ranges.png``;
* with ``--resolution DIR`` (the 12,753-particle run): ``nares_resolution.png``, crack length, export
  and floe areas of both resolutions (:func:`fig_resolution`).

Floes are the connected components of the intact bonds among the free particles (the run's
``floe_id``: fixed coast particles left out, so ice still bonded to the coast counts as floes).
The land is the shipped GSHHG mask (``seaice_jax/data/nares/kane_basin_land.png``).
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
DEFAULT_SNAPSHOTS = HERE / "snapshots"
DEFAULT_OUT = ROOT / "out" / "nares" / "figures"  # git-ignored (/out/)
FIGURES = ("nares_fig6_damage.png", "nares_fig7a_floes.png", "nares_fig7d_floe_areas.png",
           "nares_fig7e_export.png")
LAND, WATER, FIXED, SINGLE, BIGGEST = "#c8b48c", "#d6e6f4", "0.45", "0.72", "#ffffff"


def _snapshots_module():
    name = "nares_snapshots"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, HERE / "snapshots.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


# ------------------------------------------------------------------------------ power-law fit
def pareto_mle(values, xmin: float) -> tuple[float, float, int]:
    """Maximum-likelihood exponent of a continuous power law ``p(x) ~ x^-alpha`` for ``x >= xmin``
    (Clauset, Shalizi and Newman 2009, eq. 3.1): ``alpha = 1 + n / sum ln(x_i / xmin)`` over the
    ``n`` values ``>= xmin``, with standard error ``(alpha - 1) / sqrt(n)`` (eq. 3.2).

    Returns ``(alpha, standard error, n)``; ``(nan, nan, n)`` when fewer than 2 values are in the
    tail (or all of them equal ``xmin``)."""
    x = np.asarray(values, np.float64)
    if not xmin > 0:
        raise ValueError(f"pareto_mle: xmin = {xmin!r} must be positive")
    tail = x[x >= xmin]
    n = int(tail.size)
    s = float(np.sum(np.log(tail / xmin)))
    if n < 2 or not s > 0:
        return float("nan"), float("nan"), n
    alpha = 1.0 + n / s
    return alpha, (alpha - 1.0) / np.sqrt(n), n


# ----------------------------------------------------------------------------------- loading
def load(snap_dir):
    """``(scene, snapshots sorted by time, frames table)`` from a snapshots folder."""
    sm = _snapshots_module()
    d = Path(snap_dir)
    if not (d / sm.SCENE_NPZ).is_file():
        raise SystemExit(f"figures: no {sm.SCENE_NPZ} in {d} (make it with snapshots.py)")
    scene = sm.read_scene_npz(d / sm.SCENE_NPZ)
    snaps = []
    for p in sorted(d.glob("nares_*h.npz")):
        s = sm.read_snapshot(p)
        if s["fingerprint"] != scene.fingerprint:
            raise SystemExit(f"figures: {p} was made from another scene than {d / sm.SCENE_NPZ}")
        s["path"] = p
        snaps.append(s)
    if not snaps:
        raise SystemExit(f"figures: no snapshots (nares_XXh.npz) in {d}")
    snaps.sort(key=lambda s: s["time_s"])
    table = json.loads((d / sm.FRAMES_JSON).read_text()) if (d / sm.FRAMES_JSON).is_file() else None
    return scene, snaps, table


def hours(t_s: float) -> str:
    h = t_s / 3600.0
    return f"{h:.0f} h" if abs(h - round(h)) < 1e-6 else f"{h:.2f} h"


def cohesion(snap) -> str:
    return f"c = {snap['c_min'] / 1e3:g}-{snap['c_max'] / 1e3:g} kPa"


# ----------------------------------------------------------------------------------- drawing
def _land(ax):
    from seaice_jax.scene.coast import load_nares

    d = load_nares()
    land = d["land"]
    s = float(d["meta"]["grid"].get("pixel_size_m", 250.0)) / 1e3
    h, w = land.shape
    rgba = np.zeros((h, w, 4))
    rgba[land] = (*_rgb(LAND), 1.0)
    ax.set_facecolor(WATER)
    ax.imshow(rgba, extent=(0, w * s, 0, h * s), origin="upper", interpolation="nearest", zorder=0)


def _rgb(c):
    from matplotlib.colors import to_rgb

    return to_rgb(c)


def _polys(scene, snap):
    from seaice_jax.plots import world_polygons

    act = np.flatnonzero(scene.active)
    return act, [p / 1e3 for p in world_polygons(scene, snap["positions"], snap["theta"])]


def _gate(ax, label=True):
    g = _snapshots_module().GATE
    a, b = np.asarray(g["a"]) / 1e3, np.asarray(g["b"]) / 1e3
    ax.plot([a[0], b[0]], [a[1], b[1]], color="tab:red", lw=1.6, ls="--", zorder=5,
            label="export gate" if label else None)


def _frame_axes(ax, scene, snaps):
    """Limits that hold the scene and every snapshot's particles; the strip south of the land mask
    (y < 0, where the ice leaves through Smith Sound) hatched."""
    x = np.concatenate([scene.x_ref[scene.active]] + [s["positions"][scene.active] for s in snaps]) / 1e3
    pad = 6.0
    lo, hi = x.min(axis=0) - pad, x.max(axis=0) + pad
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    if lo[1] < 0:
        ax.axhspan(lo[1], 0.0, facecolor="none", edgecolor="0.6", hatch="///", lw=0.0, zorder=1)
        ax.text(hi[0] - 2.0, 0.5 * lo[1], "beyond the land mask", ha="right", va="center", fontsize=7,
                color="0.3", zorder=6)
    ax.set_aspect("equal")
    ax.set_xlabel("x [km]")
    ax.set_ylabel("y [km]")


def fig6_damage(scene, snaps, path):
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection
    from matplotlib.colors import BoundaryNorm
    from seaice_jax.diagnostics import damage

    real = int(np.sum(scene.bond_active))
    dmg = [damage(scene, s["bond_intact"]) for s in snaps]
    top = max(1, max(int(d[scene.active & ~scene.fixed].max()) for d in dmg))
    cmap = plt.get_cmap("magma_r", top + 1)
    norm = BoundaryNorm(np.arange(-0.5, top + 1.0), cmap.N)
    n = len(snaps)
    fig, axes = plt.subplots(1, n, figsize=(4.9 * n + 1.0, 6.4), squeeze=False, layout="constrained")
    for ax, s, d in zip(axes[0], snaps, dmg):
        _land(ax)
        act, polys = _polys(scene, s)
        fixed = scene.fixed[act]
        ax.add_collection(PolyCollection([p for p, f in zip(polys, fixed) if f], facecolors=FIXED,
                                         edgecolors="none", zorder=2))
        pc = PolyCollection([p for p, f in zip(polys, fixed) if not f], edgecolors="none", cmap=cmap,
                            norm=norm, zorder=3)
        pc.set_array(d[act][~fixed])
        ax.add_collection(pc)
        _gate(ax)
        _frame_axes(ax, scene, snaps)
        broken = int(np.sum(scene.bond_active & ~s["bond_intact"]))
        ax.set_title(f"t = {hours(s['time_s'])}: {broken:,} of {real:,} bonds broken ({100 * broken / real:.1f} %)",
                     fontsize=10)
    axes[0][0].legend(loc="upper left", fontsize=8, framealpha=0.9)
    cb = fig.colorbar(pc, ax=axes[0].tolist(), shrink=0.8, ticks=np.arange(top + 1))
    cb.set_label("beam damage (broken bonds of the particle)")
    fig.suptitle(f"Nares Strait (Kane Basin), {cohesion(snaps[0])}: beam damage "
                 f"(coast particles grey, land tan)")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def floe_colours(labels, areas, seed: int = 3):
    """An RGBA colour per floe label: the largest floe white, the others from ``tab20``
    (shuffled so that neighbouring labels differ), single-particle floes grey."""
    import matplotlib.pyplot as plt

    n = len(areas)
    counts = np.bincount(labels[labels >= 0], minlength=n)
    pal = plt.get_cmap("tab20").colors
    pal = [c for k, c in enumerate(pal) if k not in (14, 15)]  # no greys
    rng = np.random.default_rng(seed)
    col = np.array([(*pal[k % len(pal)], 1.0) for k in rng.permutation(max(n, 1))[:n]])
    col[counts == 1] = (*_rgb(SINGLE), 1.0)
    if n:
        col[int(np.argmax(areas))] = (*_rgb(BIGGEST), 1.0)
    return col


def _floe_map(ax, scene, snap, title_prefix=""):
    """One snapshot's floes on ``ax`` (one colour each; single particles grey; the largest white)."""
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection
    from matplotlib.patches import Patch
    from seaice_jax.diagnostics import floe_areas

    lab = snap["floe_labels"]
    areas = floe_areas(scene, snap["bond_intact"], include_fixed=False)
    counts = np.bincount(lab[lab >= 0], minlength=len(areas))
    col = floe_colours(lab, areas)
    _land(ax)
    act, polys = _polys(scene, snap)
    fixed = scene.fixed[act]
    ax.add_collection(PolyCollection([p for p, f in zip(polys, fixed) if f], facecolors=FIXED,
                                     edgecolors="none", zorder=2))
    ice = act[~fixed]
    ax.add_collection(PolyCollection([p for p, f in zip(polys, fixed) if not f], facecolors=col[lab[ice]],
                                     edgecolors="k", linewidths=0.05, zorder=3))
    _gate(ax)
    big = int(np.argmax(areas))
    handles = [Patch(facecolor=BIGGEST, edgecolor="0.3", lw=0.6, label=f"largest floe ({areas[big] / 1e6:,.0f} km$^2$, {counts[big]:,} particles)"),
               Patch(color=SINGLE, label=f"single particles (crushed ice): {int(np.sum(counts == 1))}"),
               Patch(color=FIXED, label="coast (fixed) particles"),
               plt.Line2D([], [], color="tab:red", ls="--", label="export gate")]
    ax.legend(handles=handles, loc="upper left", fontsize=8, framealpha=0.9)
    ax.set_title(f"{title_prefix}{cohesion(snap)}, t = {hours(snap['time_s'])}:\n"
                 f"{len(areas)} floes ({int(np.sum(counts > 1))} of several particles, one colour each)",
                 fontsize=10)


def fig7a_floes(scene, snap, path):
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.4, 7.6), layout="constrained")
    _floe_map(ax, scene, snap, "Nares Strait (Kane Basin), ")
    _frame_axes(ax, scene, [snap])
    fig.savefig(path, dpi=110)
    plt.close(fig)


def floe_area_fit(scene, snap, xmin_particles: float):
    """Floe areas [km^2] of a snapshot, the single-particle ones apart, and the fit above ``xmin``."""
    from seaice_jax.diagnostics import floe_areas

    lab = snap["floe_labels"]
    areas = floe_areas(scene, snap["bond_intact"], include_fixed=False) / 1e6
    counts = np.bincount(lab[lab >= 0], minlength=len(areas))
    cell = float(np.median(scene.area[scene.active & ~scene.fixed])) / 1e6
    # the threshold: xmin particles' worth of area, less 1 % (the cells' areas differ by < 1 %)
    xmin = 0.99 * xmin_particles * cell
    multi = areas[counts > 1]
    alpha, se, n = pareto_mle(multi, xmin)
    return {"areas_multi": multi, "areas_single": areas[counts == 1], "cell_km2": cell, "xmin_km2": xmin,
            "xmin_particles": xmin_particles, "alpha": alpha, "se": se, "n_tail": n}


def alpha_table(areas_multi, cell_km2: float, xmin_particles=(2, 3, 5, 10)) -> list[dict]:
    """How the exponent depends on the lower end of the fit, for floes of whole particles.

    Per ``k`` in ``xmin_particles`` (floes of ``k`` particles or more, threshold ``0.99 k`` cells as in
    :func:`floe_area_fit`): the continuous MLE (``alpha``, ``se``, ``n``); the same tail with the
    threshold at ``k - 1/2`` cells (``alpha_discrete``: Clauset, Shalizi and Newman 2009, eq. 3.7, the
    approximation for data in whole units, which the areas are); and the continuous MLE without the
    largest floe (``alpha_no_largest``, ``se_no_largest``).  Areas in km^2."""
    x = np.sort(np.asarray(areas_multi, np.float64))
    rows = []
    for k in xmin_particles:
        xmin = 0.99 * k * cell_km2
        a, se, n = pareto_mle(x, xmin)
        tail = x[x >= xmin]
        a_d = pareto_mle(tail, (k - 0.5) * cell_km2)[0] if k > 0.5 and tail.size else float("nan")
        a_nl, se_nl, _ = pareto_mle(x[:-1], xmin) if x.size > 1 else (float("nan"), float("nan"), 0)
        rows.append({"xmin_particles": k, "xmin_km2": xmin, "n": n, "alpha": a, "se": se,
                     "alpha_discrete": a_d, "alpha_no_largest": a_nl, "se_no_largest": se_nl})
    return rows


def alpha_table_markdown(rows) -> str:
    """:func:`alpha_table` as the Markdown table of the README."""
    out = ["| A_min (particles) | n | alpha | alpha with A_min - 1/2 particle (discrete correction) | "
           "alpha without the largest floe |", "|---:|---:|---:|---:|---:|"]
    for r in rows:
        out.append(f"| {r['xmin_particles']:g} | {r['n']} | {r['alpha']:.2f} +- {r['se']:.2f} | "
                   f"{r['alpha_discrete']:.2f} | {r['alpha_no_largest']:.2f} +- {r['se_no_largest']:.2f} |")
    return "\n".join(out)


def fig7d_floe_areas(scene, snap, path, xmin_particles: float = 5):
    import matplotlib.pyplot as plt

    f = floe_area_fit(scene, snap, xmin_particles)
    multi, single, xmin = f["areas_multi"], f["areas_single"], f["xmin_km2"]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11.0, 4.6), layout="constrained")
    top = max(multi.max() if multi.size else 1.0, single.max() if single.size else 1.0)
    edges = np.geomspace(0.5 * f["cell_km2"], 1.6 * top, 24)
    h_multi, _ = np.histogram(multi, edges)
    h_single, _ = np.histogram(single, edges)
    a1.bar(edges[:-1], h_single, width=np.diff(edges), align="edge", color=SINGLE, edgecolor="k", lw=0.4,
           label=f"single particles: {single.size}")
    a1.bar(edges[:-1], h_multi, width=np.diff(edges), align="edge", bottom=h_single, color="tab:blue",
           edgecolor="k", lw=0.4, label=f"floes of 2 or more particles: {multi.size}")
    a1.set_xscale("log")
    a1.set_yscale("log")
    a1.set_ylim(0.7, 1.6 * max(1, (h_single + h_multi).max()))
    if multi.size:
        a1.annotate(f"largest: {multi.max():,.0f} km$^2$", xy=(multi.max(), 1.0), xytext=(multi.max(), 4.0),
                    ha="center", fontsize=8, arrowprops={"arrowstyle": "->", "color": "0.3"})
    a1.set_xlabel("floe area [km$^2$]")
    a1.set_ylabel("number of floes per bin (log-spaced bins)")
    a1.legend(fontsize=8)
    a1.set_title("floe areas (histogram)", fontsize=10)
    # complementary cumulative counts of the multi-particle floes, and the fitted power law
    xs = np.sort(multi)[::-1]
    a2.step(xs, np.arange(1, xs.size + 1), where="post", color="tab:blue",
            label=f"floes of 2 or more particles ({multi.size})")
    if np.isfinite(f["alpha"]):
        grid = np.geomspace(xmin, xs.max(), 50)
        a2.plot(grid, f["n_tail"] * (grid / xmin) ** (1.0 - f["alpha"]), color="tab:red", lw=1.5,
                label=(f"power law, $\\alpha$ = {f['alpha']:.2f} $\\pm$ {f['se']:.2f}\n"
                       f"(MLE, {f['n_tail']} floes $\\geq$ x$_{{min}}$)"))
    a2.axvline(xmin, color="0.4", ls=":", lw=1.0,
               label=f"x$_{{min}}$ = {xmin:.1f} km$^2$ ({f['xmin_particles']:g} particles)")
    a2.set_xscale("log")
    a2.set_yscale("log")
    a2.set_ylim(0.6, 1.5 * max(1, xs.size))
    a2.set_xlabel("floe area A [km$^2$]")
    a2.set_ylabel("number of floes of area $\\geq$ A")
    a2.legend(fontsize=8, loc="lower left")
    a2.set_title("cumulative count; p(A) ~ A$^{-\\alpha}$ above x$_{min}$", fontsize=10)
    fig.suptitle(f"Nares Strait (Kane Basin), {cohesion(snap)}, t = {hours(snap['time_s'])}: floe area "
                 f"distribution ({multi.size + single.size} floes; one particle = {f['cell_km2']:.2f} km$^2$)",
                 fontsize=11)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return f


def fig7e_export(table, snaps, path, run_hours: float = 72.0):
    import matplotlib.pyplot as plt

    rows = table["frames"]
    t = np.array([r["time_h"] for r in rows])
    m = np.array([r["exported_mass_kg"] for r in rows])
    ref = m[-1] if m[-1] > 0 else 1.0
    coh = table.get("cohesion_kPa", [np.nan, np.nan])
    fig, ax = plt.subplots(figsize=(7.6, 4.6), layout="constrained")
    ax.plot([0.0, t[0]], [0.0, m[0] / ref], color="tab:blue", ls=":", lw=1.2,
            label=f"0-{t[0]:g} h: frames not kept (0 at t = 0 by definition)")
    ax.plot(t, m / ref, "o-", color="tab:blue", ms=3.5, lw=1.5, label="cumulative export (hourly frames)")
    for s in snaps:
        ax.axvline(s["time_s"] / 3600.0, color="0.6", lw=0.8, ls="--")
        ax.text(s["time_s"] / 3600.0, 1.04, f" {hours(s['time_s'])}", color="0.35", fontsize=8, va="bottom")
    if t[-1] < run_hours:
        ax.axvspan(t[-1], run_hours, color="0.92", zorder=0)
        ax.text(0.5 * (t[-1] + run_hours), 0.5, "run in progress", ha="center", va="center", color="0.4")
    ax.set_xlim(0, run_hours)
    ax.set_ylim(-0.03, 1.12)
    ax.set_xticks(np.arange(0, run_hours + 1, 12))
    ax.set_xlabel("time [h]")
    ax.set_ylabel(f"exported ice mass / its value at {t[-1]:g} h")
    ax.legend(loc="center left", fontsize=8)
    ax.set_title(f"Nares Strait (Kane Basin), c = {coh[0]:g}-{coh[1]:g} kPa: cumulative ice mass exported "
                 f"into Smith Sound\n(through the gate; 1 = {ref:.3g} kg = {ref / table['rho_i_h_kg_m2'] / 1e6:,.0f}"
                 f" km$^2$ of 1 m ice, at {t[-1]:g} h)", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ------------------------------------------------------------------- the cohesion ranges (Fig 7)
RANGE_FIGURES = ("nares_fig7abc_floes.png", "nares_fig7d_ranges.png", "nares_fig7e_ranges.png")
RANGE_COLOURS = ("tab:orange", "tab:blue", "tab:green", "tab:purple", "tab:brown")


def load_ranges(dirs):
    """``[(scene, snaps, table)]`` per snapshots folder, sorted by ``c_min``; every folder must hold
    the same scene (fingerprint), since the ranges are compared particle for particle."""
    runs = [load(d) for d in dirs]
    fp = {r[0].fingerprint for r in runs}
    if len(fp) != 1:
        raise SystemExit(f"figures: the folders {list(map(str, dirs))} hold different scenes ({sorted(fp)})")
    return sorted(runs, key=lambda r: r[1][-1]["c_min"])


def common_time(runs) -> float:
    """The latest snapshot time [s] that every range has."""
    times = [{round(s["time_s"], 3) for s in snaps} for _, snaps, _ in runs]
    shared = set.intersection(*times)
    if not shared:
        raise SystemExit("figures: the cohesion ranges share no snapshot time")
    return max(shared)


def _at(snaps, t):
    return next(s for s in snaps if abs(s["time_s"] - t) < 1e-3)


def fig7abc_floes(runs, path):
    """Fig 7a-c: the floes of each cohesion range at the latest snapshot time they share."""
    import matplotlib.pyplot as plt

    t = common_time(runs)
    n = len(runs)
    fig, axes = plt.subplots(1, n, figsize=(6.2 * n, 7.0), squeeze=False, layout="constrained")
    snaps_t = [_at(snaps, t) for _, snaps, _ in runs]
    for k, (ax, (scene, _, _), snap) in enumerate(zip(axes[0], runs, snaps_t)):
        _floe_map(ax, scene, snap, f"({'abcdefgh'[k]}) ")
    for ax, (scene, _, _) in zip(axes[0], runs):
        _frame_axes(ax, scene, snaps_t)
    fig.suptitle(f"Nares Strait (Kane Basin): floes at t = {hours(t)} for {n} cohesion ranges", fontsize=12)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return t


def fig7d_ranges(runs, path, xmin_particles: float = 5):
    """Fig 7d: the floe areas of every range at the shared time, complementary cumulative counts,
    single particles (crushed ice) apart, the power-law exponent of each."""
    import matplotlib.pyplot as plt

    t = common_time(runs)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11.5, 4.8), layout="constrained")
    fits = []
    for (scene, snaps, _), c in zip(runs, RANGE_COLOURS):
        snap = _at(snaps, t)
        f = floe_area_fit(scene, snap, xmin_particles)
        fits.append((snap, f))
        xs = np.sort(f["areas_multi"])[::-1]
        lab = (f"{cohesion(snap)}: {xs.size} floes, $\\alpha$ = {f['alpha']:.2f} $\\pm$ {f['se']:.2f}"
               if np.isfinite(f["alpha"]) else f"{cohesion(snap)}: {xs.size} floes")
        a2.step(xs, np.arange(1, xs.size + 1), where="post", color=c, label=lab)
    width = 0.8 / len(fits)
    for k, ((snap, f), c) in enumerate(zip(fits, RANGE_COLOURS)):
        a1.bar(k * width, f["areas_single"].size, width=width, color=c, label=cohesion(snap))
        a1.bar(1 + k * width, f["areas_multi"].size, width=width, color=c)
        a1.bar(2 + k * width, int(np.sum(f["areas_multi"] >= f["xmin_km2"])), width=width, color=c)
    a1.set_xticks(np.arange(3) + 0.4 - width / 2,
                  ["single particles\n(crushed ice)", "floes of 2 or\nmore particles",
                   f"floes $\\geq$ {xmin_particles:g}\nparticles (the fit)"])
    a1.set_ylabel("number of floes")
    a1.legend(fontsize=8)
    a1.set_title("floe counts", fontsize=10)
    a2.axvline(fits[0][1]["xmin_km2"], color="0.4", ls=":", lw=1.0,
               label=f"x$_{{min}}$ = {fits[0][1]['xmin_km2']:.1f} km$^2$ ({xmin_particles:g} particles)")
    a2.set_xscale("log")
    a2.set_yscale("log")
    a2.set_xlabel("floe area A [km$^2$]")
    a2.set_ylabel("number of floes of area $\\geq$ A (2 or more particles)")
    a2.legend(fontsize=8, loc="lower left")
    a2.set_title("cumulative count; MLE power law p(A) ~ A$^{-\\alpha}$ above x$_{min}$", fontsize=10)
    fig.suptitle(f"Nares Strait (Kane Basin), t = {hours(t)}: floe area distributions per cohesion range",
                 fontsize=11)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return t, fits


def fig7e_ranges(runs, path, run_hours: float = 72.0):
    """Fig 7e: cumulative export per range, normalised as the paper does by the lowest cohesion
    range's export at ``run_hours`` (or, while that run is short of it, at its latest frame)."""
    import matplotlib.pyplot as plt

    tables = [tb for _, _, tb in runs]
    if any(tb is None for tb in tables):
        raise SystemExit("figures: a cohesion range has no frames table (nares_frames.json)")
    low = tables[0]["frames"]
    ref_row = next((r for r in low if abs(r["time_h"] - run_hours) < 1e-6), low[-1])
    ref = ref_row["exported_mass_kg"] if ref_row["exported_mass_kg"] > 0 else 1.0
    fig, ax = plt.subplots(figsize=(7.8, 4.8), layout="constrained")
    end = 0.0
    for (scene, snaps, tb), c in zip(runs, RANGE_COLOURS):
        t = np.array([r["time_h"] for r in tb["frames"]])
        m = np.array([r["exported_mass_kg"] for r in tb["frames"]])
        end = max(end, t[-1])
        ax.plot(t, m / ref, "o-", color=c, ms=2.5, lw=1.4,
                label=f"{cohesion(snaps[-1])} (frames to {t[-1]:g} h)")
    ax.set_xlim(0, run_hours)
    ax.set_xticks(np.arange(0, run_hours + 1, 12))
    ax.set_xlabel("time [h]")
    ax.set_ylabel(f"exported ice mass / the lowest range's at {ref_row['time_h']:g} h")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(f"Nares Strait (Kane Basin): cumulative ice mass exported into Smith Sound\n"
                 f"(1 = {ref:.3g} kg, the {cohesion(runs[0][1][-1])} run at {ref_row['time_h']:g} h)", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return ref_row["time_h"], ref


# ------------------------------------------------------------------------ the resolution check
RESOLUTION_FIGURE = "nares_resolution.png"


def fig_resolution(res_dir, ref_dir, ref_summary, path, min_km2: float = 10.0):
    """The two resolutions of the 40-56 kPa run side by side: (a) the crack length (the broken bonds'
    shared edges, ``seaice_jax.diagnostics.crack_length``) at the snapshots, and every hour the broken
    bonds times the scene's mean bond length (an estimate of it); (b) the cumulative exported mass;
    (c) the floe areas at the latest snapshot both have, all floes, single particles included, with
    ``min_km2`` marked (below it the count depends on the particle size).  ``ref_summary`` is the
    coarse run's per-hour summary (its frame table starts at 22 h).  Returns the rows it drew."""
    import matplotlib.pyplot as plt

    from seaice_jax import diagnostics
    from seaice_jax.diagnostics import floe_areas

    (sa, snaps_a, ta), (sb, snaps_b, tb) = load(res_dir), load(ref_dir)
    summ = json.loads(Path(ref_summary).read_text())["frames"]
    runs = [(f"{int(np.sum(~np.asarray(sa.fixed) & np.asarray(sa.active))):,} free particles", sa, snaps_a,
             ta["frames"], ta["frames"], "tab:red"),
            (f"{int(np.sum(~np.asarray(sb.fixed) & np.asarray(sb.active))):,} free particles", sb, snaps_b,
             summ, tb["frames"], "tab:blue")]
    shared = sorted({round(x["time_s"], 3) for x in snaps_a} & {round(x["time_s"], 3) for x in snaps_b})
    end = max(r["time_h"] for r in ta["frames"])
    fig, (a1, a2, a3) = plt.subplots(1, 3, figsize=(16.0, 4.8), layout="constrained")
    drawn = {}
    for name, scene, snaps, hourly, table, c in runs:
        lengths = diagnostics.bond_lengths(scene)
        mean_km = float(lengths[np.asarray(scene.bond_active, bool)].mean()) / 1e3
        rows = [r for r in hourly if r["time_h"] <= end + 1e-6]
        a1.plot([r["time_h"] for r in rows], [r["broken_bonds"] * mean_km for r in rows], "-", color=c, lw=1.2,
                label=f"{name}: broken bonds x {mean_km:.2f} km (hourly)")
        cracks = [(round(x["time_s"] / 3600.0, 3), diagnostics.crack_length(scene, x["bond_intact"], lengths) / 1e3)
                  for x in snaps if x["time_s"] / 3600.0 <= end + 1e-6]
        a1.plot(*zip(*cracks), "o", color=c, ms=6, label=f"{name}: crack length (snapshots)")
        t = [r["time_h"] for r in table if r["time_h"] <= end + 1e-6]
        a2.plot(t, [r["exported_mass_kg"] for r in table if r["time_h"] <= end + 1e-6], "o-", color=c, ms=2.5,
                lw=1.3, label=name + (f" (frames from {t[0]:g} h)" if t and t[0] > 0 else ""))
        snap = _at(snaps, shared[-1])
        areas = np.sort(np.asarray(floe_areas(scene, snap["bond_intact"], include_fixed=False)) / 1e6)[::-1]
        a3.step(areas, np.arange(1, areas.size + 1), where="post", color=c,
                label=f"{name}: {areas.size} floes, {int(np.sum(areas >= min_km2))} of $\\geq$ {min_km2:g} km$^2$")
        drawn[name] = {"cracks_km": cracks, "floes": int(areas.size), "min_km2": min_km2,
                       "floes_at_least_min": int(np.sum(areas >= min_km2))}
    a1.set_xlabel("time [h]")
    a1.set_ylabel("crack length [km]")
    a1.legend(fontsize=7.5, loc="upper left")
    a1.set_title("(a) the length of the cracks", fontsize=10)
    a2.set_xlabel("time [h]")
    a2.set_ylabel("exported ice mass [kg]")
    a2.legend(fontsize=8, loc="upper left")
    a2.set_title("(b) cumulative export through the gate", fontsize=10)
    a3.axvline(min_km2, color="0.4", ls=":", lw=1.0, label=f"{min_km2:g} km$^2$")
    a3.set_xscale("log")
    a3.set_yscale("log")
    a3.set_xlabel("floe area A [km$^2$]")
    a3.set_ylabel("number of floes of area $\\geq$ A")
    a3.legend(fontsize=8, loc="lower left")
    a3.set_title(f"(c) floe areas at {hours(shared[-1])} (single particles included)", fontsize=10)
    for ax in (a1, a2):
        ax.set_xlim(0, max(end, 1.0))
    fig.suptitle(f"Nares Strait, {cohesion(snaps_a[-1])}: the resolution check (frames to {end:g} h)", fontsize=11)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return drawn


# ------------------------------------------------------------------------------------------ CLI
def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--snapshots", default=str(DEFAULT_SNAPSHOTS),
                    help="folder of snapshots.py's files (default: the committed experiments/nares/snapshots)")
    ap.add_argument("--out", default=None,
                    help="folder for the PNGs (default out/nares/figures, git-ignored; the committed ones "
                         "are experiments/nares/figures, written only when named)")
    ap.add_argument("--compare", nargs="+", default=None, metavar="DIR",
                    help="snapshots folders of other cohesion ranges on the same scene (e.g. "
                         "experiments/nares/snapshots_c32-48): also draws the figures across ranges "
                         "(Fig 7a-c floe maps, 7d distributions, 7e export)")
    ap.add_argument("--resolution", default=None, metavar="DIR",
                    help="snapshots folder of the finer run of the same cohesion range (e.g. "
                         "experiments/nares/snapshots_res12753): also draws nares_resolution.png against "
                         "--snapshots, with the per-hour summary of --summary")
    ap.add_argument("--summary", default=str(HERE / "nares_run_summary.json"),
                    help="per-hour summary of the --snapshots run (default: experiments/nares/nares_run_summary.json)")
    ap.add_argument("--xmin-particles", type=float, default=5.0,
                    help="lower end of the power-law fit, in particle areas (default 5)")
    return ap


def output_paths(args) -> list[Path]:
    d = Path(args.out) if args.out is not None else DEFAULT_OUT
    return [d / name for name in FIGURES + (RANGE_FIGURES if args.compare else ())
            + ((RESOLUTION_FIGURE,) if args.resolution else ())]


def main(argv=None):
    args = build_parser().parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    scene, snaps, table = load(args.snapshots)
    paths = output_paths(args)
    paths[0].parent.mkdir(parents=True, exist_ok=True)
    last = snaps[-1]
    fig6_damage(scene, snaps, paths[0])
    fig7a_floes(scene, last, paths[1])
    f = fig7d_floe_areas(scene, last, paths[2], args.xmin_particles)
    if table is not None:
        fig7e_export(table, snaps, paths[3])
    else:
        print(f"figures: no frames table in {args.snapshots}: {paths[3].name} not drawn")
    real = int(np.sum(scene.bond_active))
    for s in snaps:
        lab = s["floe_labels"]
        counts = np.bincount(lab[lab >= 0])
        broken = int(np.sum(scene.bond_active & ~s["bond_intact"]))
        print(f"{hours(s['time_s'])}: broken {broken} of {real} ({100 * broken / real:.1f} %), floes {counts.size} "
              f"(single {int(np.sum(counts == 1))}), largest {counts.max()} particles")
    print(f"{hours(last['time_s'])}: alpha = {f['alpha']:.3f} +- {f['se']:.3f} (n = {f['n_tail']} floes >= "
          f"xmin = {f['xmin_km2']:.2f} km2 = {f['xmin_particles']:g} particles)")
    print(f"{hours(last['time_s'])}: the exponent against the lower end of the fit "
          f"(floes of 2 or more particles, {f['cell_km2']:.2f} km2 each):")
    print(alpha_table_markdown(alpha_table(f["areas_multi"], f["cell_km2"])))
    if table is not None:
        for r in table["frames"]:
            if any(abs(r["time_h"] * 3600 - s["time_s"]) < 1e-3 for s in snaps) or r is table["frames"][-1]:
                print(f"export at {r['time_h']:g} h: {r['exported_mass_kg']:.4g} kg ({r['exported_particles']} particles)")
    if args.compare:
        runs = load_ranges([args.snapshots, *args.compare])
        t = fig7abc_floes(runs, paths[4])
        _, fits = fig7d_ranges(runs, paths[5], args.xmin_particles)
        t_ref, ref = fig7e_ranges(runs, paths[6])
        for snap, f in fits:
            print(f"{cohesion(snap)} at {hours(t)}: {f['areas_single'].size} single particles, "
                  f"{f['areas_multi'].size} floes of 2 or more, alpha = {f['alpha']:.3f} +- {f['se']:.3f} "
                  f"(n = {f['n_tail']})")
        print(f"export normalised by {ref:.4g} kg ({cohesion(runs[0][1][-1])} at {t_ref:g} h)")
    if args.resolution:
        for name, d in fig_resolution(args.resolution, args.snapshots, args.summary, paths[-1]).items():
            cracks = ", ".join(f"{t:g} h: {km:,.0f} km" for t, km in d["cracks_km"])
            print(f"resolution check, {name}: crack length {cracks}; {d['floes']} floes, "
                  f"{d['floes_at_least_min']} of {d['min_km2']:g} km2 or more at the latest shared snapshot")
    for p in paths:
        if p.is_file():
            print(f"wrote {p} ({p.stat().st_size / 1e3:.0f} kB)")


if __name__ == "__main__":
    main()
