"""Recreate the scene file of the committed Nares run, to continue it from its restart point.

The 72 h run began before f97b97d (issue 14) on the scene that ``seaice-jax init --scene nares`` built
then: 8,691 ice + 589 fixed particles, 26,527 bonds.  A checkpoint holds the state, the grown Config and
the schedule, not the scene, so ``seaice-jax run ... --resume CKPT`` needs that scene as ``nares.nc``;
today's builder makes another one (8,703 + 572).  This script:

1. builds the scene with the builder of ``--builder-commit`` (default 6a4e7c2, the parent of f97b97d),
   checked out into a temporary git worktree and run with its own package (about 30 s);
2. takes the reference centroids (float64, exact), fixed and active masks and the bond list in the run's
   order from the committed ``snapshots/nares_scene.npz`` (written from the run's own output), so that
   the checkpoint's bond mask and contact history index the same bonds; the bond vectors follow from
   those centroids as the builder computes them (``d0 = x_j - x_i``);
3. checks the result against the committed scene fingerprint (centroids, masks, bond topology) and
   writes ``--out`` (default ``experiments/nares/nares.nc``).

Why not the rebuilt scene as it comes: measured 2026-12-23 on this 2-core machine, the rebuild differs
from the run's scene by at most 5.9e-7 m in the centroids and by 8 of 26,527 bonds (near-degenerate
shared edges after the 30 Lloyd steps, at float64 round-off), which shifts the index of every later
bond in the sorted list.  The polygons' body-frame vertices and moments are the rebuild's (area within
1.2e-11 relative of the run's), so the continued run is the same run to round-off, not bit for bit.

    python experiments/nares/restore_run_scene.py            # then seaice-jax run ... --resume ...
"""

from __future__ import annotations

import argparse
import dataclasses
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(HERE))
from snapshots import scene_fingerprint  # noqa: E402


def build_with(commit: str, out: Path) -> None:
    """Run ``seaice-jax init --scene nares`` as of ``commit`` (a temporary worktree) into ``out``."""
    with tempfile.TemporaryDirectory() as tmp:
        wt = Path(tmp) / "builder"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-f", str(wt), commit], check=True,
                       capture_output=True)
        try:
            env = {**__import__("os").environ, "PYTHONPATH": str(wt)}
            subprocess.run([sys.executable, "-m", "seaice_jax.cli", "init", "--scene", "nares", "--out", str(out)],
                           check=True, cwd=wt, env=env)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(wt)], check=False)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--builder-commit", default="6a4e7c2", help="commit whose scene builder made the run's scene")
    p.add_argument("--reference", default=str(HERE / "snapshots" / "nares_scene.npz"),
                   help="the run's scene, compactly (snapshots.py)")
    p.add_argument("--out", default=str(HERE / "nares.nc"), help="the scene file to write (git-ignored)")
    p.add_argument("--overwrite", action="store_true")
    return p


def output_paths(args) -> list[Path]:
    return [Path(args.out)]


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    out = Path(a.out)
    if out.exists() and not a.overwrite:
        raise SystemExit(f"restore_run_scene: --out {str(out)!r} exists (give --overwrite to replace it)")
    from seaice_jax import io

    with np.load(a.reference) as z:
        ref = {k: z[k] for k in z.files}
    with tempfile.TemporaryDirectory() as tmp:
        built_path = Path(tmp) / "built.nc"
        build_with(a.builder_commit, built_path)
        built = io.read_scene(built_path).to_numpy()
    if built.n_particles != len(ref["x_ref"]) or len(built.bond_i) != len(ref["bond_i"]):
        raise SystemExit(f"restore_run_scene: the builder of {a.builder_commit} made {built.n_particles} particles "
                         f"and {len(built.bond_i)} bonds, the run's scene has {len(ref['x_ref'])} and {len(ref['bond_i'])}")
    x = ref["x_ref"].astype(np.float64)
    bi, bj = ref["bond_i"].astype(np.int32), ref["bond_j"].astype(np.int32)
    d0 = x[bj] - x[bi]
    moved = float(np.abs(x - built.x_ref).max())
    key = lambda i, j: set(map(tuple, np.sort(np.stack([i, j], 1), 1)))  # noqa: E731
    differ = len(key(bi, bj) ^ key(np.asarray(built.bond_i), np.asarray(built.bond_j))) // 2
    scene = dataclasses.replace(built, x_ref=x, fixed=ref["fixed"].astype(bool), active=ref["active"].astype(bool),
                                bond_i=bi, bond_j=bj, bond_active=ref["bond_active"].astype(bool),
                                bond_d0=d0, bond_L0=np.linalg.norm(d0, axis=1))
    fp, want = scene_fingerprint(scene), str(ref["fingerprint"])
    if fp != want:
        raise SystemExit(f"restore_run_scene: fingerprint {fp} is not the run's {want}")
    io.write_scene(out, scene)
    print(f"wrote {out}: the run's scene (fingerprint {fp}); the rebuild's centroids were within {moved:.2g} m, "
          f"{differ} of its {len(bi)} bonds were other pairs (replaced by the run's)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
