"""Compact, committed summary of a channel run (a few MB), from which ``figures.py`` redraws the
paper's Figs 3-5 without the run's netCDF output:

    python experiments/channel/summarize.py channel_run.nc --out-dir experiments/channel/summary \
        --run-summary channel_summary.json

Writes into ``--out-dir`` (default ``out/channel/summary`` at the repository root, git-ignored;
``experiments/channel/summary`` holds the committed files), named after ``--name`` (default the
run file's stem):

* ``NAME_scene.npz``: the scene once (reference centroids, polygons, areas, fixed mask, bond
  topology; the same format as the Nares scene, ``experiments/nares/snapshots.py``);
* ``NAME_frames.npz``: every frame whose time is a multiple of ``--every`` [s] (default 3600):
  ``time_s [T]``, ``positions [T, N, 2]`` m, ``theta [T, N]`` rad, ``velocity [T, N, 2]`` m/s,
  ``sigma_1``, ``sigma_2 [T, N]`` Pa (tension positive), all float32, and the bond masks packed
  (``bond_intact_packed [T, ceil(B / 8)]``, ``np.packbits`` per frame);
* ``NAME.json``: what made the run (command line, seaice_jax version, parameters, dt, steps, wall
  time and particle-steps/s from the run's ``--summary-json`` if given) and per summarised frame the
  broken bonds, floes, ice area south of the channel exit (y < 80 km) and of the domain (y < 0), the
  area of the ice from north of the exit now south of it (``area_through_exit_km2``: zero while the
  bottom arch holds), and the mean and largest speed of the free ice.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
DEFAULT_OUT = ROOT / "out" / "channel" / "summary"  # git-ignored (/out/)
TIME_TOL_S = 1e-3
#: the channel's exit and the domain's bottom edge [m]: ice area south of each line is "exported"
GATES_Y = {"exit_y80km": 80e3, "bottom_y0": 0.0}


def _nares_snapshots():
    sys.path.insert(0, str(HERE.parent / "nares"))
    import snapshots  # noqa: E402  (the shared compact-scene format)

    return snapshots


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", help="the run's netCDF output")
    ap.add_argument("--every", type=float, default=3600.0, help="keep frames at multiples of this [s] (default 3600)")
    ap.add_argument("--name", default=None, help="file name stem (default: the run file's stem, _mM for a member)")
    ap.add_argument("--member", type=int, default=None, help="the member to summarise, for an ensemble's output")
    ap.add_argument("--run-summary", default=None, help="the run's --summary-json (wall time, steps, rate)")
    ap.add_argument("--out-dir", default=None,
                    help="folder to write into (default out/channel/summary, git-ignored; the committed "
                         "files are experiments/channel/summary, written only when named)")
    return ap


def _name(args) -> str:
    stem = Path(args.run).name.split(".")[0] + ("" if args.member is None else f"_m{args.member}")
    return args.name or stem


def output_paths(args) -> list[Path]:
    d = Path(args.out_dir) if args.out_dir is not None else DEFAULT_OUT
    n = _name(args)
    return [d / f"{n}_scene.npz", d / f"{n}_frames.npz", d / f"{n}.json"]


def frame_row(scene, t, pos, vel, intact) -> dict:
    """Per-frame numbers of ``NAME.json`` (see the module docstring)."""
    from seaice_jax import diagnostics

    free = np.asarray(scene.active, bool) & ~np.asarray(scene.fixed, bool)
    real = np.asarray(scene.bond_active, bool)
    area = np.asarray(scene.area, np.float64)
    speed = np.hypot(vel[:, 0], vel[:, 1])[free]
    labels = diagnostics.floe_labels(scene, intact, include_fixed=False)[1][free]
    row = {"time_h": round(t / 3600.0, 6), "broken_bonds": int((real & ~intact).sum()),
           "floes": int(np.unique(labels[labels >= 0]).size),
           "mean_speed_m_s": float(speed.mean()), "max_speed_m_s": float(speed.max())}
    for k, y in GATES_Y.items():
        row[f"area_south_of_{k}_km2"] = float(area[free & (pos[:, 1] < y)].sum() / 1e6)
    row["area_through_exit_km2"] = arch_crossing_km2(scene, pos)
    return row


def arch_crossing_km2(scene, pos) -> float:
    """Ice area [km^2] that started north of the channel's exit (reference y > 80 km: channel, funnel
    and basin) and is now south of it: zero while the bottom arch holds (the outlet's own ice, which
    starts south of the exit, does not count)."""
    free = np.asarray(scene.active, bool) & ~np.asarray(scene.fixed, bool)
    y_exit = GATES_Y["exit_y80km"]
    moved = free & (np.asarray(scene.x_ref)[:, 1] > y_exit) & (np.asarray(pos)[:, 1] < y_exit)
    return float(np.asarray(scene.area, np.float64)[moved].sum() / 1e6)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if not args.every > 0:
        raise SystemExit(f"summarize: --every = {args.every!r} must be positive")
    from seaice_jax.io import read_trajectory

    snaps = _nares_snapshots()
    tr = read_trajectory(args.run, member=args.member)
    sc = tr.scene.to_numpy()
    keep = [k for k, t in enumerate(tr.times)
            if abs(t / args.every - round(t / args.every)) * args.every <= TIME_TOL_S]
    if not keep:
        raise SystemExit(f"summarize: {args.run}: no frame at a multiple of --every {args.every:g} s")
    sig = {k: tr.diagnostics.get(k) for k in ("sigma_1", "sigma_2")}
    if any(v is None for v in sig.values()):
        raise SystemExit(f"summarize: {args.run}: no sigma_1 / sigma_2 frames (a run without fracture?)")
    scene_p, frames_p, json_p = output_paths(args)
    snaps.write_scene_npz(scene_p, sc, name="channel")
    f32 = lambda a: np.asarray(a, np.float32)  # noqa: E731
    np.savez_compressed(
        frames_p, time_s=tr.times[keep], positions=f32(tr.positions[keep]), theta=f32(tr.angles[keep]),
        velocity=f32(tr.velocities[keep]), sigma_1=f32(sig["sigma_1"][keep]), sigma_2=f32(sig["sigma_2"][keep]),
        bond_intact_packed=np.stack([np.packbits(tr.bond_intact[k]) for k in keep]),
        n_bonds=np.int64(tr.bond_intact.shape[1]), fingerprint=np.array(snaps.scene_fingerprint(sc)))
    attrs = tr.stats.get("attributes", {})
    meta = {"run_file": Path(args.run).name, "member": args.member, "history": str(attrs.get("history", "")),
            "source": str(attrs.get("source", "")), "params": {k: float(v) for k, v in tr.params.items()},
            "fracture_mode": tr.config.get("fracture_mode"), "particles": int(np.asarray(sc.active).sum()), "free_particles": int((np.asarray(sc.active) & ~np.asarray(sc.fixed)).sum()),
            "bonds": int(np.asarray(sc.bond_active).sum()), "frames_kept_every_s": args.every,
            "scene_fingerprint": snaps.scene_fingerprint(sc)}
    if args.run_summary:
        meta["run_summary"] = json.loads(Path(args.run_summary).read_text())
    meta["frames"] = [frame_row(sc, float(tr.times[k]), tr.positions[k], tr.velocities[k], tr.bond_intact[k])
                      for k in keep]
    json_p.write_text(json.dumps(meta, indent=1) + "\n")
    size = sum(p.stat().st_size for p in (scene_p, frames_p, json_p))
    print(f"wrote {scene_p.parent}: {len(keep)} frames of {meta['particles']} particles, {size / 1e6:.2f} MB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
