"""From images (and the channel / Nares geometries) to bonded scenes: seaice_jax.scene.pipeline,
channel, coast, and the init sub-command (seaice_jax.cli.init)."""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
import pytest
import shapely

import seaice_jax as sj
from seaice_jax.cli.init import add_init_parser
from seaice_jax.errors import ConfigError, SceneError
from seaice_jax.geometry import convexity_defect, signed_area
from seaice_jax.scene import channel as ch
from seaice_jax.scene import coast
from seaice_jax.scene.build import polygons_of
from seaice_jax.scene.pipeline import build_scene_from_image, reduce_vertices
from _paths import BAFFIN, BAFFIN_LAND, CROP, CROP_LAND, needs_shared

NARES_DIR = Path(__file__).resolve().parents[1] / "seaice_jax" / "data" / "nares"  # shipped with the package


def needs_nares(f):  # the masks ship with the package: a missing mask is a failure, not a skip
    return f


def synthetic_image():
    """RGB image 100 x 120 px: land strip on the west, consolidated ice attached to it with a hole,
    a separate round floe in dark water."""
    h, w = 100, 120
    rr, cc = np.mgrid[0:h, 0:w]
    img = np.full((h, w, 3), 25, np.uint8)  # water
    land = cc < 12
    ice = (cc >= 10) & (cc < 60) & (rr > 10) & (rr < 90)
    ice &= ~(((rr - 50) ** 2 + (cc - 35) ** 2) < 36)  # a polynya (hole)
    floe = ((rr - 40) ** 2 + (cc - 95) ** 2) < 15**2
    img[ice | floe] = 235
    img[land] = (120, 100, 80)
    return img, land


def shared_length(ga, gb, tol):
    """Length [m] of the boundary of ``ga`` within ``tol`` of the boundary of ``gb`` (shapely, buffered):
    an independent measure of the shared edge, blind to round-off below ``tol``."""
    return shapely.length(shapely.intersection(shapely.boundary(ga), shapely.buffer(shapely.boundary(gb), tol,
                                                                                    quad_segs=1)))


def check_bonds(scene, *, missed_at=1e-3):
    """Issue 14: no bond without a shared edge, and no pair sharing an edge longer than ``missed_at``
    mean particle diameters left unbonded (except fixed-fixed pairs).  Returns the counts."""
    s = scene.to_numpy()
    g = np.array([shapely.Polygon(p) for p in polygons_of(scene)])
    d = 2 * np.sqrt(np.mean(s.area[s.active]) / np.pi)
    tol = 1e-6 * d
    bi, bj = s.bond_i[s.bond_active], s.bond_j[s.bond_active]
    lb = shared_length(g[bi], g[bj], tol)
    assert np.all(lb > 0.5e-4 * d), (lb.min(), d)
    a, b = shapely.STRtree(g).query(g, predicate="dwithin", distance=tol)
    k = (a < b) & ~(s.fixed[a] & s.fixed[b])
    a, b = a[k], b[k]
    la = shared_length(g[a], g[b], tol)
    # a wedge (two edges from a common vertex diverging at a tiny angle, e.g. after vertex
    # reduction) is within tol over a length proportional to tol; a shared edge is not
    wedge = shared_length(g[a], g[b], 10 * tol) > 2 * la
    bonded = set(zip(np.minimum(bi, bj).tolist(), np.maximum(bi, bj).tolist()))
    missed = [(i, j, l) for i, j, l, w in zip(a, b, la, wedge) if l > missed_at * d and not w and (i, j) not in bonded]
    assert not missed, missed[:5]
    return {"bonds": len(bi), "shared_min_m": float(lb.min()), "pairs_sharing": int(np.sum(la > missed_at * d))}


def check_scene(scene, ice_area, land=None, pixel=200.0):
    """Invariants 3: convex CCW particles, no overlaps, bonds on shared edges, no fixed-fixed bond."""
    s = scene.to_numpy()
    polys = polygons_of(scene)
    for k, p in enumerate(polys):
        assert signed_area(p) > 0, k
        assert convexity_defect(p) > -1e-9, k
    g = np.array([shapely.Polygon(p) for p in polys])
    tree = shapely.STRtree(g)
    a, b = tree.query(g, predicate="intersects")
    keep = a < b
    overlap = shapely.area(shapely.intersection(g[a[keep]], g[b[keep]])).sum()
    assert overlap < 1e-6 * ice_area, overlap
    bi, bj = s.bond_i[s.bond_active], s.bond_j[s.bond_active]
    assert not np.any(s.fixed[bi] & s.fixed[bj])
    check_bonds(scene)
    return overlap


# ------------------------------------------------------------------------------ pipeline
@pytest.fixture(scope="module")
def synthetic_build():
    img, land = synthetic_image()
    scene, rep = build_scene_from_image(img, 160, landmask=land, pixel_size=200.0, seed=1, lloyd_steps=10)
    return img, land, scene, rep


def test_synthetic_scene_invariants(synthetic_build):
    img, land, scene, rep = synthetic_build
    overlap = check_scene(scene, rep["ice_area_m2"])
    print(f"\nsynthetic: {rep['n_ice']} ice ({rep['n_ice_edge']} edge) + {rep['n_fixed']} fixed, "
          f"{rep['n_bonds']} bonds, "
          f"overlap {overlap:.2e} m^2, captured {rep['captured_fraction']:.4f}, CV {rep['area_cv_interior']:.2e}")
    assert rep["n_fixed"] > 0 and rep["n_ice"] > 100
    assert rep["area_cv_interior"] < 0.1
    # fixed particles are the cells along the land; ice particles are off the land
    landg = shapely.box(0, 0, 12 * 200.0, 100 * 200.0)
    s = scene.to_numpy()
    polys = polygons_of(scene)
    for k, p in enumerate(polys):
        inter = shapely.Polygon(p).intersection(landg).area
        if s.fixed[k]:
            assert inter > 0
        else:
            assert inter < 1e-6 * s.area[k]
    # the round floe is separate: its particles are not bonded to the consolidated ice
    floe = shapely.Point(95.5 * 200, (100 - 40.5) * 200).buffer(15 * 200 + 1)
    in_floe = shapely.contains_xy(floe, s.x_ref[:, 0], s.x_ref[:, 1])
    bi, bj = s.bond_i[s.bond_active], s.bond_j[s.bond_active]
    assert in_floe.sum() > 5
    assert not np.any(in_floe[bi] != in_floe[bj])


def test_synthetic_deterministic(synthetic_build):
    img, land, scene, rep = synthetic_build
    again, _ = build_scene_from_image(img, 160, landmask=land, pixel_size=200.0, seed=1, lloyd_steps=10)
    a, b = scene.to_numpy(), again.to_numpy()
    for f in ("x_ref", "vertices", "n_vertices", "area", "second_moment", "third_moment", "fixed", "cohesion_u",
              "bond_i", "bond_j", "bond_d0", "bond_L0"):
        assert np.asarray(getattr(a, f)).tobytes() == np.asarray(getattr(b, f)).tobytes(), f
    assert a.provenance == b.provenance
    other, _ = build_scene_from_image(img, 160, landmask=land, pixel_size=200.0, seed=2, lloyd_steps=10)
    assert other.to_numpy().x_ref.shape != a.x_ref.shape or not np.array_equal(other.to_numpy().x_ref, a.x_ref)


@pytest.mark.slow  # 12-27 s (issue 15 item 3: the default run was 10 min 28 s alone at 82b5016)
def test_crop_scene_with_figure(tmp_path):
    fig = tmp_path / "fig2.png"
    scene, rep = build_scene_from_image(CROP, 200, landmask=CROP_LAND, pixel_size=250.0, seed=0, lloyd_steps=8,
                                        figure=fig)
    check_scene(scene, rep["ice_area_m2"])
    print(f"\ncrop: threshold {rep['mask']['threshold']:.4f}, ice fraction {rep['mask']['ice_fraction']:.4f}, "
          f"{rep['n_ice']} ice + {rep['n_fixed']} fixed, captured {rep['captured_fraction']:.4f}")
    assert fig.is_file() and fig.stat().st_size > 10_000
    assert rep["n_fixed"] > 0
    # the default edge rule (match_area) keeps edge hulls only up to the ice area the mask leaves
    # to the ice particles: on this 160 px crop 109 of the 200 cells are edge cells
    assert 0.65 < rep["captured_fraction"] <= 1.0
    assert 0.85 < rep["captured_fraction_with_fixed"] <= 1.0
    assert rep["ice_area_m2"] == pytest.approx(rep["mask"]["ice_pixels"] * 250.0**2)


def test_fsd_target_in_pipeline():
    m = np.zeros((80, 80), bool)
    m[4:76, 4:76] = True
    scene, rep = build_scene_from_image(m, 200, pixel_size=500.0, seed=0, lloyd_steps=6,
                                        targets=("powerlaw", 1.8, 10.0), clean=False)
    fit = rep["fsd_fit"]
    print("\nFSD fit:", json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in fit.items()}))
    assert fit["per_cell_rel_error_max"] < 1e-3
    assert fit["ks_ice_areas"] < 0.05
    assert abs(fit["exponent_fit_ice_areas"] - 1.8) < 0.15


def test_layout_check_accepts_cells_that_share_an_edge_and_refuses_a_real_overlap():
    """Two Voronoi cells of ``sj.sheet(6, 5, seed=3)`` (15 and 20) share an edge whose end points
    differ by 1e-13 m.  GEOS 3.14's floating overlay gave their whole first cell (4.5e6 m^2, 1 km
    "deep") as the intersection, so the layout check refused a tessellation that touches exactly;
    the snap-rounded overlay of ``check_layout`` gives 0.  The same cell moved 100 m into the
    other is still refused (100 m against a limit of 12 m)."""
    sheet = sj.sheet(6, 5, spacing=2000.0, seed=3)
    polys = polygons_of(sheet)
    sj.scene_from_polygons(polys, fixed=sheet.fixed, bonds="none")  # touching cells: accepted
    sj.scene_from_polygons(polys, fixed=sheet.fixed)  # and bonded across their shared edges
    moved = [p + np.array([100.0, 0.0]) if k == 15 else p for k, p in enumerate(polys)]
    with pytest.raises(SceneError, match="polygons 15 and 20 overlap"):
        sj.scene_from_polygons(moved, fixed=sheet.fixed, bonds="none")


def test_reduce_vertices_keeps_convex_subset():
    t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    circle = np.column_stack([np.cos(t), np.sin(t)]) * 100.0
    r = reduce_vertices(circle, 10)
    assert len(r) == 10
    assert shapely.Polygon(circle).buffer(1e-9).contains(shapely.Polygon(r))
    assert convexity_defect(r) > -1e-12


# ------------------------------------------------------------------------------ bad input
def test_bad_inputs(tmp_path):
    img, land = synthetic_image()
    with pytest.raises(SceneError, match="no ice"):
        build_scene_from_image(np.full((50, 50), 10, np.uint8), 10)
    bad = tmp_path / "bad.tif"
    bad.write_bytes(b"\x00" * 64)
    with pytest.raises(ConfigError, match="unreadable"):
        build_scene_from_image(bad, 10)
    with pytest.raises(SceneError, match="differs from the image"):
        build_scene_from_image(img, 10, landmask=np.zeros((10, 10), bool))
    tiny = np.zeros((10, 10), bool)
    tiny[2:7, 2:8] = True  # 30 ice pixels
    with pytest.raises(SceneError, match="more than the 30 ice pixels"):
        build_scene_from_image(tiny, 31, clean=False)
    with pytest.raises(ConfigError, match="pixel_size"):
        build_scene_from_image(img, 10, pixel_size=-1.0)
    with pytest.raises(ConfigError, match="n_particles"):
        build_scene_from_image(img, 0)


def _cli(argv):
    ap = argparse.ArgumentParser(prog="seaice-jax")
    sub = ap.add_subparsers(dest="command", required=True)
    add_init_parser(sub)
    args = ap.parse_args(["init", *argv])
    return args.func(args)


def test_cli_errors_write_nothing(tmp_path, capsys):
    out = tmp_path / "o" / "scene.nc"
    fig = tmp_path / "o" / "fig.png"
    bad = tmp_path / "bad.jpg"
    bad.write_bytes(b"garbage")
    dark = tmp_path / "dark.png"
    import cv2

    cv2.imwrite(str(dark), np.full((40, 40), 8, np.uint8))
    cases = [
        [str(bad), "--particles", "10", "--out", str(out), "--figure", str(fig)],
        [str(dark), "--particles", "10", "--out", str(out), "--figure", str(fig)],
        [str(CROP), "--particles", "10", "--landmask", str(dark), "--out", str(out), "--figure", str(fig)],
        [str(CROP), "--particles", "100000", "--out", str(out), "--figure", str(fig)],
        ["--particles", "10", "--out", str(out)],
        [str(CROP), "--particles", "10", "--fsd", "zipf:2", "--out", str(out)],
    ]
    for argv in cases:
        assert _cli(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.startswith("seaice-jax init: error: "), err
        assert not out.exists() and not fig.exists()
        assert not out.parent.exists() or os.listdir(out.parent) == [], os.listdir(out.parent)


def test_cli_image_scene_loads_and_runs(tmp_path):
    out = tmp_path / "scene.nc"
    fig = tmp_path / "fig.png"
    rep = tmp_path / "report.json"
    assert _cli([str(CROP), "--particles", "120", "--landmask", str(CROP_LAND), "--pixel-size", "250",
                 "--seed", "3", "--lloyd-steps", "5", "--out", str(out), "--figure", str(fig), "--report", str(rep),
                 "-q"]) == 0
    assert fig.is_file() and rep.is_file()
    r = json.loads(rep.read_text())
    assert r["n_particles"] == r["n_ice"] + r["n_fixed"]
    scene = sj.read_scene(out)
    assert scene.n_active == r["n_particles"] and scene.n_active_bonds == r["n_bonds"]
    assert scene.provenance_dict["seed"] == "3"
    assert np.array_equal(scene.to_numpy().fixed.sum(), r["n_fixed"])
    # determinism through the files: a second build with the same inputs and seed, byte for byte
    out2 = tmp_path / "scene2.nc"
    assert _cli([str(CROP), "--particles", "120", "--landmask", str(CROP_LAND), "--pixel-size", "250",
                 "--seed", "3", "--lloyd-steps", "5", "--out", str(out2), "-q"]) == 0
    import netCDF4

    with netCDF4.Dataset(out) as a, netCDF4.Dataset(out2) as b:
        assert set(a.variables) == set(b.variables)
        for k in a.variables:
            assert np.asarray(a[k][:]).tobytes() == np.asarray(b[k][:]).tobytes(), k


def run_a_few_steps(scene):
    """Requirement 5: a scene file loads into the run (a few steps at the automatic timestep)."""
    tr = sj.run(scene, sj.Params(), ch.recommended_forcing(), duration=2.0, output_interval=1.0, progress=False)
    s = scene.to_numpy()
    pos = np.asarray(tr.positions[-1])
    assert tr.stats["steps"] >= 3
    assert np.all(np.isfinite(pos))
    assert np.all(pos[s.fixed] == s.x_ref[s.fixed])
    return tr


# ------------------------------------------------------------------------------ channel
def test_channel_geometry_matches_physics_md():
    ice, walls, box = ch.channel_geometry()
    assert box == (0.0, 0.0, 140e3, 240e3)
    # basin 120 x 80, funnel (120 + 40) / 2 x 40, channel 40 x 40, outlet (40 + 120) / 2 x 80 [km^2]
    assert ice.area == pytest.approx((9600 + 3200 + 1600 + 6400) * 1e6)
    for (x, y), inside in [((10.5e3, 200e3), True), ((9.5e3, 200e3), False), ((50.5e3, 100e3), True),
                           ((49.5e3, 100e3), False), ((10 + 30.5, 130), True), ((10 + 29.5, 130), False),
                           ((10 + 20.5, 40), True), ((10 + 19.5, 40), False)]:
        if x < 1000:  # given in km
            x, y = x * 1e3, y * 1e3
        assert shapely.contains_xy(ice, x, y) == inside, (x, y)
    f = ch.recommended_forcing()
    assert f.wind.kind == "ramp"
    assert np.allclose(f.wind.velocity, [0.0, -22.0]) and float(f.wind.ramp_time) == 24 * 3600


@pytest.mark.slow  # 16-36 s; the image scene from the CLI stays (issue 15 item 3: the default run was 10 min 28 s alone at 82b5016)
def test_small_channel_from_cli_loads_and_runs(tmp_path):
    out = tmp_path / "channel.nc"
    assert _cli(["--scene", "channel", "--scale", "0.1", "--particles", "220", "--lloyd-steps", "8",
                 "--out", str(out), "-q"]) == 0
    scene = sj.read_scene(out)
    assert scene.provenance_dict["scene"] == "channel"
    run_a_few_steps(scene)
    # the committed run configurations parse (with this small scene standing in for the real one)
    import shutil

    from seaice_jax import runconfig

    exp = Path(__file__).resolve().parents[1] / "experiments"
    for name, hours, wind in (("channel", 36.0, [0.0, -22.0]), ("nares", 72.0, [-11.922, -18.489])):
        d = tmp_path / name
        d.mkdir()
        shutil.copy(exp / name / "config.toml", d / "config.toml")
        shutil.copy(out, d / f"{name}.nc")
        spec = runconfig.load(d / "config.toml")
        assert spec.hours == hours
        assert spec.forcing.wind.kind == "ramp" and float(spec.forcing.wind.ramp_time) == 24 * 3600
        assert np.allclose(spec.forcing.wind.velocity, wind, atol=1e-3)
        assert spec.forcing.ocean.kind == "none"


def test_small_channel_builds():
    scene, rep = ch.channel_scene(220, scale=0.1, lloyd_steps=8)
    check_scene(scene, rep["ice_area_m2"])
    s = scene.to_numpy()
    print(f"\nchannel x0.1: {rep['n_ice']} ice + {rep['n_fixed']} wall particles, CV {rep['area_cv_interior']:.2e}")
    assert rep["n_fixed"] > 20 and rep["n_ice"] > 150
    assert rep["area_cv_interior"] < 0.1
    # wall particles sit along both side walls, none in the open top/bottom middle
    xf = s.x_ref[s.fixed, 0]
    assert (xf < 7e3).any() and (xf > 7e3).any()


# ------------------------------------------------------------------------------ Nares
@needs_nares
def test_nares_committed_masks_and_small_scene():
    d = coast.load_nares()
    meta = d["meta"]
    assert d["land"].shape == d["ice"].shape
    assert not (d["ice"] & d["land"]).any()
    q = meta["outline_quality"]
    assert meta["fit"]["mirrored"] is True
    assert q["ice_on_land_fraction"] < 0.05 and q["outline_within_m"]["2000"] > 0.7
    scene, rep = coast.nares_scene(900, lloyd_steps=4)
    check_scene(scene, rep["ice_area_m2"], pixel=250.0)
    assert rep["n_fixed"] > 50 and rep["n_ice"] > 700
    assert rep["area_cv_interior"] < 0.1


@pytest.mark.slow  # over 30 s on 2 CPU cores: long physics runs (issue 15, item 3)
@needs_shared
def test_baffin_captured_fraction_grows():
    res = []
    for n in (100, 400):
        scene, rep = build_scene_from_image(BAFFIN, n, landmask=BAFFIN_LAND, pixel_size=250.0, seed=0, lloyd_steps=3)
        res.append(rep["captured_fraction"])
        print(f"\nBaffin n={n}: threshold {rep['mask']['threshold']:.4f}, "
              f"ice fraction {rep['mask']['ice_fraction']:.4f}, "
              f"{rep['n_ice']} ice + {rep['n_fixed']} fixed, captured {rep['captured_fraction']:.4f}, "
              f"CV interior {rep['area_cv_interior']:.2e}")
    assert res[1] > res[0] > 0.85


# ------------------------------------------------------------------------------ slow: the full scenes
@pytest.mark.slow
def test_cli_full_channel_and_nares(tmp_path):
    for name in ("channel",) + (("nares",) if (NARES_DIR / "kane_basin.json").is_file() else ()):
        out = tmp_path / f"{name}.nc"
        t = time.perf_counter()
        assert _cli(["--scene", name, "--out", str(out), "--figure", str(tmp_path / f"{name}.png"), "-q"]) == 0
        dt = time.perf_counter() - t
        scene = sj.read_scene(out)
        print(f"\n{name}: {scene.n_free} ice + {scene.n_active - scene.n_free} boundary particles, "
              f"{scene.n_active_bonds} bonds, built in {dt:.1f} s")
        assert dt < 180
        if name == "nares":
            assert 8400 <= scene.n_free <= 9000
        print(f"{name} bonds: {check_bonds(scene)}")  # issue 14: every bond on a shared edge, none missed
        run_a_few_steps(scene)


@pytest.mark.slow
@needs_shared
def test_baffin_captured_fraction_sweep(tmp_path):
    last = 0.0
    for n in (250, 1000, 4000):
        scene, rep = build_scene_from_image(BAFFIN, n, landmask=BAFFIN_LAND, pixel_size=250.0, seed=0,
                                            figure=tmp_path / f"baffin_{n}.png")
        print(f"\nBaffin n={n}: captured {rep['captured_fraction']:.4f}")
        assert rep["captured_fraction"] > last
        last = rep["captured_fraction"]
