"""Does the channel's bottom arch fail, and when?  The ensemble's answer, member by member, from its
netCDF output (``seaice-jax ensemble experiments/channel/ensemble.toml ...``):

    python experiments/channel/ensemble_summary.py channel_ensemble.nc \
        --out experiments/channel/ensemble_summary.json --figure experiments/channel/ensemble_arch.png

Per member (cohesion range, cohesion draw) and frame: the broken bonds, floes, and the area of the ice
that started north of the channel's exit (y > 80 km) and is now south of it
(``summarize.arch_crossing_km2``).  The bottom arch is said to **fail** at the first frame where that
area exceeds ``--threshold`` km^2 (default 160 km^2, a tenth of the straight channel's 40 km x 40 km
of ice, whatever the resolution): an arch that sheds a few particles has not failed.  Also per member: the first broken bond, the
broken fraction at 24 h and at the end, the floes at the end.  The JSON is the compact committed
summary; the figure redraws from it (``--replot``) without the netCDF file.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
DEFAULT_OUT = ROOT / "out" / "channel" / "ensemble_summary.json"  # git-ignored (/out/)
sys.path.insert(0, str(HERE))
import summarize  # noqa: E402  (frame_row, arch_crossing_km2)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", nargs="?", help="the ensemble's netCDF output (omit with --replot)")
    ap.add_argument("--threshold", type=float, default=160.0,
                    help="arch failure: ice crossed south of the exit above this area [km^2] (160: a tenth of "
                         "the straight channel)")
    ap.add_argument("--run-summary", default=None, help="the ensemble's --summary-json (wall time, steps)")
    ap.add_argument("--out", default=None, help="summary JSON (default out/channel/ensemble_summary.json)")
    ap.add_argument("--figure", default=None, help="also draw the crossing area against time (PNG)")
    ap.add_argument("--replot", action="store_true", help="only redraw --figure from an existing --out")
    return ap


def output_paths(args) -> list[Path]:
    out = [] if args.replot else [Path(args.out) if args.out else DEFAULT_OUT]
    return out + ([Path(args.figure)] if args.figure else [])


def summarize_members(path, threshold: float) -> dict:
    import netCDF4

    from seaice_jax.io import read_trajectory

    with netCDF4.Dataset(path) as ds:
        n_members = len(ds.dimensions["member"])
        history = str(getattr(ds, "history", ""))
    members = []
    for m in range(n_members):
        tr = read_trajectory(path, member=m)
        sc = tr.scene.to_numpy()
        free = np.asarray(sc.active, bool) & ~np.asarray(sc.fixed, bool)
        mean_area_km2 = float(np.asarray(sc.area)[free].mean() / 1e6)
        rows = [summarize.frame_row(sc, float(t), tr.positions[k], tr.velocities[k], tr.bond_intact[k])
                for k, t in enumerate(tr.times)]
        real = int(np.asarray(sc.bond_active).sum())
        crossed = np.array([r["area_through_exit_km2"] for r in rows])
        fail = np.flatnonzero(crossed > threshold)
        broke = [r["time_h"] for r in rows if r["broken_bonds"] > 0]
        at24 = [r for r in rows if abs(r["time_h"] - 24.0) < 1e-6]
        p = tr.params
        members.append({
            "member": m, "c_min_Pa": float(p["c_min"]), "c_max_Pa": float(p["c_max"]),
            "cohesion_seed": _member_value(path, "member_cohesion_seed", m),
            "first_break_h": broke[0] if broke else None,
            "broken_fraction_24h": at24[0]["broken_bonds"] / real if at24 else None,
            "broken_fraction_end": rows[-1]["broken_bonds"] / real, "floes_end": rows[-1]["floes"],
            "arch_fails": bool(fail.size), "arch_fail_h": rows[int(fail[0])]["time_h"] if fail.size else None,
            "area_through_exit_end_km2": float(crossed[-1]),
            "frames": [{k: r[k] for k in ("time_h", "broken_bonds", "floes", "area_through_exit_km2",
                                          "mean_speed_m_s")} for r in rows],
        })
    return {"run_file": Path(path).name, "history": history, "threshold_km2": threshold,
            "mean_ice_particle_km2": mean_area_km2, "particles": int(np.asarray(sc.active).sum()),
            "bonds": real, "members": members}


def _member_value(path, name, m):
    import netCDF4

    with netCDF4.Dataset(path) as ds:
        return float(ds[name][m]) if name in ds.variables else None


def figure(summary: dict, path) -> None:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11.5, 4.4), layout="constrained")
    ranges = sorted({(m["c_min_Pa"], m["c_max_Pa"]) for m in summary["members"]})
    colours = {r: f"C{i}" for i, r in enumerate(ranges)}
    styles = ["-", "--", ":", "-."]
    for m in summary["members"]:
        r = (m["c_min_Pa"], m["c_max_Pa"])
        t = [f["time_h"] for f in m["frames"]]
        seed = int(m["cohesion_seed"]) if m["cohesion_seed"] is not None else 0
        lab = f"c = {r[0] / 1e3:g}-{r[1] / 1e3:g} kPa, draw {seed}"
        axes[0].plot(t, [f["area_through_exit_km2"] for f in m["frames"]], color=colours[r],
                     ls=styles[seed % 4], label=lab)
        axes[1].plot(t, [f["broken_bonds"] / summary["bonds"] for f in m["frames"]], color=colours[r],
                     ls=styles[seed % 4], label=lab)
    thr = summary["threshold_km2"]
    axes[0].axhline(thr, color="0.5", lw=0.8, ls=":")
    axes[0].annotate("arch-failure threshold", (0.01, thr), xycoords=("axes fraction", "data"), fontsize=7,
                     va="bottom", color="0.4")
    axes[0].set_ylabel("ice from north of the exit now south of it [km$^2$]")
    axes[1].set_ylabel("broken fraction of the bonds")
    for ax in axes:
        ax.set_xlabel("time [h]")
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=7)
    fig.suptitle(f"Channel ensemble ({summary['particles']} particles): the bottom arch (y = 80 km) and the damage",
                 fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.replot:
        if not (args.out and args.figure):
            raise SystemExit("ensemble_summary: --replot needs --out (the summary) and --figure")
        figure(json.loads(Path(args.out).read_text()), args.figure)
        print(f"wrote {args.figure}")
        return 0
    if not args.run:
        raise SystemExit("ensemble_summary: give the ensemble's netCDF output (or --replot)")
    if not args.threshold > 0:
        raise SystemExit(f"ensemble_summary: --threshold = {args.threshold!r} must be positive")
    s = summarize_members(args.run, args.threshold)
    if args.run_summary:
        s["run_summary"] = json.loads(Path(args.run_summary).read_text())
    out = output_paths(args)[0]
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(s, indent=1) + "\n")
    for m in s["members"]:
        print(f"member {m['member']}: c = {m['c_min_Pa'] / 1e3:g}-{m['c_max_Pa'] / 1e3:g} kPa, draw {m['cohesion_seed']}: "
              f"first break {m['first_break_h']} h, broken {100 * m['broken_fraction_end']:.1f} % at the end, "
              f"{m['floes_end']} floes; bottom arch {'fails at ' + str(m['arch_fail_h']) + ' h' if m['arch_fails'] else 'holds'}"
              f" ({m['area_through_exit_end_km2']:.0f} km^2 through at the end)")
    if args.figure:
        figure(s, args.figure)
    print(f"wrote {out}" + (f" and {args.figure}" if args.figure else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
