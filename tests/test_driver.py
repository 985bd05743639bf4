"""The host driver (issue 11): restarts from any frame of a run's output are exact, ensemble members
equal their single runs, an interrupt finishes the chunk in flight and keeps the output."""

import os
import signal

import jax
import numpy as np
import pytest

import seaice_jax as sj
from seaice_jax import driver
from seaice_jax.errors import ConfigError, RunInterrupted


def _breaking_sheet():
    """A 5 x 4 bonded sheet pushed against a wall by a strong wind, weak enough to break within
    the first 500 s (fracture and contact on), so that contact history exists before T."""
    sheet = sj.sheet(5, 4, spacing=2000.0, wall="east")
    forcing = sj.Forcing(wind=sj.forcing.ramp(30.0, 5.0, 300.0))
    config = sj.Config.for_scene(sheet, forcing).replace(fracture=True, contact=True, frames_per_chunk=2)
    return sheet, forcing, config


def _leaves(state):
    return [np.asarray(x) for x in jax.tree_util.tree_leaves(jax.device_get(state))]


def _broken(scene, traj, k=-1):
    return int(np.sum(np.asarray(scene.bond_active) & ~traj.bond_intact[k]))


PARAMS = sj.Params(c_min=4e3, c_max=8e3)
RUN = dict(dt=0.25, output_interval=250.0, progress=False)


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    """The reference: 1,000 s (4 frames in chunks of 2) with its output."""
    sheet, forcing, config = _breaking_sheet()
    out = tmp_path_factory.mktemp("whole") / "whole.nc"
    return sj.run(sheet, PARAMS, forcing, duration=1000.0, out=out, config=config, **RUN)


@pytest.mark.slow  # over 30 s on 2 CPU cores: long physics runs (issue 15, item 3)
def test_restart_from_output_equals_the_uninterrupted_run(whole, tmp_path):
    """A run of 2T equals a run of T restarted from its output for T, bit for bit (item 2)."""
    sheet, forcing, config = _breaking_sheet()
    first = sj.run(sheet, PARAMS, forcing, duration=500.0, out=tmp_path / "first.nc", config=config, **RUN)
    assert _broken(sheet, first) > 0  # bonds broke before T ...
    h = first.final_state.extra["contact"]
    assert float(np.max(np.abs(np.asarray(h.xi)))) > 0  # ... and the contact history is not trivial
    second = driver.restart(tmp_path / "first.nc", forcing=forcing, t_end=1000.0, out=tmp_path / "second.nc",
                            progress=False)
    a, b = _leaves(whole.final_state), _leaves(second.final_state)
    assert len(a) == len(b)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)  # bit for bit, every leaf of the state (history included)
    np.testing.assert_array_equal(second.positions, whole.positions[2:])
    assert _broken(sheet, second) == _broken(sheet, whole)


def test_restart_refuses_what_it_cannot_continue(tmp_path):
    sheet, forcing, config = _breaking_sheet()
    with pytest.raises(ConfigError, match="does not exist"):
        driver.restart(tmp_path / "missing.nc")
    scene_file = tmp_path / "scene.nc"
    sj.write_scene(scene_file, sheet)
    with pytest.raises(ConfigError, match="no frames"):
        driver.restart(scene_file)


@pytest.mark.slow  # over 30 s on 2 CPU cores: long physics runs (issue 15, item 3)
def test_contact_ensemble_members_equal_their_single_runs(whole):
    """Three members over the paper's three cohesion ranges (scaled down to break this small
    sheet), fracture and contact on, one compiled vmapped rollout: each member equals the same
    run made alone (float64, same dt).  Agreement is to round-off, not bitwise: the batched
    program vectorises the same arithmetic differently."""
    sheet, forcing, config = _breaking_sheet()
    members = [sj.Params(c_min=lo, c_max=hi) for lo, hi in ((3.2e3, 4.8e3), (4.0e3, 8.0e3), (4.8e3, 6.4e3))]
    assert members[1] == PARAMS  # its single run is the module's reference run
    kw = dict(duration=1000.0, output_interval=250.0, config=config)
    trajs, stats = driver.run_ensemble(sheet, members, forcing, dt=0.25, **kw)
    assert stats["members"] == 3 and stats["n_traces"] == 1
    broken = [_broken(sheet, t) for t in trajs]
    assert broken[0] > 0 and len(set(broken)) > 1  # the members break, and differently
    for m, p in enumerate(members):
        single = whole if m == 1 else sj.run(sheet, p, forcing, dt=0.25, progress=False, **kw)
        np.testing.assert_array_equal(single.bond_intact, trajs[m].bond_intact)
        # measured 2026-12-19: largest differences 9.1e-12 m and 7.7e-14 m/s (member 0; members 1
        # and 2 have bitwise-equal positions); the bounds leave about 100x for other CPUs
        np.testing.assert_allclose(trajs[m].positions, single.positions, rtol=0, atol=1e-9)
        np.testing.assert_allclose(trajs[m].velocities, single.velocities, rtol=0, atol=1e-11)


@pytest.mark.slow  # over 30 s on 2 CPU cores: long physics runs (issue 15, item 3)
def test_ensemble_output_has_a_member_dimension_and_restarts(tmp_path):
    """The ensemble's output holds every member along ``member`` with the varied values, reads
    back per member, and an ensemble restarted from its frame 1 ends where the whole one ends."""
    sheet, forcing, config = _breaking_sheet()
    members = [sj.Params(c_min=4e3, c_max=6e3), sj.Params(c_min=5e3, c_max=8e3)]
    draws = driver.cohesion_draws(sheet, [1, 2])
    kw = dict(duration=1000.0, output_interval=250.0, config=config, cohesion_u=draws)
    trajs, stats = driver.run_ensemble(sheet, members, forcing, out=tmp_path / "ens.nc", **kw)
    import netCDF4

    with netCDF4.Dataset(tmp_path / "ens.nc") as ds:
        assert len(ds.dimensions["member"]) == 2
        np.testing.assert_array_equal(ds["member_c_min"][:], [4e3, 5e3])
        assert ds["x"].dimensions == ("time", "member", "particle")
    back = sj.read_trajectory(tmp_path / "ens.nc", member=1)
    np.testing.assert_array_equal(back.positions, trajs[1].positions)
    with pytest.raises(ConfigError, match="give member"):
        sj.read_trajectory(tmp_path / "ens.nc")
    again, _ = driver.restart(tmp_path / "ens.nc", 1, forcing=forcing, out=tmp_path / "ens2.nc")
    for a, b in zip(again, trajs):
        np.testing.assert_array_equal(a.positions[-1], b.positions[-1])


@pytest.mark.slow  # over 30 s on 2 CPU cores: long physics runs (issue 15, item 3)
def test_an_interrupt_finishes_the_chunk_and_keeps_the_output(whole, tmp_path):
    """SIGINT during a chunk (sent here by the loop's own per-chunk hook, so the timing is
    deterministic): the chunk in flight is finished and written, the file is closed and readable,
    and the error says how to continue.  Restarting from that file's frame 1 -- a frame inside a
    chunk -- completes the run exactly."""
    sheet, forcing, config = _breaking_sheet()
    plan = driver.prepare(sheet, [PARAMS], forcing, config, duration=1000.0, dt=0.25, output_interval=250.0)
    out = tmp_path / "cut.nc"
    writer = driver._writer(out, sheet, plan, [PARAMS], forcing, None, False)

    def interrupt(frames):
        os.kill(os.getpid(), signal.SIGINT)
        return False

    before = signal.getsignal(signal.SIGINT)  # default_int_handler; SIG_IGN in a pytest-xdist worker
    with pytest.raises(RunInterrupted, match="continue with: resume-me") as info:
        driver.drive(plan, sheet, [PARAMS], forcing, writer=writer, on_chunk=interrupt, resume_hint="resume-me")
    assert signal.getsignal(signal.SIGINT) is before  # the handler is restored
    cut = sj.read_trajectory(out)
    assert cut.n_frames == 3  # the first frame and the 2 frames of the chunk in flight
    assert info.value.outcome.stats["steps"] == 2000
    rest = driver.restart(out, 1, forcing=forcing, out=tmp_path / "rest.nc", progress=False)
    assert rest.times[0] == whole.times[1] and rest.times[-1] == whole.times[-1]
    np.testing.assert_array_equal(rest.positions, whole.positions[1:])


def test_an_interrupt_during_compilation_stops_cleanly(tmp_path, monkeypatch):
    """SIGINT while the chunk compiles (sent from inside the build of the chunk function, so it
    arrives during the compile phase): the compile is let finish, no step is taken, the error
    says so, the output file is closed (readable, the scene and no frames) and the handlers are
    restored -- no traceback from inside XLA.  (Beams only: what is tested is the signal handling
    around a compile, and a contact + fracture chunk would take 40-60 s to compile on 2 cores.)"""
    sheet, forcing, config = _breaking_sheet()
    config = config.replace(contact=False, fracture=False)
    plan = driver.prepare(sheet, [PARAMS], forcing, config, duration=500.0, dt=0.25, output_interval=250.0)
    out = tmp_path / "compile_cut.nc"
    writer = driver._writer(out, sheet, plan, [PARAMS], forcing, None, False)
    real = driver.make_chunk

    def make_chunk_then_interrupt(*a, **kw):
        os.kill(os.getpid(), signal.SIGINT)
        return real(*a, **kw)

    monkeypatch.setattr(driver, "make_chunk", make_chunk_then_interrupt)
    before = signal.getsignal(signal.SIGINT)  # default_int_handler; SIG_IGN in a pytest-xdist worker
    with pytest.raises(RunInterrupted, match="during compilation, before its first step"):
        driver.drive(plan, sheet, [PARAMS], forcing, writer=writer, resume_hint="again")
    assert signal.getsignal(signal.SIGINT) is before  # the handler is restored
    assert sj.read_scene(out).n_active == sheet.n_active


def test_vary_options_make_the_members_and_name_bad_parts():
    from seaice_jax.cli.ensemble import parse_vary

    m = parse_vary(["c_min,c_max=32e3:48e3,40e3:56e3,48e3:64e3"])
    assert m == [{"c_min": 32e3, "c_max": 48e3}, {"c_min": 40e3, "c_max": 56e3}, {"c_min": 48e3, "c_max": 64e3}]
    assert len(parse_vary(["c_min,c_max=32e3:48e3,40e3:56e3", "E_b=4e8,6e8,8e8"])) == 6  # a product
    assert parse_vary([]) == [{}]
    with pytest.raises(ConfigError, match=r"unknown Params field\(s\) \['c_mni'\]"):
        parse_vary(["c_mni=1,2"])
    with pytest.raises(ConfigError, match="has 1 value"):
        parse_vary(["c_min,c_max=32e3,40e3"])
    with pytest.raises(ConfigError, match="not a number"):
        parse_vary(["E_b=4e8,big"])
    with pytest.raises(ConfigError, match="expected NAMES=VALUES"):
        parse_vary(["E_b"])


def test_a_run_continued_at_another_dt_keeps_the_right_clock():
    """The final state of a run at dt = 0.5 s continued at dt = 1 s: the frames are at 50, 55 and
    60 s (before the fix, the continuation counted its steps from the first run's step count with
    the new dt: 50, 105, 110 s).  A continuation at the same dt keeps the count, so it equals the
    uninterrupted run bit for bit."""
    sc = sj.sheet(4, 3, 1000.0, wall="east")
    f = sj.Forcing(wind=sj.forcing.constant(22.0, 0.0))
    a = sj.run(sc, sj.Params(), f, duration=50.0, dt=0.5, output_interval=5.0, progress=False)
    b = sj.run(sc, sj.Params(), f, duration=10.0, dt=1.0, output_interval=5.0, state=a.final_state, primed=True,
               progress=False)
    np.testing.assert_allclose(b.times, [50.0, 55.0, 60.0], rtol=0, atol=1e-9)
    whole = sj.run(sc, sj.Params(), f, duration=60.0, dt=0.5, output_interval=5.0, progress=False)
    rest = sj.run(sc, sj.Params(), f, duration=10.0, dt=0.5, output_interval=5.0, state=a.final_state, primed=True,
                  progress=False)
    np.testing.assert_array_equal(rest.times, whole.times[-3:])
    np.testing.assert_array_equal(rest.positions[-1], whole.positions[-1])


def test_extracted_frames_restart_like_the_whole_output(tmp_path):
    """``io.extract_frames`` keeps the chosen frames and only their contact history entries: the copy
    reads back the same restart record as the source's frame, is smaller, and a restart from it
    continues to the same final state, bit for bit."""
    from seaice_jax import io

    sheet, forcing, config = _breaking_sheet()
    src = tmp_path / "run.nc"
    traj = sj.run(sheet, PARAMS, forcing, duration=750.0, out=src, config=config, **RUN)
    assert _broken(sheet, traj, 2) > 0  # bonds broke by frame 2 (500 s): history entries exist
    dst = io.extract_frames(src, tmp_path / "frame2.nc", frames=[2])
    a, b = io.read_restart(src, 2), io.read_restart(dst, 0)
    assert b["schedule"] == a["schedule"] and b["config"] == a["config"]
    for k in a["frame"]:
        np.testing.assert_array_equal(b["frame"][k], a["frame"][k], err_msg=k)
    assert len(a["contact"]) == 1 and len(a["contact"][0]["xi"]) > 0
    for k in a["contact"][0]:
        np.testing.assert_array_equal(b["contact"][0][k], a["contact"][0][k], err_msg=k)
    assert dst.stat().st_size < src.stat().st_size
    with pytest.raises(ConfigError, match="frames: 9"):
        io.extract_frames(src, tmp_path / "bad.nc", frames=[9])
    with pytest.raises(ConfigError, match="exists"):
        io.extract_frames(src, dst, frames=[2])
    with pytest.raises(ConfigError, match="source file"):
        io.extract_frames(src, src)
    on = driver.restart(dst, forcing=forcing, t_end=750.0, out=tmp_path / "on.nc", progress=False)
    np.testing.assert_array_equal(on.positions[-1], traj.positions[-1])
    np.testing.assert_array_equal(on.bond_intact[-1], traj.bond_intact[-1])
