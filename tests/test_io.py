"""netCDF output: CF attributes, streaming, read-back, restart; gridded forcing from netCDF."""

import jax.numpy as jnp
import netCDF4
import numpy as np
import pytest

import seaice_jax as sj
from seaice_jax.errors import ConfigError


@pytest.fixture(scope="module")
def small():
    scene = sj.sheet(nx=5, ny=3, spacing=1000.0, wall="east")
    forcing = sj.Forcing(wind=sj.forcing.ramp(20.0, 0.0, 3600.0))
    return scene, forcing


def test_output_roundtrip_and_attributes(small, tmp_path):
    scene, forcing = small
    out = tmp_path / "run.nc"
    traj = sj.run(scene, sj.Params(E_b=6e8), forcing, duration=1800.0, output_interval=300.0, out=out,
                  progress=False, metadata={"command_line": "pytest"})
    back = sj.read_trajectory(out)
    assert back.n_frames == traj.n_frames
    np.testing.assert_array_equal(back.positions, traj.positions)
    np.testing.assert_array_equal(back.velocities, traj.velocities)
    np.testing.assert_array_equal(back.bond_intact, traj.bond_intact)
    np.testing.assert_array_equal(back.diagnostics["damage"], traj.diagnostics["damage"])
    assert back.params["E_b"] == 6e8
    with netCDF4.Dataset(out) as ds:
        assert ds.Conventions == "CF-1.11" and "seaice_jax" in ds.source and "pytest" in ds.history
        for name, var in ds.variables.items():
            assert hasattr(var, "units") and hasattr(var, "long_name"), name
        assert ds["x"].dimensions == ("time", "particle") and ds["bond_intact"].dimensions == ("time", "bond")
        assert ds.param_E_b_units == "Pa"
    s2 = sj.read_scene(out)
    np.testing.assert_array_equal(s2.x_ref, scene.x_ref)
    np.testing.assert_array_equal(s2.bond_i, scene.bond_i)
    assert s2.provenance == scene.provenance


def test_streaming_keeps_memory_flat(small, tmp_path):
    scene, forcing = small
    out = tmp_path / "stream.nc"
    cfg = sj.Config.for_scene(scene, forcing, frames_per_chunk=2)
    traj = sj.run(scene, sj.Params(), forcing, duration=3600.0, output_interval=120.0, out=out, config=cfg,
                  keep_frames=False, progress=False)
    assert traj.n_frames == 2  # only the first and last frame in memory ...
    on_disk = sj.read_trajectory(out)
    assert on_disk.n_frames > 20  # ... every frame on disk
    np.testing.assert_array_equal(on_disk.positions[-1], traj.positions[-1])


def test_restart_from_a_frame_continues_the_run(small, tmp_path):
    scene, forcing = small
    p = sj.Params()
    dt = 0.5
    full = sj.run(scene, p, forcing, duration=1200.0, dt=dt, output_interval=600.0, progress=False)
    sj.run(scene, p, forcing, duration=600.0, dt=dt, output_interval=600.0, out=tmp_path / "a.nc", progress=False)
    sc2, st2 = sj.read_state(tmp_path / "a.nc", frame=-1)
    second = sj.run(sc2, p, forcing, duration=600.0, dt=dt, output_interval=600.0, state=st2, progress=False)
    assert second.times[-1] == pytest.approx(1200.0)
    # the restart re-evaluates the force of the restart frame at its full-step velocity instead of
    # the half-step velocity used inside the run: a damping-force difference of O(dt) for one step
    d = np.abs(second.positions[-1] - full.positions[-1]).max()
    scale = np.abs(full.positions[-1] - full.positions[0]).max()
    print("restart mismatch", d, "of", scale)
    assert d < 1e-6 * scale


def _write_wind(path, u_of, v_of, t=(0.0, 3600.0)):
    x = np.linspace(-5e3, 2e4, 11)
    y = np.linspace(-5e3, 1e4, 7)
    with netCDF4.Dataset(path, "w") as ds:
        ds.createDimension("time", len(t))
        ds.createDimension("y", len(y))
        ds.createDimension("x", len(x))
        ds.createVariable("time", "f8", ("time",))[:] = np.asarray(t) / 3600.0
        ds["time"].units = "hours since 2003-06-28 00:00"
        ds.createVariable("x", "f8", ("x",))[:] = x
        ds.createVariable("y", "f8", ("y",))[:] = y
        X, Y = np.meshgrid(x, y)
        ds.createVariable("u", "f8", ("time", "y", "x"))[:] = np.stack([u_of(X, Y, tt) for tt in t])
        ds.createVariable("v", "f8", ("time", "y", "x"))[:] = np.stack([v_of(X, Y, tt) for tt in t])


def test_gridded_wind_is_interpolated_exactly_for_linear_fields(tmp_path):
    import jax.numpy as jnp

    f = tmp_path / "w.nc"
    _write_wind(f, lambda X, Y, t: 1.0 + 1e-4 * X + t / 3600.0, lambda X, Y, t: -2e-4 * Y)
    field = sj.forcing.from_netcdf(f)
    xy = jnp.asarray([[0.0, 0.0], [1234.0, 567.0], [19e3, 9e3]])
    vel = np.asarray(sj.forcing.velocity_at(field, 1800.0, xy))
    np.testing.assert_allclose(vel[:, 0], 1.0 + 1e-4 * np.asarray(xy[:, 0]) + 0.5, rtol=1e-12)
    np.testing.assert_allclose(vel[:, 1], -2e-4 * np.asarray(xy[:, 1]), rtol=1e-12, atol=1e-15)


@pytest.mark.slow  # 16-36 s, a gridded-wind compile (issue 15 item 3: the default run was 10 min 28 s alone at 82b5016)
def test_uniform_gridded_wind_equals_constant_wind(small, tmp_path):
    scene, _ = small
    f = tmp_path / "w.nc"
    _write_wind(f, lambda X, Y, t: 0 * X + 15.0, lambda X, Y, t: 0 * X - 4.0)
    a = sj.run(scene, sj.Params(), sj.Forcing(wind=sj.forcing.from_netcdf(f)), duration=600.0, dt=0.5, progress=False)
    b = sj.run(scene, sj.Params(), sj.Forcing(wind=sj.forcing.constant(15.0, -4.0)), duration=600.0, dt=0.5,
               progress=False)
    np.testing.assert_allclose(a.positions, b.positions, rtol=0, atol=1e-9)


def test_bad_forcing_files(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        sj.forcing.from_netcdf(tmp_path / "nope.nc")
    bad = tmp_path / "bad.nc"
    bad.write_text("not netcdf")
    with pytest.raises(ConfigError, match="not a readable netCDF"):
        sj.forcing.from_netcdf(bad)
    f = tmp_path / "w.nc"
    _write_wind(f, lambda X, Y, t: 0 * X, lambda X, Y, t: 0 * X)
    with pytest.raises(ConfigError, match="'uu' not found"):
        sj.forcing.from_netcdf(f, u="uu")


def test_an_existing_output_is_never_lost(small, tmp_path):
    """An existing output file is refused before any work (one line naming it), and kept intact;
    ``overwrite=True`` replaces it only when the new run has written its frames; while a run is in
    flight its frames go to a temporary file beside the output, renamed into place at the end."""
    import time

    scene, forcing = small
    out = tmp_path / "run.nc"
    sj.run(scene, sj.Params(), forcing, duration=600.0, output_interval=300.0, out=out, progress=False)
    before = out.read_bytes()
    t0 = time.perf_counter()
    with pytest.raises(ConfigError) as e:
        sj.run(scene, sj.Params(), forcing, duration=1200.0, output_interval=300.0, out=out, progress=False)
    assert "exists" in str(e.value) and str(out) in str(e.value) and "\n" not in str(e.value)
    assert time.perf_counter() - t0 < 5.0  # refused before the timestep estimate and the compile
    assert out.read_bytes() == before
    traj = sj.run(scene, sj.Params(), forcing, duration=1200.0, output_interval=300.0, out=out, progress=False,
                  overwrite=True)
    assert sj.read_trajectory(out).n_frames == traj.n_frames == 5
    assert [p.name for p in tmp_path.iterdir()] == ["run.nc"]  # no temporary file left behind
    with pytest.raises(ConfigError, match="is a directory"):
        sj.run(scene, sj.Params(), forcing, duration=600.0, out=tmp_path, progress=False)


def test_a_state_from_another_scene_is_one_line(small):
    scene, forcing = small
    from seaice_jax.state import initial_state

    st = initial_state(sj.sheet(nx=4, ny=3, spacing=1000.0), jnp.float64)  # 12 particles, not 15
    with pytest.raises(ConfigError) as e:
        sj.run(scene, sj.Params(), forcing, duration=600.0, state=st, progress=False)
    assert "particle and" in str(e.value) and "the scene has" in str(e.value)
