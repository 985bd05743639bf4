"""The command line: the default scene, run configs, clear errors."""

import json
from pathlib import Path

import pytest

import seaice_jax as sj
from seaice_jax import runconfig
from seaice_jax.cli import main


@pytest.mark.slow  # 70 s alone on 2 CPU cores (the whole 1.5 h default run, three compiles); issue 15 item 3
def test_default_scene_runs_breaks_and_summarises(tmp_path, capsys):
    """The main job (issue 15, item 1): the default run, as shipped, breaks ice -- the sheet is a
    cantilever from its coast under a wind along it, and the bending stress at the coast passes the
    Mohr-Coulomb strength within the first hour -- and says what broke."""
    out = tmp_path / "default.nc"
    summ = tmp_path / "s.json"
    rc = main(["run", "--out", str(out), "--quiet", "--summary-json", str(summ)])
    assert rc == 0
    err = capsys.readouterr().err
    assert "summary:" in err and "particle_steps_per_s" in err and "physics: beam bonds" in err
    assert "contact" in err and "fracture" in err and "what broke: " in err
    s = json.loads(summ.read_text())
    assert s["simulated_h"] == pytest.approx(1.5) and s["particles"] == 200
    assert s["broken_bonds"] > 0 and s["first_break_h"] <= 1.0
    traj = sj.read_trajectory(out)
    assert traj.times[-1] == pytest.approx(5400.0)
    # the ice has left the coast: its mean speed is of the order of the free drift (a few % of the wind)
    assert 0.1 < s["mean_speed_m_s"] < 1.0


def _write(tmp_path, text):
    f = tmp_path / "c.toml"
    f.write_text(text)
    return f


@pytest.mark.parametrize(
    "text, needle",
    [
        ('[scene]\nbuiltin = "sheet"\n[winds]\nkind = "none"\n', "c.toml.winds: unknown key"),
        ('[scene]\nbuiltin = "sheet"\n[params]\nthickness = -1.0\n', "thickness = -1.0"),
        ('[scene]\nbuiltin = "sheet"\n[params]\nE_B = 1.0\n', "E_B: unknown parameter (did you mean 'E_b'?)"),
        ('[scene]\nbuiltin = "sheet"\n[wind]\nkind = "gale"\n', "wind.kind = 'gale'"),
        ('[scene]\nbuiltin = "sheet"\n[wind]\nkind = "constant"\nvelocity = [1.0]\n', "wind.velocity = [1.0]"),
        ('[scene]\nbuiltin = "sheet"\n[run]\nhours = 0\n', "run.hours = 0"),
        ('[scene]\nbuiltin = "sheet"\n[run]\ndt = -1.0\n', "run.dt = -1.0"),
        ('[scene]\nfile = "missing.nc"\n', "does not exist"),
        ('[scene]\nbuiltin = "sheet"\n[scene.sheet]\nnx = 4\nwall = "up"\n', "sheet.wall = 'up'"),
        ('[scene\n', "malformed TOML"),
        # a string where TOML has a boolean or a number is an error, not silently true
        ('[scene]\nbuiltin = "sheet"\n[physics]\nfracture = "no"\n', 'physics.fracture = \'no\': expected true or false'),
        ('[scene]\nbuiltin = "sheet"\n[physics]\nmax_speed = "fast"\n', "physics.max_speed = 'fast': expected a number"),
        ('[scene]\nbuiltin = "sheet"\n[run]\nforce = "no"\n', "run.force = 'no': expected true or false"),
        ('[scene]\nbuiltin = "sheet"\n[scene.sheet]\nnx = "5"\n', "sheet.nx = '5': expected an integer"),
        ('[scene]\nbuiltin = "sheet"\n[run]\nframes_per_chunk = 2.5\n', "run.frames_per_chunk = 2.5: expected an integer"),
    ],
)
def test_bad_configs_name_the_field(tmp_path, capsys, text, needle):
    rc = main(["run", str(_write(tmp_path, text)), "--hours", "0.1", "--quiet"])
    assert rc == 2
    assert needle in capsys.readouterr().err


def test_missing_config_file(capsys):
    assert main(["run", "/nonexistent/run.toml"]) == 2
    assert "does not exist" in capsys.readouterr().err


@pytest.mark.slow  # over 30 s on 2 CPU cores: long physics runs (issue 15, item 3)
def test_dt_above_estimate_refused_then_forced(tmp_path, capsys):
    cfg = _write(tmp_path, '[scene]\nbuiltin = "sheet"\n[scene.sheet]\nnx = 6\nny = 4\n'
                           '[wind]\nkind = "constant"\nvelocity = [20.0, 0.0]\n')
    spec = runconfig.load(cfg)
    est = sj.stable_timestep(spec.scene, spec.params, spec.forcing).dt_max
    rc = main(["run", str(cfg), "--dt", str(3 * est), "--hours", "1", "--quiet"])
    assert rc == 2 and "above the stable-timestep estimate" in capsys.readouterr().err
    out = tmp_path / "forced.nc"
    rc = main(["run", str(cfg), "--dt", str(3 * est), "--hours", "1", "--quiet", "--force", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 3 and "diverged at step" in err and str(out) in err
    assert sj.read_trajectory(out).n_frames >= 1


@pytest.mark.slow  # over 30 s on 2 CPU cores: long physics runs (issue 15, item 3)
def test_a_scene_file_runs_from_the_cli(tmp_path, capsys, monkeypatch):
    """``seaice-jax run SCENE.nc`` runs an ``init``-ed scene (fracture and contact on, the wind given);
    a run's output given as a scene is refused (it would silently restart from t = 0), and so is a
    file that is neither TOML nor netCDF; an existing output is refused before any work."""
    monkeypatch.chdir(tmp_path)
    scene_file = tmp_path / "small.nc"
    sj.io.write_scene(scene_file, sj.sheet(6, 4, spacing=1000.0, wall="east"))
    summ = tmp_path / "s.json"
    rc = main(["run", str(scene_file), "--hours", "0.25", "--wind", "15,5", "--quiet", "--summary-json", str(summ)])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert "fracture" in err and "contact" in err and "[15, 5]" in err.replace(".0", "")
    assert (tmp_path / "small_run.nc").is_file()  # the default output name: <scene>_run.nc
    assert json.loads(summ.read_text())["simulated_h"] == pytest.approx(0.25)
    # the same command again: the output exists -> refused, naming it, before any work
    rc = main(["run", str(scene_file), "--hours", "0.25", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "small_run.nc" in err and "exists" in err and "scene:" not in err
    # a run's output as [scene] file
    cfg = _write(tmp_path, '[scene]\nfile = "small_run.nc"\n')
    rc = main(["run", str(cfg), "--hours", "0.1", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "is a run's output" in err and "--resume" in err
    # neither TOML nor netCDF
    junk = tmp_path / "junk.toml"
    junk.write_bytes(bytes(range(256)))
    rc = main(["run", str(junk), "--quiet"])
    assert rc == 2 and "neither TOML text nor a netCDF scene file" in capsys.readouterr().err
    # a directory
    rc = main(["run", str(tmp_path), "--quiet"])
    assert rc == 2 and "is a directory" in capsys.readouterr().err


def test_plot_frame_out_of_range_is_one_line(tmp_path, capsys):
    out = tmp_path / "r.nc"
    sj.run(sj.sheet(4, 3), sj.Params(), sj.Forcing(wind=sj.forcing.constant(10.0, 0.0)), duration=600.0,
           output_interval=300.0, out=out, progress=False)
    rc = main(["plot", str(out), "--frame", "999"])
    err = capsys.readouterr().err
    assert rc == 2 and "--frame = 999" in err and "3 frames" in err and "Traceback" not in err


def test_extract_keeps_the_frames_asked_and_refuses_bad_input(tmp_path, capsys):
    """``seaice-jax extract``: the last frame by default, a list on request; a missing file, a frame
    that is not there and unparsable frames are one line each, naming the value."""
    out = tmp_path / "r.nc"
    traj = sj.run(sj.sheet(4, 3), sj.Params(), sj.Forcing(wind=sj.forcing.constant(10.0, 0.0)), duration=600.0,
                  output_interval=300.0, out=out, progress=False)
    assert main(["extract", str(out), "--out", str(tmp_path / "last.nc")]) == 0
    last = sj.read_trajectory(tmp_path / "last.nc")
    assert last.n_frames == 1 and last.times[0] == traj.times[-1]
    assert (last.positions[0] == traj.positions[-1]).all()
    assert main(["extract", str(out), "--frames", "0,-1", "--out", str(tmp_path / "two.nc")]) == 0
    assert list(sj.read_trajectory(tmp_path / "two.nc").times) == [traj.times[0], traj.times[-1]]
    capsys.readouterr()
    for argv, needle in ((["missing.nc"], "does not exist"), ([str(out), "--frames", "7"], "frames: 7"),
                         ([str(out), "--frames", "x"], "--frames = 'x'")):
        rc = main(["extract", *argv, "--out", str(tmp_path / "bad.nc")])
        err = capsys.readouterr().err
        assert rc == 2 and needle in err and "Traceback" not in err, (argv, err)
    assert not (tmp_path / "bad.nc").exists()


# ----------------------------------------------------------------------------- no command rewrites committed files
ROOT = Path(__file__).resolve().parents[1]


def _committed() -> set:
    import subprocess

    try:
        p = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    return {(ROOT / f).resolve() for f in p.stdout.decode().split("\0") if f}


def test_specimen_writes_outside_the_repository_files_unless_asked(monkeypatch):
    """``experiments/specimen/specimen.py [--quick]`` (the README's commands, from the repository
    root) writes into ./specimen_out, none of it committed; only ``--out-dir experiments/specimen``
    regenerates the committed figures.  Argument parsing only: nothing is run."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("specimen_script", ROOT / "experiments" / "specimen" / "specimen.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    committed = _committed()
    monkeypatch.chdir(ROOT)
    for argv in ([], ["--quick"], ["--quick", "--no-plots"]):
        files = mod.outputs(mod.parse_args(argv))
        assert files and not committed & set(files), argv
        assert all(f.parent == ROOT / "specimen_out" for f in files)
    asked = mod.outputs(mod.parse_args(["--out-dir", "experiments/specimen"]))
    assert set(asked) <= committed  # the committed figures and results.json, when asked for


@pytest.mark.parametrize("config", ["geophysical.toml", "unreachable.toml"])
def test_calibrate_writes_outside_the_repository_files_unless_asked(monkeypatch, tmp_path, config):
    """``seaice-jax calibrate calibration/CONFIG.toml`` from the repository root writes into the
    current directory (nothing committed); with ``--out X`` every file (fit, report, figure) goes
    beside X.  Output paths only: nothing is fitted."""
    from seaice_jax.calibrate import load_config
    from seaice_jax.cli import build_parser
    from seaice_jax.cli.calibrate import output_paths

    committed = _committed()
    monkeypatch.chdir(ROOT)
    cfg = f"calibration/{config}"
    cc = load_config(cfg)
    paths = [p for p in output_paths(build_parser().parse_args(["calibrate", cfg]), cc) if p is not None]
    assert paths and not committed & {Path(p).resolve() for p in paths}, paths
    out = tmp_path / "fit.toml"
    paths = [p for p in output_paths(build_parser().parse_args(["calibrate", cfg, "--out", str(out)]), cc)
             if p is not None]
    assert all(Path(p).parent == tmp_path for p in paths), paths


def test_a_run_that_starts_broken_has_no_first_break_of_its_own(capsys):
    """A run continued after break-up (``--restart`` / ``--resume``) starts with broken bonds; its
    summary used to give the end of its first chunk as "first_break_h" (69 h for the Nares check
    restarted at 68 h).  Now it says how many were broken at the start and gives no first break
    (a run from intact ice still gives its own: ``test_default_scene_runs_breaks_and_summarises``)."""
    import jax.numpy as jnp
    import numpy as np

    from seaice_jax.cli.run import _what_broke

    sheet = sj.sheet(4, 3, spacing=2000.0)
    st = sj.initial_state(sheet, jnp.float64)
    intact = np.asarray(st.bond_intact).copy()
    intact[np.flatnonzero(np.asarray(sheet.bond_active))[:2]] = False
    tr = sj.run(sheet, sj.Params(), sj.Forcing(), duration=600.0, output_interval=300.0, progress=False,
                state=st.replace(bond_intact=jnp.asarray(intact)))
    out = _what_broke(tr)
    assert out["first_break_h"] is None and out["broken_at_start"] == 2
    assert "2 of them before this run's start (t = 0 h)" in capsys.readouterr().err
