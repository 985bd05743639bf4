"""Uniaxial tension and compression of a bonded rectangular specimen, non-local vs local failure.

Run:  .venv/bin/python experiments/specimen/specimen.py [--quick] [--out-dir DIR]

A Voronoi specimen (jittered square grid of seeds clipped to a W x H rectangle) is held by two
grips -- the cells touching its left and right edges, fixed, moving apart (tension) or together
(compression) at a constant speed -- with free top and bottom edges.  Fracture on, contact off
(the contact law is a separate issue; after failure in compression the pieces may overlap, so
only the failure itself is measured).  For each run it records

* the effective stress: the grip force (the bond forces on the grip cells, both grips averaged)
  divided by the specimen height and the ice thickness, against the nominal strain (grip
  separation change / initial separation);
* the effective failure stress (the peak of that curve) and the strain there;
* the crack: the broken bonds that separate the final pieces (their two ends in different
  floes); its orientation is the principal axis of their mid-points, as an angle to the load axis
  (90 deg = perpendicular to the load);
* the number of fragments (connected components of intact bonds; grips included) at the end.

Writes results.json (results_quick.json with --quick) and six PNG figures into --out-dir (default
./specimen_out in the current directory); ``--out-dir experiments/specimen`` regenerates the committed ones.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import seaice_jax as sj
from seaice_jax import bonds, diagnostics, fracture
from seaice_jax.scene.sheet import voronoi_cells_in_box
from seaice_jax.step import make_context

HERE = Path(__file__).resolve().parent


def _dedupe(poly, tol):
    """Drop repeated consecutive vertices (box clipping creates them where a Voronoi vertex lies on
    the box edge; ``geometry.clean_polygon`` before commit 7cb62c8 dropped both copies)."""
    keep = [k for k in range(len(poly)) if np.linalg.norm(poly[k] - poly[k - 1]) > tol]
    return poly[keep]


def build_specimen(nx=24, ny=12, spacing=1000.0, jitter=0.3, seed=1, cohesion_seed=0):
    """Voronoi specimen ``nx spacing`` by ``ny spacing``; grips = cells touching x = 0 / x = W."""
    rng = np.random.default_rng(seed)
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    seeds = np.stack([(ix.ravel() + 0.5) * spacing, (iy.ravel() + 0.5) * spacing], 1)
    seeds = seeds + (rng.random(seeds.shape) - 0.5) * jitter * spacing
    W, H = nx * spacing, ny * spacing
    cells = [_dedupe(c, 1e-9 * spacing) for c in voronoi_cells_in_box(seeds, (0.0, 0.0, W, H))]
    left = np.array([c[:, 0].min() < 1e-6 * spacing for c in cells])
    right = np.array([c[:, 0].max() > W - 1e-6 * spacing for c in cells])
    scene = sj.scene_from_polygons(cells, fixed=left | right, cohesion_seed=cohesion_seed,
                                   provenance={"scene": "specimen", "specimen": f"nx={nx} ny={ny} spacing={spacing}"})
    return scene, left, right, W, H


def grip_stress_series(scene, params, traj, left, right, H):
    """Effective stress [Pa] (tension +) at every frame from the bond forces on the grips."""
    dtype = jnp.float64
    d_s, d_p = scene.astype(dtype), params.astype(dtype)
    cfg = sj.Config.for_scene(scene, None, fracture=False, contact=False)
    ctx = make_context(cfg, d_p, d_s, sj.Forcing().astype(dtype))
    x_ref = np.asarray(scene.x_ref)
    bi, bj = np.asarray(scene.bond_i), np.asarray(scene.bond_j)

    @jax.jit
    def loads(u, th, v, om):
        return bonds.beam_loads(ctx.beam, d_s, u, th, v, om)["force_i"]

    out = []
    for k in range(traj.n_frames):
        f = np.asarray(loads(jnp.asarray(traj.positions[k] - x_ref), jnp.asarray(traj.angles[k]),
                             jnp.asarray(traj.velocities[k]), jnp.asarray(traj.spins[k])))
        f = f * traj.bond_intact[k][:, None]
        on_r = np.zeros(2)
        on_l = np.zeros(2)
        for grip, acc in ((right, on_r), (left, on_l)):
            gi, gj = grip[bi], grip[bj]
            acc += f[gi & ~gj].sum(0) - f[gj & ~gi].sum(0)
        # external load holding each grip = minus the bond force on it; tension: right pulled +x
        out.append(0.5 * (-on_r[0] + on_l[0]) / (H * float(params.thickness)))
    return np.array(out)


def crack_geometry(scene, positions, bond_intact):
    """Mid-points of the broken bonds that separate floes, and the orientation [deg] of their
    principal axis to the x (load) axis (90 = perpendicular to the load); None if no crack."""
    n, lab = diagnostics.floe_labels(scene, bond_intact)
    bi, bj = np.asarray(scene.bond_i), np.asarray(scene.bond_j)
    real = np.asarray(scene.bond_active, bool)
    sep = real & ~bond_intact & (lab[bi] != lab[bj])
    if sep.sum() < 2:
        return None, None
    mid = 0.5 * (positions[bi[sep]] + positions[bj[sep]])
    c = mid - mid.mean(0)
    w, v = np.linalg.eigh(c.T @ c)
    axis = v[:, -1]
    ang = math.degrees(math.atan2(abs(axis[1]), abs(axis[0])))
    return mid, ang


def crack_line_angle(scene, positions, bond_intact):
    """Angle [deg] to the load (x) axis of the principal axis of the mid-points of all broken bonds
    (90 = a crack line perpendicular to the load); None if fewer than two are broken."""
    br = np.asarray(scene.bond_active, bool) & ~np.asarray(bond_intact, bool)
    if br.sum() < 2:
        return None
    bi, bj = np.asarray(scene.bond_i), np.asarray(scene.bond_j)
    mid = 0.5 * (positions[bi[br]] + positions[bj[br]])
    c = mid - mid.mean(0)
    axis = np.linalg.eigh(c.T @ c)[1][:, -1]
    return float(math.degrees(math.atan2(abs(axis[1]), abs(axis[0]))))


def broken_bond_fabric(scene, bond_intact):
    """Dominant direction of the broken bonds (the largest eigenvector of sum n n^T over their unit
    reference chords) as an angle [deg] to the load (x) axis, and the anisotropy
    (l1 - l2) / (l1 + l2) in [0, 1].  A tensile crack across the load breaks bonds along the load
    (angle near 0); an axial splitting crack along the load breaks bonds across it (near 90)."""
    br = np.asarray(scene.bond_active, bool) & ~np.asarray(bond_intact, bool)
    if not br.any():
        return None, None
    d = np.asarray(scene.bond_d0)[br]
    n = d / np.linalg.norm(d, axis=1, keepdims=True)
    w, v = np.linalg.eigh(n.T @ n)
    axis = v[:, -1]
    return float(math.degrees(math.atan2(abs(axis[1]), abs(axis[0])))), float((w[1] - w[0]) / (w[1] + w[0]))


def run_case(scene, left, right, W, H, *, load, mode, strain_rate, max_strain, params, n_out=120):
    """One loading run; returns a dict of results and the trajectory."""
    sign = 1.0 if load == "tension" else -1.0
    v = 0.5 * strain_rate * W  # each grip, m/s
    bv = np.zeros((scene.n_particles, 2))
    bv[right, 0] = sign * v
    bv[left, 0] = -sign * v
    forcing = sj.Forcing(boundary_velocity=bv)
    cfg = sj.Config.for_scene(scene, forcing, fracture=True, contact=False, fracture_mode=mode)
    duration = max_strain / strain_rate
    t0 = time.perf_counter()
    traj = sj.run(scene, params, forcing, duration=duration, config=cfg, output_interval=duration / n_out,
                  progress=False)
    wall = time.perf_counter() - t0
    stress = grip_stress_series(scene, params, traj, left, right, H)
    strain = sign * strain_rate * traj.times  # nominal strain, tension +
    real = np.asarray(scene.bond_active, bool)
    broken = (real[None] & ~traj.bond_intact).sum(1)
    k_pk = int(np.argmax(sign * stress))
    first_break = int(np.argmax(broken > 0)) if broken[-1] > 0 else None
    mid, ang = crack_geometry(scene, traj.positions[-1], traj.bond_intact[-1])
    # the failure event: the first frame after the peak where the load has dropped below 20 %
    after = np.flatnonzero((np.arange(traj.n_frames) > k_pk) & (sign * stress < 0.2 * sign * stress[k_pk]))
    k_ev = int(after[0]) if len(after) else traj.n_frames - 1
    dom, aniso = broken_bond_fabric(scene, traj.bond_intact[k_ev])
    line = crack_line_angle(scene, traj.positions[k_ev], traj.bond_intact[k_ev])
    res = {
        "load": load, "mode": mode, "strain_rate_per_s": strain_rate, "grip_speed_m_per_s": v,
        "dt_s": traj.stats["dt"], "steps": traj.stats["steps"], "wall_s": wall,
        "peak_stress_Pa": float(stress[k_pk]), "strain_at_peak": float(strain[k_pk]),
        "modulus_Pa": float(np.polyfit(strain[1:max(3, k_pk // 2)], stress[1:max(3, k_pk // 2)], 1)[0]),
        "first_break_strain": None if first_break is None else float(strain[first_break]),
        "bonds_broken_final": int(broken[-1]), "n_bonds": int(real.sum()),
        "fragments_final": diagnostics.n_fragments(scene, traj.bond_intact[-1]),
        "fragments_final_min2": diagnostics.n_fragments(scene, traj.bond_intact[-1], min_particles=2),
        "crack_angle_deg": ang,
        "event_strain": float(strain[k_ev]),
        "bonds_broken_event": int(broken[k_ev]),
        "fragments_event": diagnostics.n_fragments(scene, traj.bond_intact[k_ev]),
        "fragments_event_min2": diagnostics.n_fragments(scene, traj.bond_intact[k_ev], min_particles=2),
        "crack_line_angle_to_load_deg_event": line,
        "broken_bond_dominant_angle_to_load_deg_event": dom,
        "broken_bond_anisotropy_event": aniso,
        "any_nan": bool(not (np.all(np.isfinite(traj.positions)) and np.all(np.isfinite(traj.diagnostics["sigma_1"])))),
    }
    return res, traj, stress, strain


def plot_case(scene, traj, stress, strain, res, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection, PolyCollection

    fig, ax = plt.subplots(1, 2, figsize=(12, 4), gridspec_kw={"width_ratios": [1, 2]})
    s = -1 if res["load"] == "compression" else 1
    ax[0].plot(s * strain * 1e3, s * stress / 1e3, "k-")
    ax[0].set_xlabel(f"nominal {res['load']} strain [1e-3]")
    ax[0].set_ylabel(f"effective {res['load']} stress [kPa]")
    ax[0].set_title(f"{res['load']}, {res['mode']}: peak {abs(res['peak_stress_Pa']) / 1e3:.1f} kPa")
    k = traj.n_frames - 1
    n, lab = diagnostics.floe_labels(scene, traj.bond_intact[k])
    polys = []
    sc = scene.to_numpy()
    for p in range(sc.n_particles):
        m = int(sc.n_vertices[p])
        th = traj.angles[k, p]
        R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
        polys.append(sc.vertices[p, :m] @ R.T + traj.positions[k, p])
    cmap = plt.get_cmap("tab20")
    pc = PolyCollection(polys, facecolors=[cmap(l % 20) for l in lab], edgecolors="k", linewidths=0.2)
    ax[1].add_collection(pc)
    bi, bj = sc.bond_i, sc.bond_j
    br = sc.bond_active & ~traj.bond_intact[k]
    seg = np.stack([traj.positions[k, bi[br]], traj.positions[k, bj[br]]], 1)
    ax[1].add_collection(LineCollection(seg, colors="r", linewidths=1.0))
    ax[1].autoscale()
    ax[1].set_aspect("equal")
    ang = res["crack_angle_deg"]
    ax[1].set_title(f"end: {res['fragments_final']} fragments, {res['bonds_broken_final']} broken bonds (red)"
                    + (f", crack at {ang:.0f} deg to load" if ang is not None else ""))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


DEFAULT_OUT = "specimen_out"


def parse_args(argv=None) -> argparse.Namespace:
    """The command line; ``out_dir`` is resolved (default ``./specimen_out`` in the *current*
    directory: the committed figures next to this script are rewritten only when asked for, with
    ``--out-dir experiments/specimen``)."""
    ap = argparse.ArgumentParser(description="Uniaxial tension and compression of a bonded specimen.")
    ap.add_argument("--quick", action="store_true", help="smaller specimen (for a smoke run)")
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--out-dir", "--out", dest="out_dir", default=DEFAULT_OUT,
                    help="folder for the figures and results JSON (default: ./specimen_out; "
                         "--out-dir experiments/specimen regenerates the committed ones)")
    a = ap.parse_args(argv)
    a.out_dir = Path(a.out_dir).resolve()
    return a


def outputs(a: argparse.Namespace) -> list[Path]:
    """Every file a run with these arguments writes."""
    files = [a.out_dir / ("results_quick.json" if a.quick else "results.json")]
    if not a.no_plots:
        files += [a.out_dir / f"{tag}_{mode}.png" for tag in ("tension", "compression", "tension_fast")
                  for mode in ("nonlocal", "local")]
    return files


def main(argv=None):
    jax.config.update("jax_enable_x64", True)  # the application chooses (the library never does)
    a = parse_args(argv)
    out_dir = a.out_dir
    if out_dir.exists() and not out_dir.is_dir():
        sys.exit(f"specimen.py: --out-dir {str(out_dir)!r} is a file, not a folder")
    out_dir.mkdir(parents=True, exist_ok=True)
    nx, ny = (12, 6) if a.quick else (24, 12)
    params = sj.Params()
    scene, left, right, W, H = build_specimen(nx, ny)
    print(f"specimen {nx} x {ny} cells ({W / 1e3:g} x {H / 1e3:g} km), {scene.n_active} particles, "
          f"{scene.n_active_bonds} bonds; grips {left.sum()} + {right.sum()} cells", file=sys.stderr)
    c = np.asarray(fracture.cohesion(params, scene))
    q, sc_ = fracture.coulomb_constants(c, params)
    results = {"specimen": {"nx": nx, "ny": ny, "W_m": W, "H_m": H, "n_particles": scene.n_active,
                            "n_bonds": scene.n_active_bonds},
               "particle_envelope": {
                   "uniaxial_compressive_strength_Pa(sigma_c, min/mean/max)": [float(sc_.min()), float(sc_.mean()), float(sc_.max())],
                   "uniaxial_tensile_strength_Pa(sigma_c/q, min/mean/max)": [float((sc_ / q).min()), float((sc_ / q).mean()), float((sc_ / q).max())]},
               "runs": []}
    # (load, strain rate [1/s], final strain, tag): quasi-static tension pulled on until the pieces
    # are apart, quasi-static compression, and a fast ("dynamic") tension
    cases = [("tension", 1e-7, 1e-2, "tension"), ("compression", 1e-7, 3e-3, "compression"),
             ("tension", 2e-6, 3e-3, "tension_fast")]
    for load, rate, emax, tag in cases:
        for mode in ("nonlocal", "local"):
            n_out = int(min(1000, round(emax / 1e-5)))  # a frame every 1e-5 of strain (~1 kPa)
            res, traj, stress, strain = run_case(scene, left, right, W, H, load=load, mode=mode, strain_rate=rate,
                                                 max_strain=emax, params=params, n_out=n_out)
            res["case"] = tag
            print(json.dumps(res), file=sys.stderr)
            results["runs"].append(res)
            if not a.no_plots:
                plot_case(scene, traj, stress, strain, res, out_dir / f"{tag}_{mode}.png")
    (out_dir / ("results_quick.json" if a.quick else "results.json")).write_text(json.dumps(results, indent=2))
    return results


if __name__ == "__main__":
    main()
