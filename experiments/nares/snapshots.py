"""Compact snapshots of the Nares run and a per-frame table (damage, floes, export), from its
netCDF output parts, so that the figures (``figures.py``) regenerate from small committed files.

    python experiments/nares/snapshots.py nares_run_part4.nc nares_run_part5.nc ... --hours 24,36,48,72
    python experiments/nares/snapshots.py PARTS... --hours 24,36 --out-dir experiments/nares/snapshots --merge
    python experiments/nares/snapshots.py nares_ensemble.nc --member 0 --out-dir experiments/nares/snapshots_c32-48

Writes into ``--out-dir`` (default ``out/nares/snapshots`` at the repository root, git-ignored;
``experiments/nares/snapshots`` holds the committed ones):

* ``nares_XXh.npz`` for each requested hour that is a frame of the parts (times must match to
  1 ms): positions float32 ``[N, 2]`` m, theta float32 ``[N]`` rad, the bond mask packed
  (``np.packbits``), the floe label of every particle (``diagnostics.floe_labels``, fixed particles
  left out: ``-1``), the time, the cohesion range and the scene's fingerprint;
* ``nares_scene.npz``: the run's scene once (reference centroids, polygons, areas, fixed mask, bond
  topology; :func:`read_scene_npz`), since the scene file ``nares.nc`` is not committed;
* ``nares_frames.json``: per frame of the parts, the time, broken bonds, floes (all, single
  particles, several particles), the largest floe, and the ice mass exported through the gate
  (:data:`GATE`, :func:`exported_mass`).  ``--merge`` keeps the frames already in the table (parts
  summarised earlier whose netCDF files are gone).

The gate (:data:`GATE`): the straight line from A = (40.5, 30.5) km, the south-east tip of the
island at the western foot of the initial southern arch, to B = (78.5, 3.5) km on the eastern shore
of Smith Sound, both on land in the shipped GSHHG mask; it passes 0.99 km south of the nearest
free-ice centroid at t = 0 (at (73.7, 8.2) km), so no ice starts on its far side.  Its normal,
towards Smith Sound, points at -125.4 deg (the wind blows towards -122.8 deg).  The Smith Sound
side is ``(x - A) . n > 0`` (``diagnostics.exported_area``'s convention) and ``y < 30.5 km`` (south
of A: the line's extension north-west runs through the inlets of Kane Basin's western shore, whose
ice must not count).
"""
from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_OUT = ROOT / "out" / "nares" / "snapshots"  # git-ignored (/out/)
SCENE_NPZ = "nares_scene.npz"
FRAMES_JSON = "nares_frames.json"
TIME_TOL_S = 1e-3  # a requested hour matches a frame whose time is within 1 ms of it

#: the export gate [m, scene coordinates]: A -> B, the Smith Sound side on the right of A -> B
#: (normal ``(dy, -dx) / |AB|``) and below ``y_max`` (see the module docstring)
GATE = {"a": (40.5e3, 30.5e3), "b": (78.5e3, 3.5e3), "y_max": 30.5e3}


def snapshot_name(hour: float) -> str:
    return f"nares_{hour:02.0f}h.npz" if float(hour).is_integer() else f"nares_{hour:g}h.npz"


def parse_hours(text: str) -> list[float]:
    try:
        hours = [float(t) for t in str(text).split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--hours = {text!r}: expected comma-separated hours, e.g. 24,36")
    if not hours or any(not np.isfinite(h) or h < 0 for h in hours):
        raise argparse.ArgumentTypeError(f"--hours = {text!r}: expected non-negative hours")
    return hours


# --------------------------------------------------------------------------------------- the gate
def gate_normal(a, b) -> np.ndarray:
    """Unit normal of the gate ``a -> b`` pointing to its right (downstream): ``(dy, -dx) / |ab|``."""
    d = np.asarray(b, np.float64) - np.asarray(a, np.float64)
    length = float(np.hypot(*d))
    if not length > 0:
        raise ValueError(f"gate: the end points a = {a!r} and b = {b!r} must differ")
    return np.array([d[1], -d[0]]) / length


def downstream(positions, gate=GATE) -> np.ndarray:
    """Whether each centroid is on the gate's far side: ``(x - a) . n > 0`` with ``n`` =
    :func:`gate_normal` (``diagnostics.exported_area``'s convention) and, if ``gate["y_max"]`` is
    not None, ``y < y_max``.  ``positions [..., N, 2]`` m -> ``[..., N]`` bool."""
    x = np.asarray(positions, np.float64)
    side = (x - np.asarray(gate["a"], np.float64)) @ gate_normal(gate["a"], gate["b"]) > 0
    if gate.get("y_max") is not None:
        side &= x[..., 1] < float(gate["y_max"])
    return side


def exported(scene, positions, gate=GATE) -> np.ndarray:
    """Free ice particles (active, not fixed) on the gate's far side at ``positions`` that were on
    its near side in the reference (``scene.x_ref``, t = 0): ``[..., N]`` bool."""
    free = np.asarray(scene.active, bool) & ~np.asarray(scene.fixed, bool)
    return free & downstream(positions, gate) & ~downstream(scene.x_ref, gate)


def exported_mass(scene, positions, rho_h: float, gate=GATE):
    """Cumulative ice mass [kg] exported through the gate: ``rho_i h`` [kg/m^2] times the area of
    the :func:`exported` particles; ``[T]`` for ``positions [T, N, 2]``, a float for one frame."""
    m = rho_h * (exported(scene, positions, gate) * np.asarray(scene.area, np.float64)).sum(axis=-1)
    return float(m) if np.ndim(m) == 0 else m


# ------------------------------------------------------------------------------- floe statistics
def floe_stats(scene, bond_intact) -> dict:
    """Broken bonds and floes of one frame (floes: ``diagnostics.floe_labels`` without the fixed
    particles, as the run's ``floe_id``)."""
    from seaice_jax.diagnostics import floe_areas, floe_labels

    real = np.asarray(scene.bond_active, bool)
    b = np.asarray(bond_intact, bool)
    n, labels = floe_labels(scene, b, include_fixed=False)
    counts = np.bincount(labels[labels >= 0], minlength=n)
    areas = floe_areas(scene, b, include_fixed=False)
    big = int(np.argmax(areas)) if n else -1
    broken = int(np.sum(real & ~b))
    return {"broken_bonds": broken, "broken_fraction": broken / max(int(real.sum()), 1),
            "floes": int(n), "single_particle_floes": int(np.sum(counts == 1)),
            "multi_particle_floes": int(np.sum(counts > 1)),
            "largest_floe_area_km2": float(areas[big] / 1e6) if n else 0.0,
            "largest_floe_particles": int(counts[big]) if n else 0,
            "labels": labels}


# ------------------------------------------------------------------------------------ npz files
def scene_fingerprint(scene) -> str:
    """sha256 (first 16 hex digits) of the reference centroids, fixed mask and bond topology."""
    h = hashlib.sha256()
    for a, dt in ((scene.x_ref, np.float64), (scene.fixed, np.bool_), (scene.active, np.bool_),
                  (scene.bond_i, np.int64), (scene.bond_j, np.int64), (scene.bond_active, np.bool_)):
        h.update(np.ascontiguousarray(np.asarray(a, dt)).tobytes())
    return h.hexdigest()[:16]


def write_scene_npz(path, scene, name: str = "nares") -> Path:
    """The scene, compactly: reference centroids (float64), areas, masks, the polygons' real
    vertices (float32, ragged: ``vertices_flat`` and ``n_vertices``) and the bond topology."""
    s = scene.to_numpy() if hasattr(scene, "to_numpy") else scene
    nv = np.asarray(s.n_vertices, np.int64)
    verts = np.asarray(s.vertices)
    flat = np.concatenate([verts[k, :nv[k]] for k in range(len(nv))]).astype(np.float32)
    idx = np.uint16 if len(nv) < 2**16 else np.int32
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(
        path, x_ref=np.asarray(s.x_ref, np.float64), area=np.asarray(s.area, np.float64),
        active=np.asarray(s.active, bool), fixed=np.asarray(s.fixed, bool), n_vertices=nv.astype(np.uint8),
        vertices_flat=flat, bond_i=np.asarray(s.bond_i).astype(idx), bond_j=np.asarray(s.bond_j).astype(idx),
        bond_active=np.asarray(s.bond_active, bool), fingerprint=np.array(scene_fingerprint(s)),
        name=np.array(name))
    return path


class SceneNpz:
    """The scene of :func:`write_scene_npz` read back: the attributes ``seaice_jax.diagnostics`` and
    ``seaice_jax.plots.world_polygons`` use (``x_ref``, ``area``, ``active``, ``fixed``,
    ``vertices [N, V, 2]`` padded with the last vertex, ``n_vertices``, ``bond_*``)."""

    def __init__(self, path):
        with np.load(path) as z:
            self.x_ref = z["x_ref"]
            self.area = z["area"]
            self.active = z["active"]
            self.fixed = z["fixed"]
            self.n_vertices = z["n_vertices"].astype(np.int64)
            self.bond_i = z["bond_i"].astype(np.int64)
            self.bond_j = z["bond_j"].astype(np.int64)
            self.bond_active = z["bond_active"]
            self.fingerprint = str(z["fingerprint"])
            self.name = str(z["name"])
            flat = z["vertices_flat"].astype(np.float64)
        n, v = len(self.area), int(self.n_vertices.max())
        start = np.concatenate([[0], np.cumsum(self.n_vertices)[:-1]])
        k = np.minimum(np.arange(v)[None, :], self.n_vertices[:, None] - 1)  # pad: repeat the last vertex
        self.vertices = flat[start[:, None] + k]
        self.n_particles = n
        self.provenance = (("scene", self.name),)

    def to_numpy(self):
        return self


def read_scene_npz(path) -> SceneNpz:
    return SceneNpz(path)


def write_snapshot(path, *, time_s, positions, theta, bond_intact, labels, fingerprint="",
                   c_min=np.nan, c_max=np.nan, rho_h=np.nan, source="") -> Path:
    """One frame, compactly (see the module docstring); read back with :func:`read_snapshot`."""
    b = np.asarray(bond_intact, bool)
    lab = np.asarray(labels)
    lab_t = np.int16 if lab.size == 0 or lab.max(initial=0) < 2**15 else np.int32
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(
        path, time_s=np.float64(time_s), positions=np.asarray(positions, np.float32),
        theta=np.asarray(theta, np.float32), bond_intact_packed=np.packbits(b), n_bonds=np.int64(b.size),
        floe_labels=lab.astype(lab_t), fingerprint=np.array(fingerprint), c_min=np.float64(c_min),
        c_max=np.float64(c_max), rho_h=np.float64(rho_h), source=np.array(str(source)))
    return path


def read_snapshot(path) -> dict:
    """A snapshot as a dict: ``time_s``, ``positions [N, 2]``, ``theta``, ``bond_intact [B]`` bool,
    ``floe_labels`` int64, ``fingerprint``, ``c_min``, ``c_max`` [Pa], ``rho_h`` [kg/m^2], ``source``."""
    with np.load(path) as z:
        n = int(z["n_bonds"])
        return {"time_s": float(z["time_s"]), "positions": z["positions"].astype(np.float64),
                "theta": z["theta"].astype(np.float64),
                "bond_intact": np.unpackbits(z["bond_intact_packed"], count=n).astype(bool),
                "floe_labels": z["floe_labels"].astype(np.int64), "fingerprint": str(z["fingerprint"]),
                "c_min": float(z["c_min"]), "c_max": float(z["c_max"]), "rho_h": float(z["rho_h"]),
                "source": str(z["source"])}


# ------------------------------------------------------------------------------------------ CLI
def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("parts", nargs="+", help="the run's netCDF outputs (any order)")
    ap.add_argument("--hours", type=parse_hours, default=parse_hours("24,36,48,72"),
                    help="snapshot times [h], comma-separated (default 24,36,48,72); hours that are no "
                         "frame of the parts are reported and skipped")
    ap.add_argument("--out-dir", default=None,
                    help="folder to write into (default out/nares/snapshots, git-ignored; the committed "
                         "files are experiments/nares/snapshots, written only when named)")
    ap.add_argument("--merge", action="store_true", help="keep the frames already in the folder's table")
    ap.add_argument("--member", type=int, default=None,
                    help="for an ensemble's output (experiments/nares/ensemble.toml): the member to read; "
                         "give each member its own --out-dir")
    return ap


def out_dir(args) -> Path:
    return Path(args.out_dir) if args.out_dir is not None else DEFAULT_OUT


def output_paths(args) -> list[Path]:
    """Every file a run with these arguments may write (a snapshot only where its hour is a frame)."""
    d = out_dir(args)
    return [d / SCENE_NPZ, d / FRAMES_JSON] + [d / snapshot_name(h) for h in args.hours]


def main(argv=None):
    ap = build_parser()
    args = ap.parse_args(argv)
    from seaice_jax.io import read_trajectory

    d = out_dir(args)
    table = d / FRAMES_JSON
    rows, seen = [], set()
    if args.merge and table.is_file():
        rows = json.loads(table.read_text())["frames"]
        seen = {round(r["time_h"] * 3600.0, 3) for r in rows}
    want = {h: None for h in args.hours}
    meta = None
    for path in args.parts:
        tr = read_trajectory(path, member=args.member)
        source = Path(path).name if args.member is None else f"{Path(path).name}:member {args.member}"
        sc = tr.scene.to_numpy()
        fp = scene_fingerprint(sc)
        rho_h = float(tr.params.get("rho_i", 900.0)) * float(tr.params.get("thickness", 1.0))
        c_min, c_max = float(tr.params.get("c_min", np.nan)), float(tr.params.get("c_max", np.nan))
        if meta is None:
            meta = {"fingerprint": fp, "rho_h": rho_h, "c_min": c_min, "c_max": c_max, "scene": sc}
        elif (fp, rho_h, c_min, c_max) != (meta["fingerprint"], meta["rho_h"], meta["c_min"], meta["c_max"]):
            raise SystemExit(f"snapshots: {path}: another scene or parameters than {args.parts[0]}")
        for k in range(tr.n_frames):
            t = float(tr.times[k])
            st = None
            for h in want:
                if want[h] is None and abs(t - 3600.0 * h) <= TIME_TOL_S:
                    st = floe_stats(sc, tr.bond_intact[k])
                    want[h] = write_snapshot(
                        d / snapshot_name(h), time_s=t, positions=tr.positions[k], theta=tr.angles[k],
                        bond_intact=tr.bond_intact[k], labels=st["labels"], fingerprint=fp, c_min=c_min,
                        c_max=c_max, rho_h=rho_h, source=source)
            if round(t, 3) in seen:
                continue
            seen.add(round(t, 3))
            st = st or floe_stats(sc, tr.bond_intact[k])
            ex = exported(sc, tr.positions[k])
            rows.append({"time_h": t / 3600.0, **{k2: v for k2, v in st.items() if k2 != "labels"},
                         "exported_mass_kg": exported_mass(sc, tr.positions[k], rho_h),
                         "exported_particles": int(ex.sum()), "file": source})
    if meta is None:  # pragma: no cover - argparse needs one part
        return
    old = d / SCENE_NPZ
    if old.is_file() and read_scene_npz(old).fingerprint != meta["fingerprint"]:
        raise SystemExit(f"snapshots: {old} holds another scene (fingerprint "
                         f"{read_scene_npz(old).fingerprint}, the parts' is {meta['fingerprint']})")
    write_scene_npz(old, meta["scene"], name="nares")
    rows.sort(key=lambda r: r["time_h"])
    a, b = np.asarray(GATE["a"]), np.asarray(GATE["b"])
    doc = {"scene": "nares", "scene_fingerprint": meta["fingerprint"],
           "cohesion_kPa": [meta["c_min"] / 1e3, meta["c_max"] / 1e3], "rho_i_h_kg_m2": meta["rho_h"],
           "real_bonds": int(np.asarray(meta["scene"].bond_active).sum()),
           "gate": {"a_m": list(GATE["a"]), "b_m": list(GATE["b"]), "y_max_m": GATE["y_max"],
                    "normal": gate_normal(a, b).round(6).tolist(),
                    "rule": "exported: free particle with (x - a) . n > 0 and y < y_max now, not so at t = 0"},
           "floes": "connected components of intact bonds among the free particles (fixed ones left out)",
           "frames": rows}
    table.write_text(json.dumps(doc, indent=1))
    print(f"wrote {table} ({len(rows)} frames) and {old}")
    for h, p in want.items():
        print(f"  {h:g} h: " + (f"{p} ({p.stat().st_size / 1e3:.0f} kB)" if p else "not a frame of these parts"))
    for r in rows:
        print(f"{r['time_h']:6.2f} h  broken {r['broken_bonds']:6d} ({100 * r['broken_fraction']:.1f} %)  floes "
              f"{r['floes']:4d} (single {r['single_particle_floes']:4d})  largest {r['largest_floe_area_km2']:8.0f} km2 "
              f"({r['largest_floe_particles']} particles)  exported {r['exported_mass_kg']:.3e} kg "
              f"({r['exported_particles']} particles)")
    return doc


if __name__ == "__main__":
    main()
