"""Figures: colour limits robust to round-off, the scene and time in every title, nothing clipped,
``seaice-jax plot --var/--vmin/--vmax/--frame`` and ``seaice-jax animate`` (a GIF of the damage)."""

import dataclasses
import importlib.util
from pathlib import Path

import numpy as np
import pytest

import seaice_jax as sj
from seaice_jax import io, plots
from seaice_jax.cli import main
from seaice_jax.errors import ConfigError

pytest.importorskip("matplotlib")
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

SPEED = 1.575e-2  # the speed of every particle: a constant field up to round-off
NT = 4


@pytest.fixture(scope="module")
def run_nc(tmp_path_factory):
    """A tiny run's output, written by the run's writer: 4 frames 5 min apart of a 4 x 3 sheet moving
    at a uniform speed (plus 1e-17 m/s of round-off), stresses of 6e-14 kPa (round-off of a zero
    stress), one bond broken in the last frame."""
    scene = sj.sheet(nx=4, ny=3, spacing=1000.0, wall="east")
    s = scene.to_numpy()
    n, nb = s.n_particles, s.n_bonds
    rng = np.random.default_rng(1)
    t = np.arange(NT) * 300.0
    intact = np.broadcast_to(s.bond_active, (NT, nb)).copy()
    intact[-1, 0] = False
    damage = np.zeros((NT, n), np.int32)
    damage[-1, s.bond_i[0]] += 1
    damage[-1, s.bond_j[0]] += 1
    u = SPEED * t[:, None, None] * np.array([1.0, 0.0]) + np.zeros((NT, n, 2))
    u[:, np.asarray(s.fixed)] = 0.0
    vel = np.where(np.asarray(s.fixed)[None, :, None], 0.0, np.array([SPEED, 0.0]) + rng.normal(0, 1e-17, (NT, n, 2)))
    frames = {"time": t, "step": (t / 0.5).astype(np.int64), "u": u, "theta": np.zeros((NT, n)), "vel": vel,
              "omega": np.zeros((NT, n)), "bond_intact": intact, "damage": damage,
              "n_intact": intact.sum(-1).astype(np.int32),
              "sigma_1": rng.normal(0, 6e-11, (NT, n)), "sigma_2": rng.normal(0, 6e-11, (NT, n))}
    out = tmp_path_factory.mktemp("plots") / "tiny.nc"
    w = io.TrajectoryWriter(out, scene, sj.Params().to_dict(), {}, {"command_line": "pytest"})
    w.append(frames)
    w.close()
    return out


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def _panels(fig):
    """``{axes title: (PolyCollection of the ice, colour bar axes)}`` of a frame figure."""
    out = {}
    for ax in fig.axes:
        cols = [c for c in ax.collections if c.get_array() is not None]
        if cols and ax.get_title():
            out[ax.get_title()] = cols[-1]
    return out


def test_round_off_does_not_set_the_colour_limits(run_nc):
    traj = sj.read_trajectory(run_nc)
    fig = plots.frame_figure(traj, -1, fields=["speed", "sigma_1", "damage"])
    fig.canvas.draw()
    panels = _panels(fig)
    (speed_title, speed), = [(k, v) for k, v in panels.items() if k.startswith("speed")]
    lo, hi = speed.get_clim()
    assert lo < SPEED < hi and hi - lo >= 1e-3 * SPEED  # the value, in a range of a few %, not 1e-15 wide
    assert "uniform 0.01575 m/s" in speed_title
    (sig_title, sig), = [(k, v) for k, v in panels.items() if "tensile" in k]
    assert np.all(np.asarray(sig.get_array()) == 0.0)  # 6e-14 kPa is drawn as 0, not as a pattern
    lo, hi = sig.get_clim()
    assert lo == -hi and hi >= 1e-3  # kPa: a symmetric range far above round-off
    (_, dmg), = [(k, v) for k, v in panels.items() if "damage" in k]
    assert dmg.get_clim() == (0.0, 1.0)
    for cax in fig.axes:  # no colour bar writes an offset such as "1e-15+1.575e-2"
        offset = cax.yaxis.get_offset_text().get_text()
        assert "+" not in offset and "e-1" not in offset and "e\u221215" not in offset, offset


def test_color_limits():
    assert plots.color_limits([0.5] * 10 + [0.5 + 1e-15]) == pytest.approx((0.475, 0.525))
    assert plots.color_limits([0.0] * 10, "positive", 1e-6) == (0.0, 1e-6)
    assert plots.color_limits([-2.0, 1.0], "signed") == (-2.0, 2.0)
    assert plots.color_limits([1e-14, -3e-14], "signed", 1e-4) == (-0.1, 0.1)
    assert plots.color_limits([0, 0, 3], "count") == (0.0, 3.0)
    vals = np.r_[np.linspace(0.0, 1.0, 200), 1e6]  # one outlier: percentile limits ignore it
    assert plots.color_limits(vals)[1] < 2.0
    assert plots.color_limits(vals, vmin=-1.0, vmax=5.0) == (-1.0, 5.0)
    with pytest.raises(ConfigError, match="vmax must be greater"):
        plots.color_limits(vals, vmin=3.0, vmax=1.0)


def test_titles_give_the_scene_and_the_time_and_nothing_is_clipped(run_nc):
    traj = sj.read_trajectory(run_nc)
    assert plots.scene_label(traj) == "sheet"  # the scene's provenance
    fig = plots.frame_figure(traj, 2)  # the 5 default panels
    assert fig._suptitle.get_text().startswith("sheet: t = 10.0 min")
    assert type(fig.get_layout_engine()).__name__ == "ConstrainedLayoutEngine"
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    W, H = fig.bbox.width, fig.bbox.height
    boxes = [ax.get_tightbbox(r) for ax in fig.axes if ax.get_visible() and ax.axison]
    for b in boxes:  # every label inside the figure
        assert b.x0 >= -1 and b.y0 >= -1 and b.x1 <= W + 1 and b.y1 <= H + 1, b
    maps = [ax for ax in fig.axes if ax.get_title()]
    for i, a in enumerate(maps):  # and no panel's labels run into another's
        for b in maps[i + 1:]:
            ba, bb = a.get_tightbbox(r), b.get_tightbbox(r)
            overlap = min(ba.x1, bb.x1) - max(ba.x0, bb.x0), min(ba.y1, bb.y1) - max(ba.y0, bb.y0)
            assert min(overlap) <= 1.0, (a.get_title(), b.get_title())
    one = plots.frame_figure(traj, 1, fields="damage")  # one panel: its own title says it too
    assert "sheet, t = 5.0 min" in one.axes[0].get_title()
    named = dataclasses.replace(traj, scene=traj.scene.with_provenance(name="Kane Basin"))
    assert plots.scene_label(named) == "Kane Basin"


def test_plot_command_var_limits_and_frame(run_nc, tmp_path, capsys):
    from PIL import Image

    out = tmp_path / "speed.png"
    assert main(["plot", str(run_nc), "--var", "speed", "--vmin", "0", "--vmax", "0.02", "--frame", "1",
                 "--out", str(out)]) == 0
    assert Image.open(out).size[0] > 100
    capsys.readouterr()
    assert main(["plot", str(run_nc), "--frame", "999", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "999" in err and f"{NT} frames" in err and "Traceback" not in err
    assert main(["plot", str(run_nc), "--var", "bogus"]) == 2
    assert "damage, speed" in capsys.readouterr().err
    assert main(["plot", str(run_nc), "--var", "speed", "--vmin", "2", "--vmax", "1"]) == 2
    assert "vmax must be greater" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["plot", "--help"])
    helptext = capsys.readouterr().out
    assert all(name in helptext for name in ("damage", "speed", "sigma_1", "--vmin", "--vmax"))


def test_animate_writes_a_gif_of_the_damage(run_nc, tmp_path, capsys):
    from PIL import Image

    gif = tmp_path / "damage.gif"
    assert main(["animate", str(run_nc), "--out", str(gif), "--fps", "5"]) == 0
    with Image.open(gif) as im:
        assert im.n_frames == NT
    err = capsys.readouterr().err
    assert f"frame {NT}/{NT}" in err and f"wrote {gif}" in err
    assert main(["animate", str(run_nc), "--every", "2", "--var", "speed"]) == 0  # default: beside the run
    default = run_nc.with_name("tiny_speed.gif")
    with Image.open(default) as im:
        assert im.n_frames == 3  # frames 0 and 2, and the last one, 3
    default.unlink()
    capsys.readouterr()
    assert main(["animate", str(run_nc), "--out", str(tmp_path / "a.avi")]) == 2
    assert ".gif or an .mp4" in capsys.readouterr().err
    from matplotlib import animation

    if not animation.writers.is_available("ffmpeg"):
        assert main(["animate", str(run_nc), "--out", str(tmp_path / "a.mp4")]) == 2
        assert "ffmpeg" in capsys.readouterr().err


def test_analyze_titles_name_the_scene_not_a_channel(run_nc, tmp_path, monkeypatch):
    spec = importlib.util.spec_from_file_location("analyze_script",
                                                  Path(__file__).resolve().parents[1] / "experiments" / "analyze.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    figs = []
    monkeypatch.setattr(plt, "close", lambda fig=None: figs.append(fig))
    summary = mod.analyze(run_nc, (2000.0, 0.0, 1.0, 0.0), (0.0, 1500.0, 3000.0, 1500.0), (0.0, 2500.0, 3000.0, 500.0),
                          out=tmp_path / "res.png")
    assert summary["broken_bonds"] == 1 and (tmp_path / "res.png").is_file()
    fig = figs[0]
    texts = [fig._suptitle.get_text()] + [t for ax in fig.axes for t in (ax.get_title(), ax.get_xlabel())]
    assert fig._suptitle.get_text().startswith("sheet: t = 15.0 min")
    assert not any("channel" in t for t in texts), texts
