"""Compact summary of the Nares 72 h run from its output parts (a run resumed from restart points
writes one netCDF file per part): per frame the time, broken bonds, floes (connected components of
intact bonds among the free particles, single particles included) and the mean and largest speed.

    python experiments/nares/summarize_run.py nares_run.nc nares_run_part2.nc nares_run_part3.nc \
        --out experiments/nares/nares_run_summary.json   # without --out: print only

Frames that two parts share (a part starts with the frame its predecessor ended on) are counted once.
``--merge`` keeps the frames already in ``--out`` (parts summarised in an earlier session, whose
netCDF files are gone) and adds the new parts' frames.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("parts", nargs="+", help="the run's netCDF outputs, in order")
    ap.add_argument("--out", default=None,
                    help="summary JSON to write (default: print only; the committed one is "
                         "experiments/nares/nares_run_summary.json, written only when named)")
    ap.add_argument("--merge", action="store_true", help="keep the frames already in --out")
    return ap


def output_paths(args) -> list[Path]:
    """Every file a run with these arguments writes (none without --out)."""
    return [Path(args.out)] if args.out is not None else []


def main(argv=None):
    ap = build_parser()
    args = ap.parse_args(argv)
    from seaice_jax.io import read_trajectory

    rows, seen = [], set()
    if args.merge and args.out is None:
        ap.error("--merge needs --out (the summary to add to)")
    if args.merge and Path(args.out).is_file():
        rows = json.loads(Path(args.out).read_text())["frames"]
        seen = {round(r["time_h"] * 3600.0, 3) for r in rows}
    for path in args.parts:
        tr = read_trajectory(path)
        free = np.asarray(tr.scene.active, bool) & ~np.asarray(tr.scene.fixed, bool)
        real_bonds = np.asarray(tr.scene.bond_active, bool)
        floe = tr.diagnostics.get("floe_id")
        for k in range(tr.n_frames):
            t = round(float(tr.times[k]), 3)
            if t in seen:
                continue
            seen.add(t)
            speed = np.hypot(*tr.velocities[k][free].T)
            ids = floe[k][free] if floe is not None else None
            rows.append({"time_h": t / 3600.0, "broken_bonds": int(np.sum(real_bonds & ~tr.bond_intact[k])),
                         "floes": int(len(np.unique(ids[ids >= 0]))) if ids is not None else None,
                         "mean_speed_m_s": float(speed.mean()), "max_speed_m_s": float(speed.max()),
                         "file": str(path)})
    rows.sort(key=lambda r: r["time_h"])
    if args.out is not None:
        Path(args.out).write_text(json.dumps({"frames": rows}, indent=1))
    for r in rows:
        print(f"{r['time_h']:6.2f} h  broken {r['broken_bonds']:6d}  floes {r['floes']}  mean speed "
              f"{r['mean_speed_m_s']:.3g} m/s  max {r['max_speed_m_s']:.3g} m/s")


if __name__ == "__main__":
    main()
