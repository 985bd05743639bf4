"""Every bad input is a one-line error that names the field, value or path, raised before any
compile (issue 15, item 6).

The sweep runs in-process: the chunk loop (``driver.drive``), the stable-timestep estimate (a JAX
compile) and the image pipeline's Lloyd stage are replaced by stubs that fail the test if they are
reached, so a bad input that slips past the checks fails fast instead of running a simulation.
Only the timestep case reaches the estimate (on a tiny sheet): the limit is known only from it.
Two subprocess runs check that no traceback reaches a user (``test_no_traceback_reaches_the_user``).
"""

from __future__ import annotations

import functools
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import seaice_jax as sj
from seaice_jax import driver
from seaice_jax.cli import main
from seaice_jax.errors import SeaIceError
from seaice_jax.scene import pipeline
from seaice_jax.scene.image import read_image

SMALL = '[scene]\nbuiltin = "sheet"\n[scene.sheet]\nnx = 4\nny = 3\n'  # a 12-particle sheet (built in ms)


class Reached(AssertionError):
    pass


def _stub(what):
    def stub(*a, **k):
        raise Reached(f"reached {what}: the bad input was not caught before it")

    return stub


@pytest.fixture(autouse=True)
def no_compile(monkeypatch):
    monkeypatch.setattr(driver, "drive", _stub("the chunk compile (driver.drive)"))
    monkeypatch.setattr(driver, "stable_timestep", _stub("the timestep estimate (a JAX compile)"))
    monkeypatch.setattr(pipeline, "build_scene_from_geometry", _stub("the Lloyd iterations"))
    from seaice_jax.cli import init as init_cmd

    monkeypatch.setattr(init_cmd, "channel_scene", _stub("the channel build"))
    monkeypatch.setattr(init_cmd, "nares_scene", _stub("the Nares build"))


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """A folder of inputs, made once: ``afile`` (a plain file), ``adir/`` (a folder), ``exists.nc``,
    a tiny scene and configuration, images (with ice, uniform, dim), a land mask of another size, a
    non-image, a binary file, a wind file with a NaN."""
    import cv2
    import netCDF4

    d = tmp_path_factory.mktemp("inputs")
    (d / "afile").write_text("x")
    (d / "adir").mkdir()
    (d / "exists.nc").write_text("precious")
    (d / "good.toml").write_text(SMALL)
    (d / "notimage.png").write_text("not an image")
    (d / "junk.bin").write_bytes(bytes(range(256)))
    img = np.zeros((40, 40), np.uint8)
    img[5:35, 5:35] = 255
    cv2.imwrite(str(d / "ice.png"), img)
    cv2.imwrite(str(d / "uniform.png"), np.zeros((40, 40), np.uint8))
    cv2.imwrite(str(d / "dim.png"), (img * (100 / 255)).astype(np.uint8))  # no pixel above 0.9
    cv2.imwrite(str(d / "land.png"), np.zeros((20, 30), np.uint8))
    with netCDF4.Dataset(d / "wind.nc", "w") as ds:
        for name, n in (("time", 2), ("y", 3), ("x", 4)):
            ds.createDimension(name, n)
            ds.createVariable(name, "f8", (name,))[:] = np.arange(n) * (3600.0 if name == "time" else 1e3)
        ds["time"].units = "seconds"
        u = np.zeros((2, 3, 4))
        u[1, 1, 1] = np.nan
        ds.createVariable("u", "f8", ("time", "y", "x"))[:] = u
        ds.createVariable("v", "f8", ("time", "y", "x"))[:] = np.zeros((2, 3, 4))
    return d


@pytest.fixture
def files(inputs, monkeypatch):
    """The inputs' folder as the current directory; afterwards, nothing was written there."""
    before = sorted(p.name for p in inputs.iterdir())
    monkeypatch.chdir(inputs)
    yield inputs
    assert sorted(p.name for p in inputs.iterdir()) == before, "a refused command wrote a file"
    assert (inputs / "exists.nc").read_text() == "precious"  # an existing file is never touched


def _ro(files):
    """A folder no file can be created in: /sys when running as root (root ignores permission bits)."""
    if os.geteuid() == 0:
        return "/sys"
    ro = files.parent / "ro"
    ro.mkdir(exist_ok=True)
    ro.chmod(0o555)
    return str(ro)


def toml(tmp_path, text, name="c.toml"):
    f = tmp_path / name
    f.write_text(text)
    return str(f)


# ------------------------------------------------------------------ configuration files (TOML)
CONFIG_CASES = [
    # id, TOML text, what the line must say
    ("fracture-string", SMALL + '[physics]\nfracture = "no"\n', "c.toml:physics.fracture = 'no': expected true or false"),
    ("force-string", SMALL + '[run]\nforce = "no"\n', "c.toml:run.force = 'no': expected true or false"),
    ("max-speed-string", SMALL + '[physics]\nmax_speed = "fast"\n', "c.toml:physics.max_speed = 'fast': expected a number"),
    ("sheet-nx-string", '[scene]\nbuiltin = "sheet"\n[scene.sheet]\nnx = "5"\n', "c.toml:scene.sheet.nx = '5': expected an integer"),
    ("sheet-nx-zero", '[scene]\nbuiltin = "sheet"\n[scene.sheet]\nnx = 0\n', "scene.sheet.nx = 0"),
    ("sheet-spacing-negative", '[scene]\nbuiltin = "sheet"\n[scene.sheet]\nspacing = -1.0\n', "scene.sheet.spacing = -1.0"),
    ("sheet-wall", '[scene]\nbuiltin = "sheet"\n[scene.sheet]\nnx = 4\nwall = "up"\n', "sheet.wall = 'up'"),
    ("unknown-table", SMALL + '[winds]\nkind = "none"\n', "c.toml.winds: unknown key"),
    ("unknown-run-key", SMALL + "[run]\nhour = 1.0\n", "c.toml:run.hour: unknown key"),
    ("unknown-param", SMALL + "[params]\nE_B = 1.0\n", "E_B: unknown parameter (did you mean 'E_b'?)"),
    ("param-string", SMALL + '[params]\nE_b = "5e8"\n', "c.toml:params.E_b = '5e8': expected a number"),
    ("negative-thickness", SMALL + "[params]\nthickness = -1.0\n", "c.toml:params.thickness = -1.0"),
    ("param-nan", SMALL + "[params]\nE_b = nan\n", "c.toml:params.E_b = nan: must be finite"),
    ("param-inf", SMALL + "[params]\nc_max = inf\n", "c.toml:params.c_max = inf: must be finite"),
    ("cohesion-order", SMALL + "[params]\nc_min = 60e3\nc_max = 50e3\n", "c_max = 50000.0 is below"),
    ("no-scene-table", '[run]\nhours = 1.0\n', "a [scene] table is required"),
    ("scene-both", '[scene]\nbuiltin = "sheet"\nfile = "scene.nc"\n', "give exactly one of 'builtin' and 'file'"),
    ("scene-builtin", '[scene]\nbuiltin = "disk"\n', "scene.builtin = 'disk'"),
    ("scene-missing", '[scene]\nfile = "missing.nc"\n', "c.toml:scene.file = '{f}/missing.nc': does not exist"),
    ("scene-directory", '[scene]\nfile = "adir"\n', "adir': is a directory"),
    ("scene-not-netcdf", '[scene]\nfile = "afile"\n', "afile' is not a readable netCDF file"),
    ("wind-kind", SMALL + '[wind]\nkind = "gale"\n', "c.toml:wind.kind = 'gale'"),
    ("wind-short-vector", SMALL + '[wind]\nkind = "constant"\nvelocity = [1.0]\n', "c.toml:wind.velocity = [1.0]"),
    ("wind-string-vector", SMALL + '[wind]\nkind = "constant"\nvelocity = "22,0"\n', "c.toml:wind.velocity = '22,0'"),
    ("wind-nan", SMALL + '[wind]\nkind = "constant"\nvelocity = [nan, 0.0]\n', "c.toml:wind.velocity = nan: must be finite"),
    ("wind-ramp-negative", SMALL + '[wind]\nkind = "ramp"\nvelocity = [1.0, 0.0]\nramp_hours = -1.0\n', "c.toml:wind.ramp_hours = -1.0"),
    ("ocean-ramp", SMALL + '[ocean]\nkind = "ramp"\n', "c.toml:ocean.kind = 'ramp'"),
    ("wind-netcdf-nofile", SMALL + '[wind]\nkind = "netcdf"\n', "c.toml:wind.file: required"),
    ("wind-file-missing", SMALL + '[wind]\nkind = "netcdf"\nfile = "nowind.nc"\n', "c.toml:wind.file = '{f}/nowind.nc': does not exist"),
    ("wind-file-directory", SMALL + '[wind]\nkind = "netcdf"\nfile = "adir"\n', "adir': is a directory"),
    ("wind-file-nan", SMALL + '[wind]\nkind = "netcdf"\nfile = "wind.nc"\n', "wind.nc: u/v contain missing or non-finite"),
    ("wind-file-variable", SMALL + '[wind]\nkind = "netcdf"\nfile = "wind.nc"\nu = "uas"\n', "variable 'uas' not found"),
    ("negative-hours", SMALL + "[run]\nhours = -1.0\n", "c.toml:run.hours = -1.0: must be > 0"),
    ("infinite-hours", SMALL + "[run]\nhours = inf\n", "c.toml:run.hours = inf: must be finite"),
    ("dt-negative", SMALL + "[run]\ndt = -1.0\n", "c.toml:run.dt = -1.0"),
    ("dt-string", SMALL + '[run]\ndt = "fast"\n', "c.toml:run.dt = 'fast'"),
    ("dt-fraction", SMALL + "[run]\ndt_fraction = 2.0\n", "c.toml:run.dt_fraction = 2.0: must be in (0, 1]"),
    ("interval-zero", SMALL + "[run]\noutput_interval_s = 0\n", "c.toml:run.output_interval_s = 0"),
    ("interval-not-dividing", SMALL + "[run]\nhours = 1.0\noutput_interval_s = 1000.0\n",
     "c.toml:run.output_interval_s = 1000.0: does not divide"),
    ("interval-longer", SMALL + "[run]\nhours = 1.0\noutput_interval_s = 7200.0\n",
     "c.toml:run.output_interval_s = 7200.0: does not divide"),
    ("precision", SMALL + '[run]\nprecision = "float16"\n', "c.toml:run.precision = 'float16'"),
    ("integrator", SMALL + '[run]\nintegrator = "rk4"\n', "c.toml:run.integrator = 'rk4'"),
    ("frames-per-chunk", SMALL + "[run]\nframes_per_chunk = 0\n", "c.toml:run.frames_per_chunk = 0"),
    ("fracture-mode", SMALL + '[physics]\nfracture_mode = "global"\n', "c.toml:physics.fracture_mode = 'global'"),
    ("max-speed-negative", SMALL + "[physics]\nmax_speed = -1.0\n", "c.toml:physics.max_speed = -1.0"),
    ("capacity-negative", SMALL + "[physics]\ncontact_capacity = -5\n", "c.toml:physics.contact_capacity = -5"),
    ("narrow-precision", SMALL + '[physics]\ncontact_narrow_precision = "half"\n',
     "c.toml:physics.contact_narrow_precision = 'half': expected one of float32, float64"),
    ("physics-unknown", SMALL + "[physics]\nfractures = true\n", "c.toml:physics.fractures: unknown key"),
    ("malformed-toml", "[scene\n", "malformed TOML"),
    ("out-in-config-is-dir", SMALL + '[run]\nout = "adir"\n', "run.out = 'adir': is a directory"),
]


@pytest.mark.parametrize("text, needle", [c[1:] for c in CONFIG_CASES], ids=[c[0] for c in CONFIG_CASES])
def test_bad_config(files, capsys, text, needle):
    cfg = toml(files, text)  # among the inputs: its relative paths point to them
    try:
        rc = main(["run", cfg, "--quiet"])
    finally:
        os.remove(cfg)
    _one_line(capsys, rc, needle.format(f=files))


# ------------------------------------------------------------------ command-line flags
FLAG_CASES = [
    # id, argv (``{f}`` = the inputs' folder, ``{ro}`` = an unwritable folder), what the line must say
    ("out-under-a-file", ["run", "{f}/good.toml", "--out", "afile/o.nc"], "--out = 'afile/o.nc'"),
    ("out-a-directory", ["run", "{f}/good.toml", "--out", "adir"], "--out = 'adir': is a directory"),
    ("out-read-only", ["run", "{f}/good.toml", "--out", "{ro}/o.nc"], "/o.nc': cannot write"),
    ("out-exists", ["run", "{f}/good.toml", "--out", "exists.nc"], "--out = 'exists.nc': the file exists"),
    ("hours-negative", ["run", "{f}/good.toml", "--hours", "-1"], "--hours = -1.0: must be > 0"),
    ("hours-nan", ["run", "{f}/good.toml", "--hours", "nan"], "--hours = nan"),
    ("dt-zero", ["run", "{f}/good.toml", "--dt", "0"], "--dt = 0.0: must be > 0"),
    ("dt-inf", ["run", "{f}/good.toml", "--dt", "inf"], "--dt = inf"),
    ("dt-fraction-flag", ["run", "{f}/good.toml", "--dt-fraction", "1.5"], "--dt-fraction = 1.5"),
    ("frames-per-chunk-flag", ["run", "{f}/good.toml", "--frames-per-chunk", "0"], "--frames-per-chunk = 0"),
    ("interval-flag", ["run", "{f}/good.toml", "--hours", "1", "--output-interval", "1000"],
     "--output-interval = 1000.0: does not divide"),
    ("config-missing", ["run", "nothere.toml"], "'nothere.toml' does not exist"),
    ("config-directory", ["run", "adir"], "'adir': is a directory"),
    ("config-binary", ["run", "{f}/junk.bin"], "neither TOML text nor a netCDF scene file"),
    ("config-text-not-toml", ["run", "{f}/notimage.png"], "notimage.png: malformed TOML"),
    ("summary-json-directory", ["run", "{f}/good.toml", "--summary-json", "adir"], "--summary-json = 'adir': is a directory"),
    ("checkpoint-read-only", ["run", "{f}/good.toml", "--checkpoint", "{ro}/r.ckpt"], "--checkpoint = "),
    ("resume-missing", ["run", "{f}/good.toml", "--resume", "nothere.ckpt", "--out", "o.nc"], "nothere.ckpt"),
    ("resume-and-restart", ["run", "{f}/good.toml", "--resume", "a.ckpt", "--restart", "b.nc"], "--resume and --restart"),
    ("restart-missing", ["run", "{f}/good.toml", "--restart", "nothere.nc", "--out", "o.nc"], "--restart = 'nothere.nc': does not exist"),
    ("restart-directory", ["run", "{f}/good.toml", "--restart", "adir", "--out", "o.nc"], "'adir': is a directory"),
    ("ensemble-vary-unknown", ["ensemble", "{f}/good.toml", "--vary", "c_mni=1:2"], "unknown Params field(s) ['c_mni']"),
    ("ensemble-vary-number", ["ensemble", "{f}/good.toml", "--vary", "c_min=abc"], "not a number"),
    ("ensemble-vary-count", ["ensemble", "{f}/good.toml", "--vary", "c_min,c_max=1"], "has 1 value(s) for 2 field(s)"),
    ("ensemble-vary-value", ["ensemble", "{f}/good.toml", "--vary", "thickness=-1"], "thickness = -1.0"),
    ("ensemble-seeds", ["ensemble", "{f}/good.toml", "--seeds", "-1"], "--seeds = -1"),
    ("ensemble-out-dir", ["ensemble", "{f}/good.toml", "--out", "adir"], "--out = 'adir': is a directory"),
    ("init-image-missing", ["init", "nothere.png", "--particles", "10", "--out", "s.nc"], "'nothere.png': no such file"),
    ("init-image-directory", ["init", "adir", "--particles", "10", "--out", "s.nc"], "'adir': is a directory"),
    ("init-image-not-an-image", ["init", "{f}/notimage.png", "--particles", "10", "--out", "s.nc"], "unreadable"),
    ("init-uniform-image", ["init", "{f}/uniform.png", "--particles", "10", "--out", "s.nc"],
     "no ice/water contrast"),
    ("init-no-ice", ["init", "{f}/dim.png", "--particles", "10", "--threshold", "0.9", "--out", "s.nc"],
     "image: no ice after thresholding (threshold = 0.9"),
    ("init-landmask-missing", ["init", "{f}/ice.png", "--particles", "10", "--landmask", "noland.png", "--out",
                               "s.nc"], "--landmask = 'noland.png': no such file"),
    ("init-landmask-shape", ["init", "{f}/ice.png", "--particles", "10", "--landmask", "{f}/land.png", "--out", "s.nc"],
     "landmask: shape 20 x 30 (rows x columns) differs from the image's 40 x 40"),
    ("init-particles-zero", ["init", "{f}/ice.png", "--particles", "0", "--out", "s.nc"], "--particles = 0"),
    ("init-pixel-size", ["init", "{f}/ice.png", "--particles", "10", "--pixel-size", "-5", "--out", "s.nc"],
     "--pixel-size = -5.0"),
    ("init-threshold", ["init", "{f}/ice.png", "--particles", "10", "--threshold", "2", "--out", "s.nc"],
     "--threshold = '2'"),
    ("init-ice-fraction", ["init", "{f}/ice.png", "--particles", "10", "--ice-fraction", "1.5", "--out", "s.nc"],
     "--ice-fraction = 1.5"),
    ("init-fsd", ["init", "{f}/ice.png", "--particles", "10", "--fsd", "zipf", "--out", "s.nc"], "--fsd = 'zipf'"),
    ("init-image-and-scene", ["init", "{f}/ice.png", "--scene", "channel", "--out", "s.nc"], "either an IMAGE or --scene"),
    ("init-out-under-a-file", ["init", "--scene", "channel", "--out", "afile/s.nc"], "--out = 'afile/s.nc'"),
    ("init-out-directory", ["init", "--scene", "channel", "--out", "adir"], "--out = 'adir': is a directory"),
    ("init-out-read-only", ["init", "--scene", "channel", "--out", "{ro}/s.nc"], "/s.nc': cannot write"),
    ("init-out-exists", ["init", "--scene", "channel", "--out", "exists.nc"], "--out = 'exists.nc': the file exists"),
    ("init-figure-directory", ["init", "--scene", "channel", "--out", "s.nc", "--figure", "adir"],
     "--figure = 'adir': is a directory"),
    ("calibrate-missing", ["calibrate", "nothere.toml"], "nothere.toml"),
    ("calibrate-out-directory", ["calibrate", str(Path(__file__).parents[1] / "calibration" / "geophysical.toml"),
                                 "--out", "adir"], "--out = 'adir': is a directory"),
    ("plot-missing", ["plot", "nothere.nc"], "nothere.nc' does not exist"),
]


@pytest.mark.parametrize("argv, needle", [c[1:] for c in FLAG_CASES], ids=[c[0] for c in FLAG_CASES])
def test_bad_flag(files, capsys, argv, needle):
    argv = [a.format(f=files, ro=_ro(files)) for a in argv]
    rc = main(argv)
    _one_line(capsys, rc, needle)


def test_argparse_refusals_name_the_flag(files, capsys):
    """Malformed flag values (argparse's own usage error, exit status 2)."""
    for argv, needle in ((["run", "--wind", "1,2,3"], "--wind: '1,2,3': expected two numbers"),
                         (["run", "--wind", "nan,0"], "--wind: 'nan,0': expected finite numbers"),
                         (["run", "--precision", "float16"], "--precision: invalid choice: 'float16'"),
                         (["run", "--hours", "six"], "--hours: invalid float value: 'six'")):
        with pytest.raises(SystemExit) as e:
            main(argv)
        err = capsys.readouterr().err
        assert e.value.code == 2 and needle in err.strip().splitlines()[-1] and "Traceback" not in err


def test_dt_above_the_stable_limit(files, capsys, monkeypatch):
    """Refused after the estimate (the limit is known only from it), before the chunk compile; the
    estimate itself is stubbed here (12 particles: 1.5 s limited by the bond modes)."""
    from seaice_jax.timestep import TimestepEstimate

    monkeypatch.setattr(driver, "stable_timestep", lambda *a, **k: TimestepEstimate(1.5, 1.0, 0.1, 1.5, 100.0))
    rc = main(["run", str(files / "good.toml"), "--dt", "10", "--hours", "1", "--quiet"])
    _one_line(capsys, rc, "dt = 10 s is above the stable-timestep estimate 1.5 s (bond modes); use dt <= 1.5 s or",
              header=True)


# ------------------------------------------------------------------ the Python API
@functools.cache
def _sheet(nx=4):
    return sj.sheet(nx, 3)


def _sq(x, y, s=1000.0):
    return np.array([[x, y], [x + s, y], [x + s, y + s], [x, y + s]])


_WIND = sj.Forcing(wind=sj.forcing.constant(10.0, 0.0))

API_CASES = [
    # id, call, what the message must say, xfail reason (a check outside this engineer's files)
    ("state-of-another-scene", lambda: sj.run(_sheet(), sj.Params(), _WIND, duration=600.0,
                                              state=sj.initial_state(_sheet(5))), "state: 15 particle and", None),
    ("negative-duration", lambda: sj.run(_sheet(), duration=-1.0), "duration = -1.0", None),
    ("nan-duration", lambda: sj.run(_sheet(), duration=math.nan), "duration = nan", None),
    ("dt-zero", lambda: sj.run(_sheet(), duration=600.0, dt=0.0), "dt = 0.0", None),
    ("dt-fraction", lambda: sj.run(_sheet(), duration=600.0, dt_fraction=2.0), "dt_fraction = 2.0", None),
    ("interval-zero", lambda: sj.run(_sheet(), duration=600.0, output_interval=0.0), "output_interval = 0.0",
     None),
    ("negative-thickness", lambda: sj.run(_sheet(), sj.Params(thickness=-1.0), duration=600.0), "thickness = -1.0",
     None),
    ("params-nan", lambda: sj.Params(E_b=math.nan).validate(), "params.E_b = nan: must be finite", None),
    ("params-string", lambda: sj.Params(E_b="5e8").validate(), "params.E_b = '5e8': expected a number", None),
    ("params-unknown", lambda: sj.Params.from_dict({"E_B": 1.0}), "E_B: unknown parameter", None),
    ("out-directory", lambda: sj.run(_sheet(), duration=600.0, out=Path.cwd()), "is a directory", None),
    ("out-exists", lambda: sj.run(_sheet(), duration=600.0, out="exists.nc"), "the file exists", None),
    ("body-force-shape", lambda: sj.run(_sheet(), forcing=sj.Forcing(body_force=np.zeros((3, 2))), duration=600.0),
     "forcing.body_force: shape (3, 2)", None),
    ("wind-nan", lambda: sj.forcing.constant(math.nan, 0.0), "must be finite", None),
    ("ramp-duration", lambda: sj.forcing.ramp(1.0, 0.0, duration=-5.0), "duration = -5.0", None),
    ("field-kind", lambda: sj.Field("gale"), "field kind = 'gale'", None),
    ("config-bool", lambda: sj.Config(fracture="no", precision="float32"),
     "config.fracture = 'no': expected true or false", None),
    ("config-number", lambda: sj.Config(max_speed="fast", precision="float32"),
     "config.max_speed = 'fast': expected a number", None),
    ("config-capacity", lambda: sj.Config(contact_capacity=-1, precision="float32"), "config.contact_capacity = -1",
     None),
    ("config-precision", lambda: sj.Config(precision="float16"), "config.precision = 'float16'", None),
    ("config-narrow-precision", lambda: sj.Config(precision="float32", contact_narrow_precision="float16"),
     "config.contact_narrow_precision = 'float16'", None),
    ("config-narrow-above-run", lambda: sj.Config(precision="float32", contact_narrow_precision="float64"),
     "config.contact_narrow_precision = 'float64' in a float32 run", None),
    ("config-steps", lambda: sj.Config(steps_per_frame=0, precision="float32"), "config.steps_per_frame = 0", None),
    ("config-unknown", lambda: sj.Config(precision="float32").replace(fracturing=True),
     "unknown field(s) ['fracturing']", None),
    ("non-convex", lambda: sj.scene_from_polygons([np.array([[0, 0], [2, 0], [1, 0.2], [2, 2], [0, 2]], float)]),
     "convex", None),
    ("no-polygons", lambda: sj.scene_from_polygons([]), "no polygons given", None),
    ("self-bond", lambda: sj.scene_from_polygons([_sq(0, 0), _sq(1000, 0)], bonds=[(0, 0)]),
     "bonds a particle to itself", None),
    ("overlapping-polygons", lambda: sj.scene_from_polygons([_sq(0, 0), _sq(500, 0)]), "polygons 0 and 1 overlap: 5e+05 m^2", None),
    ("bond-across-a-gap", lambda: sj.scene_from_polygons([_sq(0, 0), _sq(101e3, 0)], bonds=[(0, 1)]),
     "bond (0, 1): the polygons are 1e+05 m apart", None),
    ("read-trajectory-missing", lambda: sj.read_trajectory("nothere.nc"), "nothere.nc' does not exist", None),
    ("read-scene-directory", lambda: sj.read_scene(Path.cwd()), "is a directory", None),
    ("read-image-directory", lambda: read_image(Path.cwd()), "is a directory", None),
]


@pytest.mark.parametrize("call, needle, xfail", [c[1:] for c in API_CASES], ids=[c[0] for c in API_CASES])
def test_bad_api_call(files, request, call, needle, xfail):
    if xfail:
        request.applymarker(pytest.mark.xfail(strict=True, reason=xfail))
    with pytest.raises(SeaIceError) as e:
        call()
    msg = str(e.value)
    assert needle in msg, msg
    assert "\n" not in msg, msg


# ------------------------------------------------------------------ helpers and end to end
def _one_line(capsys, rc, needle, header=False):
    """Exit status 2 and one line on stderr (``header``: after the run's header lines, printed
    before the timestep estimate), that line naming the field and value (``needle``)."""
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2, err
    assert "Traceback" not in err, err
    if header:
        assert lines[0].startswith("seaice-jax run ") and all(ln.startswith("  ") for ln in lines[1:-1]), err
        lines = lines[-1:]
    assert len(lines) == 1, err
    assert lines[0].startswith("seaice-jax"), err
    assert needle in lines[0], f"{needle!r} not in {lines[0]!r}"


def test_no_traceback_reaches_the_user(tmp_path):
    """Two real processes through the console entry point, side by side: a string for a boolean,
    and an ``init`` output under a plain file (refused before the Lloyd iterations); each one line
    on stderr, exit status 2, no traceback."""
    (tmp_path / "afile").write_text("x")
    cfg = tmp_path / "c.toml"
    cfg.write_text(SMALL + '[physics]\nfracture = "no"\n')
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    cases = ((["run", str(cfg)], "c.toml:physics.fracture = 'no': expected true or false"),
             (["init", "--scene", "channel", "--out", "afile/s.nc"], "'afile' is a file, not a folder"))
    procs = [subprocess.Popen([sys.executable, "-m", "seaice_jax.cli", *argv], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path) for argv, _ in cases]
    for p, (_, needle) in zip(procs, cases):
        _, err = p.communicate(timeout=180)
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert p.returncode == 2 and len(lines) == 1 and needle in lines[0] and "Traceback" not in err, err
