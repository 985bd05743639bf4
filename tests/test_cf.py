"""The output's CF metadata: xarray decodes it, the IOOS compliance checker (``cf:1.11``) passes it,
positions carry the scene's CRS, and the readers still read files of the older layout (``units = "s"``)."""

import json
import shutil
import sys

import netCDF4
import numpy as np
import pytest

import seaice_jax as sj
from seaice_jax import io
from seaice_jax.errors import ConfigError

CF_SUITE = "cf:1.11"


@pytest.fixture(scope="module")
def run_file(tmp_path_factory):
    """A real (tiny) run's output, the scene in EPSG:3413 (the scene and forcing of test_io)."""
    scene = sj.sheet(nx=5, ny=3, spacing=1000.0, wall="east").with_provenance(crs="EPSG:3413")
    forcing = sj.Forcing(wind=sj.forcing.ramp(20.0, 0.0, 3600.0))
    out = tmp_path_factory.mktemp("cf") / "run.nc"
    traj = sj.run(scene, sj.Params(), forcing, duration=1800.0, output_interval=300.0, out=out, progress=False,
                  metadata={"command_line": "pytest"})
    return out, traj


def _frames(scene, nt, members=None):
    """Host frames of the layout ``driver.run`` streams (kinematics, diagnostics, restart fields and
    contact history), without running anything: every kind of variable the writer makes."""
    s = scene.to_numpy()
    n, nb, c = s.n_particles, s.n_bonds, 4
    lead = (nt,) if members is None else (nt, members)
    rng = np.random.default_rng(0)
    t = np.arange(nt) * 300.0
    tt = t if members is None else np.repeat(t[:, None], members, 1)
    intact = np.broadcast_to(s.bond_active, lead + (nb,)).copy()
    intact[-1, ..., 0] = False
    f = {"time": tt, "step": (tt / 0.5).astype(np.int64), "u": rng.normal(0, 1.0, lead + (n, 2)),
         "theta": np.zeros(lead + (n,)), "vel": np.full(lead + (n, 2), 0.01), "omega": np.zeros(lead + (n,)),
         "bond_intact": intact, "damage": np.zeros(lead + (n,), np.int32),
         "n_intact": intact.sum(-1).astype(np.int32), "floe_id": np.zeros(lead + (n,), np.int32),
         "sigma_1": rng.normal(0, 1e3, lead + (n,)), "sigma_2": rng.normal(0, 1e3, lead + (n,)),
         "restart_u": rng.normal(0, 1.0, lead + (n, 2)), "restart_force": np.zeros(lead + (n, 2)),
         "restart_torque": np.zeros(lead + (n,)), "restart_time0": np.zeros(lead),
         "restart_contact_skin": np.full(lead, 50.0)}
    hist = {"pair_i": np.zeros(lead + (c,), np.int32), "pair_j": np.ones(lead + (c,), np.int32),
            "pair_bond": np.full(lead + (c,), -1, np.int32), "valid": np.ones(lead + (c,), bool),
            "xi": np.full(lead + (c,), 0.1), "ridged": np.zeros(lead + (c,)), "offset": np.zeros(lead + (c,)),
            "was_intact": np.zeros(lead + (c,), bool), "f_n": np.ones(lead + (c,)), "f_t": np.zeros(lead + (c,))}
    f.update({f"restart_contact_{k}": v for k, v in hist.items()})
    return f


def _write(path, scene, nt=3, members=None, meta=None):
    mem = None
    if members:
        mem = {"params": [sj.Params().to_dict()] * members, "varied": {"c_min": [30e3 + k for k in range(members)]},
               "cohesion_u": np.zeros((members, scene.n_particles))}
    w = io.TrajectoryWriter(path, scene, sj.Params().to_dict(), {}, meta, members=mem)
    w.append(_frames(scene, nt, members))
    w.close()
    return path


def _check(path):
    """The IOOS compliance checker's CF suite on ``path``: ``(passed, report dict)``."""
    pytest.importorskip("compliance_checker")
    from compliance_checker.runner import CheckSuite, ComplianceChecker

    CheckSuite().load_all_available_checkers()
    report = path.with_suffix(".cf.json")
    ok, errors = ComplianceChecker.run_checker(str(path), [CF_SUITE], 0, "strict", output_filename=str(report),
                                               output_format="json")
    res = json.loads(report.read_text())[CF_SUITE]
    # a result that scored less than its possible points failed (a passed one may carry a note)
    failed = [(level, p["name"], p["msgs"]) for level in ("high_priorities", "medium_priorities", "low_priorities")
              for p in res[level] if p["value"][0] < p["value"][1]]
    counts = {k: res[k] for k in ("high_count", "medium_count", "low_count")}
    print(path.name, f"compliance-checker {res.get('cc_version')}", CF_SUITE,
          f"{res['scored_points']}/{res['possible_points']} points", counts, failed)
    passed = ok and not errors and not failed and not any(counts.values())
    return passed and res["scored_points"] == res["possible_points"], failed


def test_xarray_decodes_time_and_reads_the_metadata(run_file):
    xr = pytest.importorskip("xarray")
    out, traj = run_file
    with xr.open_dataset(out) as ds:
        assert np.issubdtype(ds["time"].dtype, np.datetime64)
        elapsed = (ds["time"] - ds["time"][0]).values / np.timedelta64(1, "s")
        np.testing.assert_allclose(elapsed, traj.times - traj.times[0])
        assert str(ds["time"].values[0]).startswith("1970-01-01")  # no start date: the placeholder epoch
        assert "placeholder" in ds["time"].attrs["comment"]
        assert ds["time"].attrs["standard_name"] == "time"
        for dim in ("particle", "bond", "vertex"):
            assert dim in ds.coords and ds.sizes[dim] == len(ds[dim])
        assert ds.attrs["Conventions"] == "CF-1.11"
        assert ds["u"].attrs["standard_name"] == "sea_ice_x_velocity"
        assert ds["v"].attrs["standard_name"] == "sea_ice_y_velocity"
        assert ds["x"].attrs["standard_name"] == "projection_x_coordinate"
        assert ds["y"].attrs["grid_mapping"] == "crs" and ds["x_ref"].attrs["grid_mapping"] == "crs"
        assert list(ds["bond_intact"].attrs["flag_values"]) == [0, 1]
        assert ds["bond_intact"].attrs["flag_meanings"] == "broken_or_padding intact"
        for name, var in ds.variables.items():
            assert "units" in var.attrs or "units" in var.encoding or name == "crs", name
            assert "long_name" in var.attrs, name
    with netCDF4.Dataset(out) as ds:
        assert ds["time"].units == "seconds since 1970-01-01 00:00:00"


def test_positions_carry_the_scene_crs(run_file):
    pyproj = pytest.importorskip("pyproj")
    out, _ = run_file
    with netCDF4.Dataset(out) as ds:
        attrs = {k: ds["crs"].getncattr(k) for k in ds["crs"].ncattrs()}
        assert attrs["grid_mapping_name"] == "polar_stereographic"
        assert attrs["latitude_of_projection_origin"] == 90.0  # CF requires it; pyproj leaves it out
    assert pyproj.CRS.from_cf(attrs).equals(pyproj.CRS("EPSG:3413"))


def test_the_cf_checker_passes_a_run_and_a_scene_file(run_file, tmp_path):
    out, traj = run_file
    ok, failed = _check(out)
    assert ok, failed
    scene_file = tmp_path / "scene.nc"
    io.write_scene(scene_file, traj.scene)
    ok, failed = _check(scene_file)
    assert ok, failed


@pytest.mark.slow
def test_the_cf_checker_passes_every_variable_the_writer_makes(tmp_path):
    """Stresses, contact history (a ragged array), restart fields and an ensemble's members."""
    scene = sj.sheet(nx=4, ny=3, spacing=1000.0).with_provenance(crs="EPSG:3413")
    for members in (None, 2):
        ok, failed = _check(_write(tmp_path / f"full{members}.nc", scene, members=members))
        assert ok, failed


def test_an_ensemble_has_a_member_coordinate(tmp_path):
    xr = pytest.importorskip("xarray")
    f = _write(tmp_path / "ens.nc", sj.sheet(nx=4, ny=3, spacing=1000.0), members=3)
    with xr.open_dataset(f) as ds:
        assert list(ds["member"].values) == [0, 1, 2] and "member" in ds.coords
        assert ds["x"].dims == ("time", "member", "particle")
        assert ds["member_c_min"].attrs["units"] == "Pa"
    assert "crs" not in netCDF4.Dataset(f).variables  # no CRS in the provenance: none invented


def test_a_known_start_date_is_the_time_reference(tmp_path):
    xr = pytest.importorskip("xarray")
    scene = sj.sheet(nx=4, ny=3, spacing=1000.0)
    f = _write(tmp_path / "dated.nc", scene, meta={"start_time": "2003-06-26T12:00:00Z"})
    with xr.open_dataset(f) as ds:
        assert str(ds["time"].values[1]).startswith("2003-06-26T12:05:00")
    f = _write(tmp_path / "image.nc", scene.with_provenance(image_date="2003-06-26"))
    with netCDF4.Dataset(f) as ds:
        assert ds["time"].units == "seconds since 2003-06-26 00:00:00"
        assert "image" in ds["time"].comment
    np.testing.assert_array_equal(sj.read_trajectory(f).times, [0.0, 300.0, 600.0])
    with pytest.raises(ConfigError, match="start_time = 'June'"):
        _write(tmp_path / "bad.nc", scene, meta={"start_time": "June"})


def test_files_with_the_old_time_units_still_read(run_file, tmp_path):
    """Files written before the CF time units (``units = "s"``) read as before; so do new ones."""
    out, traj = run_file
    old = tmp_path / "old.nc"
    shutil.copy(out, old)
    with netCDF4.Dataset(old, "a") as ds:
        for name in ("time", "restart_time0"):
            ds[name].units = "s"
            for a in ("calendar", "units_metadata", "standard_name"):
                if a in ds[name].ncattrs():
                    ds[name].delncattr(a)
    for f in (out, old):
        back = sj.read_trajectory(f)
        np.testing.assert_array_equal(back.times, traj.times)
        r = io.read_restart(f, frame=2)
        assert r["frame"]["time"] == pytest.approx(traj.times[2])
        assert r["frame"]["time0"] == pytest.approx(0.0)
        assert r["schedule"]["time"] == pytest.approx(traj.times[2])


def test_a_crs_origin_shifts_the_false_easting(tmp_path):
    pyproj = pytest.importorskip("pyproj")
    stere = "+proj=stere +lat_0=90 +lat_ts=70 +lon_0=-45 +datum=WGS84 +units=m"
    base = sj.sheet(nx=4, ny=3, spacing=1000.0)
    for prov in ({"crs": stere, "crs_origin": "-1000000 -500000"},  # explicit origin
                 {"crs_proj4": stere, "grid_lower_left_projected_m": "-1000000.000 -500000.000"}):  # older Nares files
        f = tmp_path / "scene.nc"
        io.write_scene(f, base.with_provenance(**prov))
        with netCDF4.Dataset(f) as ds:
            attrs = {k: ds["crs"].getncattr(k) for k in ds["crs"].ncattrs()}
            assert ds["x_ref"].grid_mapping == "crs" and ds["x_ref"].standard_name == "projection_x_coordinate"
        to_orig = pyproj.Transformer.from_crs(pyproj.CRS.from_cf(attrs), pyproj.CRS(stere), always_xy=True)
        np.testing.assert_allclose(to_orig.transform(0.0, 0.0), (-1e6, -5e5), atol=1e-3)
        np.testing.assert_allclose(to_orig.transform(1000.0, 2000.0), (-999e3, -498e3), atol=1e-3)
    with pytest.raises(ConfigError, match="not a CRS pyproj accepts"):
        io.write_scene(tmp_path / "bad.nc", base.with_provenance(crs="EPSG:99999999"))


def test_without_pyproj_a_wkt_still_gives_the_grid_mapping(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyproj", None)  # import pyproj raises ImportError
    wkt = 'PROJCS["local",GEOGCS["WGS 84",DATUM["WGS_1984",SPHEROID["WGS 84",6378137,298.257223563]]]]'
    base = sj.sheet(nx=4, ny=3, spacing=1000.0)
    f = tmp_path / "wkt.nc"
    io.write_scene(f, base.with_provenance(crs_wkt=wkt))
    with netCDF4.Dataset(f) as ds:
        assert ds["crs"].crs_wkt == wkt and ds["crs"].spatial_ref == wkt and ds["x_ref"].grid_mapping == "crs"
    io.write_scene(f, base.with_provenance(crs="EPSG:3413"), )
    with netCDF4.Dataset(f) as ds:  # recorded, but no grid mapping to point at without pyproj
        assert ds["crs"].crs_input == "EPSG:3413" and "grid_mapping" not in ds["x_ref"].ncattrs()
