"""The channel run's figures after the paper's Figs 3-5, from the compact summary only
(``summarize.py``; no netCDF output needed, so they regenerate from the committed files):

    python experiments/channel/figures.py                                      # into out/channel/figures
    python experiments/channel/figures.py --out experiments/channel/figures    # the committed PNGs

* ``channel_fig3_profiles.png``: along the central axis (x = 70 km, a band ``--band`` km wide,
  area-weighted means in ``--bin`` km bins; free ice only), per time of ``--profile-hours``: the
  southward velocity ``-v_y`` (top) and the principal non-local stresses sigma_1 >= sigma_2 (bottom,
  tension positive);
* ``channel_fig4_damage.png``: beam damage (broken bonds per particle) at the four ``--damage-hours``;
* ``channel_fig5_stress.png``: sigma_1 and sigma_2 maps before and after break-up (``--stress-hours``,
  two times) and (c) every free particle's principal stresses at every summarised frame against the
  Mohr-Coulomb envelope of ``seaice_jax.fracture.mohr_coulomb_margin`` (eqs. 5-9) for c_min and c_max,
  drawn as the zero contour of the implemented margin (so the line is the code's, not a re-derivation);
* with ``--compare NAME,NAME,...`` only ``channel_local_vs_nonlocal.png``: the damage at the last frame
  of each named summary side by side.

Hours that are not frames of the summary are an error naming the frames there are.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
DEFAULT_SUMMARY = HERE / "summary"
DEFAULT_OUT = ROOT / "out" / "channel" / "figures"  # git-ignored (/out/)
FIGURES = ("channel_fig3_profiles.png", "channel_fig4_damage.png", "channel_fig5_stress.png")
COMPARE_FIGURE = "channel_local_vs_nonlocal.png"
AXIS_X_M = 70e3  # the channel's central axis (docs/model.md 8.1: the box is 0 <= x <= 140 km)
DOMAIN_Y_M = (0.0, 240e3)
TIME_TOL_S = 1e-3


def _hours(text: str) -> list[float]:
    try:
        h = [float(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected comma-separated hours, e.g. 12,24")
    if not h or any(not np.isfinite(x) or x < 0 for x in h):
        raise argparse.ArgumentTypeError(f"{text!r}: expected non-negative hours")
    return h


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--summary-dir", default=str(DEFAULT_SUMMARY), help="folder of summarize.py's files")
    ap.add_argument("--name", default="channel_run", help="the summary's name stem (default channel_run)")
    ap.add_argument("--out", default=None, help="folder for the PNGs (default out/channel/figures, git-ignored)")
    ap.add_argument("--profile-hours", type=_hours, default=_hours("12,18,24,36"))
    ap.add_argument("--damage-hours", type=_hours, default=_hours("16,19,24,36"))
    ap.add_argument("--stress-hours", type=_hours, default=_hours("14,24"))
    ap.add_argument("--compare", default=None,
                    help="comma-separated summary names: only draw their damage at the last frame side by side "
                         f"({COMPARE_FIGURE})")
    ap.add_argument("--band", type=float, default=4.0, help="width of the central-axis band [km] (default 4)")
    ap.add_argument("--bin", type=float, default=4.0, help="bin length along the axis [km] (default 4)")
    return ap


def output_paths(args) -> list[Path]:
    d = Path(args.out) if args.out is not None else DEFAULT_OUT
    return [d / COMPARE_FIGURE] if args.compare else [d / f for f in FIGURES]


# ----------------------------------------------------------------------------------- loading
def load(summary_dir, name: str):
    """``(scene, frames dict, meta)`` from ``summarize.py``'s files."""
    sys.path.insert(0, str(HERE.parent / "nares"))
    import snapshots  # noqa: E402  (the shared compact-scene format)

    d = Path(summary_dir)
    paths = [d / f"{name}_scene.npz", d / f"{name}_frames.npz", d / f"{name}.json"]
    for p in paths:
        if not p.is_file():
            raise SystemExit(f"figures: {p} does not exist (make it with experiments/channel/summarize.py)")
    scene = snapshots.read_scene_npz(paths[0])
    with np.load(paths[1]) as z:
        fr = {k: z[k] for k in z.files}
    n = int(fr["n_bonds"])
    fr["bond_intact"] = np.stack([np.unpackbits(b, count=n).astype(bool) for b in fr["bond_intact_packed"]])
    if str(fr["fingerprint"]) != scene.fingerprint:
        raise SystemExit(f"figures: {paths[1]} is of another scene than {paths[0]}")
    return scene, fr, json.loads(paths[2].read_text())


def frame_index(frames, hour: float, what: str) -> int:
    t = frames["time_s"]
    k = np.flatnonzero(np.abs(t - 3600.0 * hour) <= TIME_TOL_S)
    if not k.size:
        have = ", ".join(f"{x / 3600:g}" for x in t)
        raise SystemExit(f"figures: {what} {hour:g} h is no frame of the summary (frames at {have} h)")
    return int(k[0])


def axis_profile(scene, frames, k: int, values, band_km: float, bin_km: float):
    """``(y [km], mean)``: area-weighted means of ``values [N]`` or ``[N, K]`` along x = 70 km."""
    from seaice_jax.diagnostics import transect

    length = DOMAIN_Y_M[1] - DOMAIN_Y_M[0]
    n_bins = max(1, int(round(length / (bin_km * 1e3))))
    s, mean, _ = transect(scene, frames["positions"][k].astype(np.float64), values,
                          (AXIS_X_M, DOMAIN_Y_M[0]), (AXIS_X_M, DOMAIN_Y_M[1]), band_km * 1e3, n_bins)
    return (s + DOMAIN_Y_M[0]) / 1e3, mean


def caption(meta) -> str:
    rs = meta.get("run_summary", {})
    bits = [f"{meta['free_particles']:,} ice + {meta['particles'] - meta['free_particles']:,} wall particles"]
    if "dt_s" in rs:
        bits.append(f"dt = {rs['dt_s']:.4g} s")
    p = meta["params"]
    bits.append(f"c = {p['c_min'] / 1e3:g}-{p['c_max'] / 1e3:g} kPa")
    return ", ".join(bits)


# ----------------------------------------------------------------------------------- figures
def fig3_profiles(scene, frames, meta, path, hours, band_km, bin_km):
    import matplotlib.pyplot as plt

    ks = [frame_index(frames, h, "--profile-hours") for h in hours]
    fig, axes = plt.subplots(2, len(ks), figsize=(3.3 * len(ks), 8.0), sharey=True, squeeze=False,
                             layout="constrained")
    for c, k in enumerate(ks):
        y, v = axis_profile(scene, frames, k, -frames["velocity"][k][:, 1].astype(np.float64), band_km, bin_km)
        sig = np.stack([frames["sigma_1"][k], frames["sigma_2"][k]], 1).astype(np.float64) / 1e3
        _, s = axis_profile(scene, frames, k, sig, band_km, bin_km)
        t = frames["time_s"][k] / 3600.0
        ax = axes[0][c]
        ax.plot(v, y, color="tab:blue", marker=".", ms=3)
        ax.set_title(f"({'abcdefgh'[c]}) t = {t:g} h")
        ax.set_xlabel("southward velocity $-v_y$ [m/s]")
        ax.grid(alpha=0.3)
        ax = axes[1][c]
        ax.axvline(0.0, color="0.6", lw=0.8)
        ax.plot(s[:, 0], y, color="tab:red", marker=".", ms=3, label=r"$\sigma_1$ (most tensile)")
        ax.plot(s[:, 1], y, color="tab:purple", marker=".", ms=3, label=r"$\sigma_2$ (most compressive)")
        ax.set_title(f"({'abcdefghijklmnop'[c + len(ks)]}) t = {t:g} h")
        ax.set_xlabel("principal stress [kPa] (tension +)")
        ax.grid(alpha=0.3)
    for r in range(2):
        axes[r][0].set_ylabel("y [km] (central axis, x = 70 km)")
        for y0, txt in ((80.0, "channel exit"), (120.0, "funnel"), (160.0, "basin")):
            for ax in axes[r]:
                ax.axhline(y0, color="0.75", lw=0.7, ls=":")
            axes[r][-1].annotate(txt, (1.0, y0), xycoords=("axes fraction", "data"), fontsize=7, color="0.4",
                                 ha="right", va="bottom")
    axes[1][0].legend(fontsize=8, loc="lower left")
    fig.suptitle(f"Channel: profiles along the central axis ({band_km:g} km band, {bin_km:g} km bins); {caption(meta)}",
                 fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig4_damage(scene, frames, meta, path, hours):
    import matplotlib.pyplot as plt
    from matplotlib.colors import BoundaryNorm
    from seaice_jax.diagnostics import damage
    from seaice_jax.plots import particles

    ks = [frame_index(frames, h, "--damage-hours") for h in hours]
    free = scene.active & ~scene.fixed
    dmg = [damage(scene, frames["bond_intact"][k]) for k in ks]
    top = max(1, max(int(d[free].max()) for d in dmg))
    cmap = plt.get_cmap("magma_r", top + 1)
    norm = BoundaryNorm(np.arange(-0.5, top + 1.0), cmap.N)
    real = int(scene.bond_active.sum())
    fig, axes = plt.subplots(1, len(ks), figsize=(3.2 * len(ks) + 1.0, 6.0), squeeze=False, layout="constrained")
    for ax, k, d in zip(axes[0], ks, dmg):
        pc = particles(ax, scene, frames["positions"][k], frames["theta"][k], d, cmap=cmap, edgecolor="none")
        pc.set_norm(norm)
        ax.set_xlim(0, 140)
        ax.set_ylim(-20, 240)
        broken = int((scene.bond_active & ~frames["bond_intact"][k]).sum())
        ax.set_title(f"t = {frames['time_s'][k] / 3600:g} h: {broken:,} broken\n({100 * broken / real:.1f} % of {real:,})",
                     fontsize=9)
    cb = fig.colorbar(pc, ax=axes[0].tolist(), shrink=0.8, ticks=np.arange(top + 1))
    cb.set_label("beam damage (broken bonds of the particle)")
    fig.suptitle(f"Channel: beam damage (walls grey); {caption(meta)}", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def envelope_grid(params: dict, cohesion: float, lim_kpa: float, n: int = 401):
    """``(s2, s1, margin)`` on a grid [kPa] from ``mohr_coulomb_margin`` (sigma_1 >= sigma_2 only)."""
    import jax.numpy as jnp
    from seaice_jax.fracture import mohr_coulomb_margin
    from seaice_jax.params import Params

    p = Params(**{k: v for k, v in params.items() if k in Params.info()})
    g = np.linspace(-lim_kpa, lim_kpa, n)
    s2, s1 = np.meshgrid(g, g)
    m = np.asarray(mohr_coulomb_margin(jnp.asarray(s1 * 1e3), jnp.asarray(s2 * 1e3), cohesion, p).margin)
    return s2, s1, np.where(s1 >= s2, m, np.nan)


def fig5_stress(scene, frames, meta, path, hours):
    import matplotlib.pyplot as plt
    from seaice_jax.plots import particles

    if len(hours) != 2:
        raise SystemExit(f"figures: --stress-hours needs two times (before and after break-up), got {hours}")
    ks = [frame_index(frames, h, "--stress-hours") for h in hours]
    free = scene.active & ~scene.fixed
    fig = plt.figure(figsize=(13.5, 6.4), layout="constrained")
    sub = fig.subfigures(1, 2, width_ratios=[2.0, 1.25])
    axes = sub[0].subplots(1, 4)
    for j, k in enumerate(ks):
        for i, name in enumerate(("sigma_1", "sigma_2")):
            ax = axes[2 * j + i]
            v = frames[name][k].astype(np.float64) / 1e3
            lim = float(np.nanpercentile(np.abs(v[free]), 99.5)) or 1.0
            pc = particles(ax, scene, frames["positions"][k], frames["theta"][k], v, cmap="RdBu_r",
                           vmin=-lim, vmax=lim, edgecolor="none")
            ax.set_xlim(0, 140)
            ax.set_ylim(-20, 240)
            ax.set_title(f"({'ab'[j]}) $\\sigma_{i + 1}$, t = {frames['time_s'][k] / 3600:g} h", fontsize=9)
            if i:
                ax.set_ylabel("")
            cb = sub[0].colorbar(pc, ax=ax, orientation="horizontal", shrink=0.9, pad=0.02)
            cb.set_label("kPa (tension +)", fontsize=8)
    ax = sub[1].subplots()
    s1 = frames["sigma_1"][:, free].astype(np.float64).ravel() / 1e3
    s2 = frames["sigma_2"][:, free].astype(np.float64).ravel() / 1e3
    lim = max(250.0, 1.05 * float(np.max(np.abs(np.concatenate([s1, s2])))))
    ax.hexbin(s2, s1, gridsize=120, bins="log", cmap="Greys", mincnt=1, extent=(-lim, lim, -lim, lim))
    p = meta["params"]
    for c, style in ((p["c_max"], "--"), (p["c_min"], ":")):
        g2, g1, m = envelope_grid(p, c, lim)
        ax.contour(g2, g1, m, levels=[0.0], colors="tab:red", linestyles=style, linewidths=1.2)
        ax.plot([], [], color="tab:red", ls=style, label=f"Mohr-Coulomb, c = {c / 1e3:g} kPa")
    ax.plot([-lim, lim], [-lim, lim], color="0.6", lw=0.7)
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.set_xlabel(r"$\sigma_2$ [kPa] (tension +)")
    ax.set_ylabel(r"$\sigma_1$ [kPa]")
    ax.set_title(f"(c) every free particle at {len(frames['time_s'])} frames", fontsize=9)
    ax.legend(fontsize=8, loc="lower right")
    ax.grid(alpha=0.3)
    fig.suptitle(f"Channel: principal non-local stresses; {caption(meta)}", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def compare_damage(summary_dir, names, path) -> None:
    """Beam damage at the last frame of each named summary, side by side (e.g. non-local against local
    fracture on the same scene and cohesion draws)."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import BoundaryNorm
    from seaice_jax.diagnostics import damage, floe_labels
    from seaice_jax.plots import particles

    runs = [load(summary_dir, n) for n in names]
    dmg = [damage(sc, fr["bond_intact"][-1]) for sc, fr, _ in runs]
    top = max(1, max(int(d[sc.active & ~sc.fixed].max()) for d, (sc, _, _) in zip(dmg, runs)))
    cmap = plt.get_cmap("magma_r", top + 1)
    norm = BoundaryNorm(np.arange(-0.5, top + 1.0), cmap.N)
    fig, axes = plt.subplots(1, len(runs), figsize=(3.2 * len(runs) + 1.0, 6.0), squeeze=False, layout="constrained")
    for ax, (sc, fr, meta), d in zip(axes[0], runs, dmg):
        pc = particles(ax, sc, fr["positions"][-1], fr["theta"][-1], d, cmap=cmap, edgecolor="none")
        pc.set_norm(norm)
        ax.set_xlim(0, 140)
        ax.set_ylim(-20, 240)
        real = int(sc.bond_active.sum())
        broken = int((sc.bond_active & ~fr["bond_intact"][-1]).sum())
        n_floes = floe_labels(sc, fr["bond_intact"][-1], include_fixed=False)[0]
        p = meta["params"]
        seed = meta.get("run_summary", {}).get("varied", {}).get("cohesion_seed")
        draw = f", draw {int(seed[meta['member']])}" if seed and meta.get("member") is not None else ""
        ax.set_title(f"{meta.get('fracture_mode')}, c = {p['c_min'] / 1e3:.4g}-{p['c_max'] / 1e3:.4g} kPa{draw}\n"
                     f"t = {fr['time_s'][-1] / 3600:g} h: {100 * broken / real:.1f} % broken, {n_floes} floes", fontsize=8)
    cb = fig.colorbar(pc, ax=axes[0].tolist(), shrink=0.8, ticks=np.arange(top + 1))
    cb.set_label("beam damage (broken bonds of the particle)")
    fig.suptitle("Channel: non-local against local fracture at equal uniaxial tensile strength", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.compare:
        out = Path(args.out) if args.out is not None else DEFAULT_OUT
        out.mkdir(parents=True, exist_ok=True)
        path = out / COMPARE_FIGURE
        compare_damage(args.summary_dir, [n for n in args.compare.split(",") if n], path)
        print(f"wrote {path}")
        return 0
    if len(args.damage_hours) != 4:
        raise SystemExit(f"figures: --damage-hours needs four times (the paper's Fig 4), got {args.damage_hours}")
    if not (args.band > 0 and args.bin > 0):
        raise SystemExit(f"figures: --band {args.band} and --bin {args.bin} must be positive [km]")
    scene, frames, meta = load(args.summary_dir, args.name)
    out = output_paths(args)
    out[0].parent.mkdir(parents=True, exist_ok=True)
    fig3_profiles(scene, frames, meta, out[0], args.profile_hours, args.band, args.bin)
    fig4_damage(scene, frames, meta, out[1], args.damage_hours)
    fig5_stress(scene, frames, meta, out[2], args.stress_hours)
    for p in out:
        print(f"wrote {p}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
