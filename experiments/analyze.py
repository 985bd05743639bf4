"""Figures and numbers of a run (a channel, a strait, any scene): damage map, speed, floe size
distribution, ice export through a gate, and velocity and stress profiles along transects.

    python experiments/analyze.py experiments/channel/channel_run.nc --preset channel
    python experiments/analyze.py RUN.nc --gate 0,80e3,0,-1 --across 10e3,100e3,130e3,100e3 \
        --along 70e3,240e3,70e3,0 --out results.png

Writes a PNG (``--out``, default ``out/RUN_results.png`` at the repository root, git-ignored, so
that a run kept in the repository never has its committed figures rewritten unless named; RUN is
the run file's stem) and a JSON summary beside it (the PNG's name with ``.json``).  Presets give
the gate and transects of the idealized channel (docs/model.md 8.1: the straight channel is
50 <= x <= 90 km, 80 <= y <= 120 km, the ice moving towards -y) and of Kane Basin (``nares``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from seaice_jax import diagnostics, plots
from seaice_jax.io import read_trajectory

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "out"  # the default folder: git-ignored
KM = 1e3
PRESETS = {
    # gate: the channel's exit (y = 80 km, downstream = -y); across: the middle of the straight
    # channel; along: the centre line from the basin to the outlet
    "channel": {"gate": (0.0, 80 * KM, 0.0, -1.0), "across": (40 * KM, 100 * KM, 100 * KM, 100 * KM),
                "along": (70 * KM, 240 * KM, 70 * KM, 0.0)},
    # Kane Basin (scene coordinates: metres from the mask grid's lower-left corner, see
    # experiments/nares/README.md): gate across Smith Sound at y = 15 km (the ice edge of 2003-06-26
    # lies at y ~ 5-10 km there); across: through the middle of the basin, perpendicular to the
    # wind (towards -122.8 deg); along: Kennedy Channel to Smith Sound
    "nares": {"gate": (90 * KM, 15 * KM, 0.0, -1.0), "across": (79.5 * KM, 162.5 * KM, 180.5 * KM, 97.5 * KM),
              "along": (190 * KM, 250 * KM, 85 * KM, 10 * KM)},
}


def _floats(text, n, name):
    try:
        v = tuple(float(t) for t in text.split(","))
    except ValueError:
        v = ()
    if len(v) != n:
        raise SystemExit(f"analyze: --{name} = {text!r}: expected {n} comma-separated numbers [m]")
    return v


def default_out(run) -> Path:
    """The figure written for ``run`` without ``--out``: ``out/RUN-STEM_results.png`` at the
    repository root."""
    return OUT / (Path(run).stem + "_results.png")


def analyze(path, gate, across, along, out=None, frame=-1):
    """Make the figure and return the summary dict (see the module docstring)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = read_trajectory(path)
    sc = tr.scene.to_numpy()
    rho_h = tr.params.get("rho_i", 900.0) * tr.params.get("thickness", 1.0)  # kg/m^2
    fr = tr.frame(frame)
    dmg = diagnostics.damage(sc, fr["bond_intact"])
    speed = np.hypot(*fr["velocities"].T)
    areas = diagnostics.floe_areas(sc, fr["bond_intact"], include_fixed=False)
    sizes, counts = diagnostics.floe_size_distribution(areas)
    export_kg = rho_h * diagnostics.exported_area(sc, tr.positions, gate[:2], gate[2:])
    width_across = 4 * float(np.sqrt(np.median(np.asarray(sc.area)[np.asarray(sc.active)])))
    s_x, v_x, n_x = diagnostics.transect(sc, fr["positions"], fr["velocities"], across[:2], across[2:],
                                         width_across)
    has_stress = "sigma_1" in tr.diagnostics
    if has_stress:
        s_y, sig, _ = diagnostics.transect(sc, fr["positions"], np.stack([fr["sigma_1"], fr["sigma_2"]], 1),
                                           along[:2], along[2:], width_across, n_bins=40)
    else:
        s_y, sig = None, None

    scene = plots.scene_label(tr, path)
    when = plots.time_label(fr["time"])
    free = np.asarray(sc.active) & ~np.asarray(sc.fixed)
    fig, ax = plt.subplots(2, 3, figsize=(16, 10), layout="constrained")
    fig.suptitle(f"{scene}: {when} (frame {frame % tr.n_frames} of 0-{tr.n_frames - 1}), {Path(path).name}")
    lo, hi = plots.color_limits(dmg[free], "count")
    pc = plots.particles(ax[0, 0], sc, fr["positions"], fr["angles"], dmg, cmap="magma_r", vmin=lo, vmax=hi)
    fig.colorbar(pc, ax=ax[0, 0], label="beam damage (broken bonds per particle)", shrink=0.8)
    lo, hi = plots.color_limits(speed[free], "positive", plots.field_floor("speed"))
    pc = plots.particles(ax[0, 1], sc, fr["positions"], fr["angles"], speed, cmap="viridis", vmin=lo, vmax=hi)
    plots.plain_colorbar(fig.colorbar(pc, ax=ax[0, 1], label="speed [m/s]", shrink=0.8))
    for a in ax[0, :2]:
        a.plot(np.array([gate[0] - 200 * KM * gate[3], gate[0] + 200 * KM * gate[3]]) / KM,
               np.array([gate[1] + 200 * KM * gate[2], gate[1] - 200 * KM * gate[2]]) / KM, "c--", lw=1)
        a.plot([across[0] / KM, across[2] / KM], [across[1] / KM, across[3] / KM], "r-", lw=1)
        a.plot([along[0] / KM, along[2] / KM], [along[1] / KM, along[3] / KM], "b:", lw=1)
    ax[0, 0].set_title(f"damage at {when}\n(gate --, transects - and :)")
    ax[0, 1].set_title(f"speed at {when}" + (" (uniform)" if plots.is_uniform(speed[free], 1e-6) else ""))

    a = ax[0, 2]
    if len(areas) > 1:
        a.loglog(sizes / KM, counts, "k.-", ms=3)
    a.set_xlabel("floe size 2 sqrt(A / pi) [km]")
    a.set_ylabel("number of floes of at least that size")
    a.set_title(f"floe sizes at {when}: {len(areas)} floes")

    a = ax[1, 0]
    a.plot(tr.times / 3600, export_kg / 1e9, "k-")
    a.set_xlabel("time [h]")
    a.set_ylabel("ice exported through the gate [Mt]")
    a.set_title("ice mass export through the gate")

    a = ax[1, 1]
    a.plot(s_x / KM, v_x[:, 0], "r.-", label="u (along the transect's x)")
    a.plot(s_x / KM, v_x[:, 1], "b.-", label="v")
    a.set_xlabel("distance along the cross transect (-) [km]")
    a.set_ylabel("velocity [m/s]")
    a.legend()
    a.set_title(f"velocity profile across the ice at {when}")

    a = ax[1, 2]
    if has_stress:
        # stresses below a millionth of the tensile cut-off are round-off of a zero stress
        floor = plots.field_floor("sigma_1", tr.params) * 1e3
        sig = np.where(np.abs(sig) < floor, 0.0, sig)
        a.plot(s_y / KM, sig[:, 0] / 1e3, "r.-", label="sigma_1")
        a.plot(s_y / KM, sig[:, 1] / 1e3, "b.-", label="sigma_2")
        a.legend()
        a.ticklabel_format(axis="y", useOffset=False)
    a.set_xlabel("distance along the along transect (:) [km]")
    a.set_ylabel("principal stress [kPa] (tension positive)")
    a.set_title(f"stress profile at {when}")
    out = Path(out) if out else default_out(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)

    bonds = np.asarray(sc.bond_active)
    summary = {
        "run": str(path), "figure": str(out), "time_h": float(fr["time"] / 3600),
        "bonds": int(bonds.sum()), "broken_bonds": int((bonds & ~fr["bond_intact"]).sum()),
        "floes": int(len(areas)),
        "largest_floe_km2": float(areas.max() / KM**2) if len(areas) else 0.0,
        "exported_Mt": float(export_kg[-1] / 1e9), "exported_area_km2": float(export_kg[-1] / rho_h / KM**2),
        "export_gate": list(gate),
        "max_speed_m_s": float(speed[np.asarray(sc.active)].max()),
        "mean_speed_across_m_s": float(np.nanmean(np.hypot(v_x[:, 0], v_x[:, 1]))),
    }
    out.with_suffix(".json").write_text(json.dumps(summary, indent=1))
    return summary


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", help="a run's netCDF output")
    ap.add_argument("--preset", choices=sorted(PRESETS), help="gate and transects of a known scene")
    ap.add_argument("--gate", help="x,y,nx,ny: a point on the gate line and its downstream normal [m]")
    ap.add_argument("--across", help="x0,y0,x1,y1: the velocity transect [m]")
    ap.add_argument("--along", help="x0,y0,x1,y1: the stress transect [m]")
    ap.add_argument("--frame", type=int, default=-1, help="frame of the maps and profiles (default: last)")
    ap.add_argument("--out", help="PNG to write, the JSON summary beside it "
                    "(default: out/RUN_results.png at the repository root)")
    return ap


def output_paths(args) -> list[Path]:
    """Every file a run with these arguments writes: the figure and the JSON summary."""
    png = Path(args.out) if args.out else default_out(args.run)
    return [png, png.with_suffix(".json")]


def main(argv=None):
    a = build_parser().parse_args(argv)
    if not Path(a.run).is_file():
        raise SystemExit(f"analyze: run file {a.run!r} does not exist")
    pre = PRESETS.get(a.preset, {})
    spec = {}
    for name in ("gate", "across", "along"):
        text = getattr(a, name)
        spec[name] = _floats(text, 4, name) if text else pre.get(name)
        if spec[name] is None:
            raise SystemExit(f"analyze: give --{name} or a --preset")
    s = analyze(a.run, spec["gate"], spec["across"], spec["along"], a.out, a.frame)
    print(json.dumps(s, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
