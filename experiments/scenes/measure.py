"""Measure how faithful the built scenes are to their images and coasts (issue 14).

    python experiments/scenes/measure.py [--out DIR] [--only baffin,greenland,nares,channel]

Writes ``DIR/measure.json`` (default ``/tmp/scenes_measure``; nothing is written under
``experiments/``) with, per scene:

* bonds: count, shortest bonded edge, pairs the exact-intersection rule (before issue 14) misses on
  the same polygons, bonds without a shared edge, unbonded pairs sharing an edge (independent
  shapely check with a 1e-6 D buffer), polygons that the old ``np.allclose`` closing-vertex test
  would have cut;
* Baffin 2000 cells and Greenland Sea 500 cells: ice area and IoU against the image's raw Otsu
  mask for the three edge rules (``threshold`` = the rule before issue 14, ``match_area`` =
  default, ``paper``), from one quantization per image; floe counts with ``keep_floes_apart``
  off / on;
* Nares (9,280 cells): GSHHG distance of every fixed particle (needs the ``geo`` extra);
* Lloyd steps, final RMS / largest seed moves, whether it converged.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import shapely

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
MODIS = ROOT.parent / "shared" / "data" / "modis"
BAFFIN = MODIS / "baffin_bay-200km-20060704.250m.aqua.truecolor.tiff"
GREENLAND = MODIS / "greenland_sea-50km-20180712.250m.aqua.truecolor.tiff"

from seaice_jax.scene import coast, fidelity  # noqa: E402
from seaice_jax.scene import image as I  # noqa: E402
from seaice_jax.scene.bonding import shared_edge_lengths  # noqa: E402
from seaice_jax.scene.build import polygons_of, scene_from_polygons  # noqa: E402
from seaice_jax.scene.channel import channel_scene  # noqa: E402
from seaice_jax.scene.classify import particles_from_cells  # noqa: E402
from seaice_jax.scene.quantize import mask_to_geometry, quantize  # noqa: E402


def bond_audit(scene) -> dict:
    s = scene.to_numpy()
    polys = polygons_of(scene)
    g = np.array([shapely.Polygon(p) for p in polys])
    d = 2 * np.sqrt(np.mean(s.area[s.active]) / np.pi)
    tol = 1e-6 * d
    bi, bj = s.bond_i[s.bond_active], s.bond_j[s.bond_active]
    exact = shapely.length(shapely.intersection(shapely.boundary(g[bi]), shapely.boundary(g[bj])))
    buf = lambda a, b: shapely.length(shapely.intersection(shapely.boundary(g[a]),  # noqa: E731
                                                           shapely.buffer(shapely.boundary(g[b]), tol, quad_segs=1)))
    lb = buf(bi, bj)
    a, b = shapely.STRtree(g).query(g, predicate="dwithin", distance=tol)
    k = (a < b) & ~(s.fixed[a] & s.fixed[b])
    la = buf(a[k], b[k])
    tol10 = 10 * tol
    la10 = shapely.length(shapely.intersection(shapely.boundary(g[a[k]]),
                                               shapely.buffer(shapely.boundary(g[b[k]]), tol10, quad_segs=1)))
    wedge = la10 > 2 * la  # edges from a common vertex diverging at a tiny angle: no shared edge
    bonded = set(zip(np.minimum(bi, bj).tolist(), np.maximum(bi, bj).tolist()))
    sharing = [(i, j) for i, j, ln, w in zip(a[k], b[k], la, wedge) if ln > 1e-3 * d and not w]
    wedges = [(i, j) for i, j, ln, w in zip(a[k], b[k], la, wedge) if ln > 1e-3 * d and w]
    lens = shared_edge_lengths(polys, np.column_stack([bi, bj]), tol)
    old_cut = sum(1 for p in polys if np.allclose(p[0], p[-1]))
    return {"bonds": int(len(bi)), "mean_diameter_m": float(d), "shortest_bonded_edge_m": float(lens.min()),
            "missed_by_exact_intersection": int(np.sum(exact <= 1e-6 * d)),
            "missed_by_exact_intersection_over_100m": int(np.sum((exact <= 1e-6 * d) & (lens > 100.0))),
            "bonds_without_shared_edge": int(np.sum(lb <= 0.5e-4 * d)),
            "unbonded_pairs_sharing_over_1e-3D": int(sum((i, j) not in bonded for i, j in sharing)),
            "unbonded_wedge_contacts_over_1e-3D": int(sum((i, j) not in bonded for i, j in wedges)),
            "polygons_cut_by_old_allclose_test": int(old_cut)}


def lloyd(info) -> dict:
    return {k: info[k] for k in ("lloyd_steps", "lloyd_max_steps", "lloyd_tol", "lloyd_converged",
                                 "lloyd_rms_move_over_radius", "lloyd_max_move_over_radius", "seconds")}


def image_rules(path, n, seed=0) -> dict:
    img = I.as_array(path)
    land_path = str(path).replace("truecolor", "landmask")
    ice, land, info = I.ice_mask(img, landmask=land_path)
    raw, _, _ = I.ice_mask(img, landmask=land_path, clean=False)
    s = 250.0
    h, w = ice.shape
    box = (0.0, 0.0, w * s, h * s)
    land_g = mask_to_geometry(land, s) if land.any() else None
    t = time.perf_counter()
    with warnings.catch_warnings(record=True) as wl:
        warnings.simplefilter("always")
        q = quantize(mask_to_geometry(ice, s), n, box=box, seed=seed)
    out = {"n_cells": n, "otsu_threshold": info["threshold"], "lloyd": lloyd(q.info),
           "lloyd_warnings": [str(x.message) for x in wl], "quantize_s": time.perf_counter() - t, "rules": {}}
    grey = I.to_grey(img)
    lab = {m: I.ice_regions(raw, grey, method=m) for m in ("mask", "floes")}
    out["ice_regions"] = {m: v[1] for m, v in lab.items()}
    for rule, kw in (("threshold", {}), ("match_area", {}), ("paper", {}),
                     ("match_area+floes_apart_mask", {"keep_floes_apart": True, "region_labels": lab["mask"][0]}),
                     ("match_area+floes_apart_floes", {"keep_floes_apart": True, "region_labels": lab["floes"][0]})):
        cl = particles_from_cells(q, land=land_g, edge_rule=rule.split("+")[0], ice_area_target=raw.sum() * s * s, **kw)
        scene = scene_from_polygons(cl["polygons"], fixed=cl["fixed"], bonds=cl["bonds"])
        r = {"n_ice": int((~cl["fixed"]).sum()), "n_fixed": int(cl["fixed"].sum()), "n_bonds": int(len(cl["bonds"])),
             "floes": fidelity.floe_count(scene), "floes_ge_5_particles": fidelity.floe_count(scene, min_particles=5),
             "edge": cl["edge_info"]}
        if "+" not in rule:
            r["vs_raw_otsu"] = fidelity.mask_agreement(cl["polygons"], cl["fixed"], raw, land, pixel_size=s)
            r["vs_clean_mask"] = fidelity.mask_agreement(cl["polygons"], cl["fixed"], ice, land, pixel_size=s)
            r["bond_audit"] = bond_audit(scene)
        out["rules"][rule] = r
        print(f"  {Path(path).name[:14]} {rule}: {json.dumps(r.get('vs_raw_otsu', {}), default=float)} "
              f"floes {r['floes']}", flush=True)
    cell_px = ice.sum() / n
    out["mask_components"] = {"all": fidelity.mask_components(raw), "clean": fidelity.mask_components(ice),
                              "clean_ge_1_cell": fidelity.mask_components(ice, min_pixels=int(cell_px)),
                              "clean_ge_5_cells": fidelity.mask_components(ice, min_pixels=int(5 * cell_px))}
    return out


def nares(out_dir: Path) -> dict:
    from seaice_jax.io import write_scene

    t = time.perf_counter()
    with warnings.catch_warnings(record=True) as wl:
        warnings.simplefilter("always")
        scene, rep = coast.nares_scene()
    dt = time.perf_counter() - t
    write_scene(out_dir / "nares_new.nc", scene)
    prov = dict(scene.provenance)
    s = scene.to_numpy()
    polys = polygons_of(scene)
    fx = [p for p, f in zip(polys, s.fixed[s.active]) if f]
    d = coast.load_nares()
    res = {"build_s": dt, "n_ice": rep["n_ice"], "n_fixed": rep["n_fixed"], "n_bonds": rep["n_bonds"],
           "lloyd": lloyd(rep["quantize"]), "lloyd_warnings": [str(x.message) for x in wl],
           "bond_audit": bond_audit(scene), "crs": prov.get("crs")}
    dm = fidelity.land_distance(fx, d["land"], pixel_size=250.0)
    res["fixed_mask_land_distance_m"] = {"max": float(dm.max()), "over_500": int(np.sum(dm > 500)),
                                         "over_1000": int(np.sum(dm > 1000))}
    try:
        dg = fidelity.gshhg_distance(fx, prov["crs"])
        far = np.argsort(-dg)[:5]
        res["fixed_gshhg_distance_m"] = {"max": float(dg.max()), "median": float(np.median(dg)),
                                         "over_250": int(np.sum(dg > 250)), "over_500": int(np.sum(dg > 500)),
                                         "over_1000": int(np.sum(dg > 1000)),
                                         "largest": [[float(dg[k]), float(dm[k])] for k in far]}
    except Exception as e:  # the geo extra missing
        res["fixed_gshhg_distance_m"] = f"not measured: {e}"
    return res


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="/tmp/scenes_measure")
    ap.add_argument("--only", default="greenland,baffin,channel,nares")
    return ap


def output_paths(a) -> list[Path]:
    """Every file a run with these arguments writes: the JSON record (and the Nares scene built)."""
    out = Path(a.out)
    return [out / "measure.json"] + ([out / "nares_new.nc"] if "nares" in a.only.split(",") else [])


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    res = {}
    path = out / "measure.json"
    if path.is_file():
        res = json.loads(path.read_text())
    for name in a.only.split(","):
        t = time.perf_counter()
        print(name, flush=True)
        if name == "greenland":
            res[name] = image_rules(GREENLAND, 500)
        elif name == "baffin":
            res[name] = image_rules(BAFFIN, 2000)
        elif name == "channel":
            with warnings.catch_warnings(record=True) as wl:
                warnings.simplefilter("always")
                sc, rep = channel_scene()
            res[name] = {"n_ice": rep["n_ice"], "n_fixed": rep["n_fixed"], "lloyd": lloyd(rep["quantize"]),
                         "lloyd_warnings": [str(x.message) for x in wl], "bond_audit": bond_audit(sc)}
        elif name == "nares":
            res[name] = nares(out)
        res[name]["wall_s"] = time.perf_counter() - t
        path.write_text(json.dumps(res, indent=1, default=float) + "\n")
        print(json.dumps(res[name], indent=1, default=float)[:3000], flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
