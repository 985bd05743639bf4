"""Scenes faithful to the image and the coast (issue 14): bonds robust to round-off, boundary
particles on the coast, the edge rules against the Otsu area, floes kept apart, georeferencing."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

import seaice_jax as sj
from seaice_jax.scene import coast, fidelity, georef
from seaice_jax.scene import image as I
from seaice_jax.scene.bonding import bond_pairs, shared_edge_lengths
from seaice_jax.scene.build import polygons_of, scene_from_polygons
from seaice_jax.scene.classify import particles_from_cells
from seaice_jax.scene.pipeline import build_scene_from_image
from seaice_jax.scene.quantize import mask_to_geometry, power_diagram, quantize
from _paths import BAFFIN, needs_shared
from test_scene_pipeline import check_bonds

GREENLAND = BAFFIN.parent / "greenland_sea-50km-20180712.250m.aqua.truecolor.tiff"
GREENLAND_LAND = BAFFIN.parent / "greenland_sea-50km-20180712.250m.aqua.landmask.tiff"


# ------------------------------------------------------------------------------ bonds
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bonds_on_power_diagrams_perturbed_by_round_off(seed):
    """Every cell's vertices perturbed independently by 1e-9 of their coordinates (1e-4 m at 1e5 m):
    the shared edges no longer coincide exactly, yet bond_pairs finds exactly the diagram's
    adjacencies with edges above the bond length, and nothing else."""
    rng = np.random.default_rng(seed)
    x0, y0 = 1.0e5, 2.0e5
    box = (x0, y0, x0 + 40e3, y0 + 30e3)
    n = 300
    seeds = rng.uniform(box[:2], box[2:], (n, 2))
    d = power_diagram(seeds, rng.uniform(0.0, 2e5, n), box)
    bx = shapely.box(*box)
    cells = shapely.intersection(d.polygons(), bx)
    keep = [i for i in range(n) if cells[i].geom_type == "Polygon" and cells[i].area > 0]
    polys = {i: np.asarray(cells[i].exterior.coords)[:-1] for i in keep}
    D = 2 * np.sqrt(bx.area / (np.pi * len(keep)))
    min_len = 1e-4 * D
    seg = shapely.intersection(d.edge_lines(), bx)
    ref_len = shapely.length(seg)
    ref = {tuple(e) for e, ln in zip(d.edges.tolist(), ref_len) if ln > 2 * min_len and e[0] in polys and e[1] in polys}
    grey = {tuple(e) for e, ln in zip(d.edges.tolist(), ref_len) if 0.5 * min_len <= ln <= 2 * min_len}
    index = list(polys)
    pert = [polys[i] * (1.0 + 1e-9 * rng.standard_normal(polys[i].shape)) for i in index]
    pairs, lengths = bond_pairs(pert, dist_tol=1e-6 * D, min_length=min_len)
    got = {(index[a], index[b]) for a, b in pairs}
    assert ref - got == set(), sorted(ref - got)[:5]
    assert got - ref - grey == set(), sorted(got - ref - grey)[:5]
    # lengths agree with the diagram's to the perturbation
    lut = dict(zip(map(tuple, d.edges.tolist()), ref_len))
    err = [abs(ln - lut[(index[a], index[b])]) for (a, b), ln in zip(pairs, lengths)]
    assert max(err) < 1e-3
    # the exact intersection of the boundaries (the rule before issue 14) loses most of them
    g = np.array([shapely.Polygon(p) for p in pert])
    exact = shapely.length(shapely.intersection(shapely.boundary(g[pairs[:, 0]]), shapely.boundary(g[pairs[:, 1]])))
    print(f"\nseed {seed}: {len(ref)} shared edges; exact intersection finds {int(np.sum(exact > min_len))}")
    assert np.sum(exact > min_len) < 0.5 * len(ref)


def test_shared_edge_lengths_t_junction_corner_and_gap():
    a = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
    b = np.array([[10.0, 2.0], [14.0, 2.0], [14.0, 6.0], [10.0, 6.0]])  # T-junction along a's right edge
    c = np.array([[10.0, 10.0], [12.0, 10.0], [12.0, 12.0]])             # corner contact only
    e = b + [1e-3, 0.0]                                                  # a 1 mm gap
    L = shared_edge_lengths([a, b, c, e], [(0, 1), (0, 2), (0, 3)], 1e-6)
    assert L[0] == pytest.approx(4.0, abs=1e-12) and L[1] == 0.0 and L[2] == 0.0
    assert shared_edge_lengths([a, e], [(0, 1)], 2e-3)[0] == pytest.approx(4.0)


# ------------------------------------------------------------------------------ Greenland Sea: edge rules, floes
@pytest.fixture(scope="module")
def greenland():
    img = I.as_array(GREENLAND)
    ice, land, _ = I.ice_mask(img, landmask=GREENLAND_LAND)
    raw, _, _ = I.ice_mask(img, landmask=GREENLAND_LAND, clean=False)
    s = 250.0
    q = quantize(mask_to_geometry(ice, s), 500, box=(0.0, 0.0, ice.shape[1] * s, ice.shape[0] * s), seed=0)
    return q, ice, raw, land


@pytest.mark.slow  # over 30 s on 2 CPU cores: long physics runs (issue 15, item 3)
@needs_shared
def test_greenland_edge_rules_against_otsu(greenland):
    q, ice, raw, land = greenland
    assert q.info["lloyd_converged"]
    res = {}
    for rule in ("threshold", "match_area", "paper"):
        cl = particles_from_cells(q, edge_rule=rule, ice_area_target=raw.sum() * 250.0**2)  # as the image builder
        res[rule] = fidelity.mask_agreement(cl["polygons"], cl["fixed"], raw, land, pixel_size=250.0)
        res[rule]["n_fixed"] = int(cl["fixed"].sum())
        check_bonds(scene_from_polygons(cl["polygons"], fixed=cl["fixed"], bonds=cl["bonds"]))
        print(f"\nGreenland 500 {rule}: " + ", ".join(f"{k} {v:.4f}" for k, v in res[rule].items()))
    assert abs(res["match_area"]["ice_rel_error"]) <= 0.02          # the default: within 2 % of Otsu
    assert res["threshold"]["ice_rel_error"] > 0.05                  # the rule before issue 14 overshoots
    # matching the area drops the least-filled hulls: IoU 0.84 against 0.87 (measured, 500 cells)
    assert res["match_area"]["iou_ice"] > 0.8 and res["match_area"]["iou_ice"] > res["threshold"]["iou_ice"] - 0.05
    assert res["paper"]["ice_rel_error"] < -0.2 and res["paper"]["n_fixed"] > 100  # edge cells fixed
    assert res["threshold"]["n_fixed"] == res["match_area"]["n_fixed"] == 0       # no land, free border


@pytest.mark.slow  # 15-44 s with its fixture (issue 15 item 3: the default run was 10 min 28 s alone at 82b5016)
@needs_shared
def test_greenland_floes_kept_apart(greenland):
    q, ice, raw, land = greenland
    grey = I.to_grey(I.as_array(GREENLAND))
    cl_off = particles_from_cells(q)
    floes = {"off": fidelity.floe_count(scene_from_polygons(cl_off["polygons"], bonds=cl_off["bonds"]))}
    for method in ("mask", "floes"):
        labels, info = I.ice_regions(raw, grey, method=method)
        cl_on = particles_from_cells(q, keep_floes_apart=True, region_labels=labels)
        # no bond across two ice regions; every bond within one region kept
        r = cl_on["region"]
        assert np.all(r[cl_on["bonds"][:, 0]] == r[cl_on["bonds"][:, 1]])
        ro = particles_from_cells(q, region_labels=labels)["region"]
        same = ro[cl_off["bonds"][:, 0]] == ro[cl_off["bonds"][:, 1]]
        assert {tuple(p) for p in cl_off["bonds"][same]} == {tuple(p) for p in cl_on["bonds"]}
        sc = scene_from_polygons(cl_on["polygons"], fixed=cl_on["fixed"], bonds=cl_on["bonds"])
        floes[method] = fidelity.floe_count(sc)
        floes[method + ">=5"] = fidelity.floe_count(sc, min_particles=5)
        print(f"\nGreenland 500, regions {method}: {info}")
    print(f"Greenland 500 floes: {floes}")
    assert floes["mask"] >= floes["off"]
    assert floes["floes"] > 3 * floes["off"] and floes["floes>=5"] >= 5


# ------------------------------------------------------------------------------ Nares: boundary particles on the coast
@pytest.fixture(scope="module")
def nares_small():
    return coast.nares_scene(900, lloyd_steps=4)


def _fixed_polygons(scene):
    s = scene.to_numpy()
    return [p for p, f in zip(polygons_of(scene), s.fixed[s.active]) if f]


@pytest.mark.slow  # over 30 s on 2 CPU cores: long physics runs (issue 15, item 3)
def test_nares_fixed_particles_touch_the_land_mask(nares_small):
    scene, rep = nares_small
    d = fidelity.land_distance(_fixed_polygons(scene), coast.load_nares()["land"], pixel_size=250.0)
    print(f"\nNares 900: {len(d)} fixed, distance to mask land max {d.max():.1f} m")
    assert len(d) > 50 and np.all(d <= 1e-6)  # the trimmed polygon overlaps the land (coast_tolerance 0)
    check_bonds(scene)


@pytest.mark.slow  # over 30 s on 2 CPU cores: long physics runs (issue 15, item 3)
def test_nares_fixed_particles_within_1km_of_gshhg(nares_small):
    pytest.importorskip("roaring_landmask")
    pytest.importorskip("pyproj")
    scene, rep = nares_small
    prov = dict(scene.provenance)
    d = fidelity.gshhg_distance(_fixed_polygons(scene), prov["crs"], step=100.0)
    print(f"\nNares 900: GSHHG distance of the fixed particles: max {d.max():.0f} m, median {np.median(d):.0f} m")
    assert np.all(d <= 1000.0)


def test_nares_georeference(nares_small):
    scene, _ = nares_small
    p = dict(scene.provenance)
    g = coast.load_nares()["meta"]["grid"]
    h = coast.load_nares()["land"].shape[0]
    assert p["crs_source"] == coast.KANE_BASIN_PROJ4 and p["image_date"] == coast.NARES_IMAGE_DATE
    gt = [float(v) for v in p["geotransform"].split()]
    assert gt == [g["x_left"], 250.0, 0.0, g["y_top"], 0.0, -250.0]
    assert f"+x_0={-g['x_left']:.6f}".rstrip("0") + " " in p["crs"]
    pyproj = pytest.importorskip("pyproj")
    # a scene point maps to the same place through the scene CRS and through the source CRS + corner
    x, y = 12345.0, 67890.0
    a = pyproj.Transformer.from_crs(pyproj.CRS(p["crs"]), "EPSG:4326", always_xy=True).transform(x, y)
    b = pyproj.Transformer.from_crs(pyproj.CRS(coast.KANE_BASIN_PROJ4), "EPSG:4326", always_xy=True).transform(
        x + g["x_left"], y + g["y_top"] - h * 250.0)
    assert np.allclose(a, b, atol=1e-9)
    assert "crs_wkt" in p


# ------------------------------------------------------------------------------ GeoTIFF georeferencing
@needs_shared
def test_read_geotiff_tags():
    pytest.importorskip("tifffile")
    g = georef.read_geotiff(BAFFIN)
    assert g["crs_source"] == "EPSG:3413" and g["raster_type"] == "area"
    assert g["geotransform"] == (-831466.0, 250.0, 0.0, -2098010.0, 0.0, -250.0)
    assert georef.read_geotiff(BAFFIN.parent / "BeaufortLandfast_MODIS_04_04_2020.jpg") is None
    assert georef.date_from_name(BAFFIN) == "2006-07-04" and georef.date_from_name("a_2006.png") is None


def test_scene_frame_crs_without_and_with_pyproj():
    gt = (-831466.0, 250.0, 0.0, -2098010.0, 0.0, -250.0)
    out = georef.scene_georeference(crs_source="EPSG:3413", geotransform=gt, shape=(800, 800), pixel_size=250.0)
    y_ll = -2098010.0 - 800 * 250.0
    assert "+x_0=831466 " in out["crs"] + " " and "+y_0=2298010 " in out["crs"] + " "
    assert georef.shift_proj4("+proj=stere +lat_0=90 +units=m", 10.5, -2.0) == "+proj=stere +lat_0=90 +units=m +x_0=-10.5 +y_0=2"
    assert out["geotransform"] == "-831466.0 250.0 0.0 -2098010.0 0.0 -250.0"
    with pytest.warns(UserWarning, match="pixel_size"):
        bad = georef.scene_georeference(crs_source="EPSG:3413", geotransform=gt, shape=(800, 800), pixel_size=200.0)
    assert "crs" not in bad and bad["crs_source"] == "EPSG:3413"
    pyproj = pytest.importorskip("pyproj")
    to_ll = pyproj.Transformer.from_crs(pyproj.CRS(out["crs"]), "EPSG:4326", always_xy=True)
    ref = pyproj.Transformer.from_crs("EPSG:3413", "EPSG:4326", always_xy=True)
    for x, y in ((0.0, 0.0), (125.0, 199875.0), (1e5, 5e4)):
        assert np.allclose(to_ll.transform(x, y), ref.transform(x - 831466.0, y + y_ll), atol=1e-9)


@needs_shared
def test_image_scene_records_georeference(tmp_path):
    pytest.importorskip("tifffile")
    with pytest.warns(UserWarning, match="Lloyd did not converge"):
        scene, rep = build_scene_from_image(GREENLAND, 60, landmask=GREENLAND_LAND, lloyd_steps=2)
    p = dict(scene.provenance)
    assert p["crs_source"] == "EPSG:3413" and p["image_date"] == "2018-07-12"
    assert p["geotransform"].split()[0] == "697645.0" and p["origin_m"] == "0 0"
    assert p["lloyd_steps"] == "2" and p["lloyd_converged"] == "no"
    path = tmp_path / "g.nc"
    sj.write_scene(path, scene)
    back = dict(sj.read_scene(path).provenance)
    assert back["crs"] == p["crs"] and back["geotransform"] == p["geotransform"]
    # positions are unchanged by the georeference: the frame still starts at the image's corner
    s = scene.to_numpy()
    assert s.x_ref[s.active].min() > 0 and s.x_ref[s.active].max() < 50e3


# ------------------------------------------------------------------------------ slow: the full scenes
@pytest.mark.slow
@needs_shared
def test_baffin_2000_edge_rule_and_bonds():
    img = I.as_array(BAFFIN)
    land_path = str(BAFFIN).replace("truecolor", "landmask")
    raw, land, _ = I.ice_mask(img, landmask=land_path, clean=False)
    scene, rep = build_scene_from_image(BAFFIN, 2000, landmask=land_path)
    s = scene.to_numpy()
    polys = polygons_of(scene)
    agree = fidelity.mask_agreement(polys, s.fixed[s.active], raw, land, pixel_size=250.0)
    print(f"\nBaffin 2000: {agree}, {check_bonds(scene)}")
    assert abs(agree["ice_rel_error"]) <= 0.02
    assert rep["quantize"]["lloyd_converged"]


@pytest.mark.slow
def test_full_nares_fixed_particles_and_bonds():
    scene, rep = coast.nares_scene()
    print(f"\nNares: {rep['n_ice']} ice + {rep['n_fixed']} fixed, {check_bonds(scene)}")
    d = fidelity.land_distance(_fixed_polygons(scene), coast.load_nares()["land"], pixel_size=250.0)
    assert np.all(d <= 1e-6)
    if pytest.importorskip("roaring_landmask") and pytest.importorskip("pyproj"):
        dg = fidelity.gshhg_distance(_fixed_polygons(scene), dict(scene.provenance)["crs"])
        print(f"GSHHG distance: max {dg.max():.0f} m, > 500 m: {int(np.sum(dg > 500))}")
        assert np.all(dg <= 1000.0)
