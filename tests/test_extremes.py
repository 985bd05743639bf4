"""Stability at the extremes (issue 13): each extreme setting either runs stably or stops with a
clear divergence message that keeps the frames so far.  The cheap cases are here; the whole table
(with the broken pack, the 60 m/s wind, float32 at 1e6 m and the mass failure) is
``benchmarks/extremes.py`` (``benchmarks/RESULTS.md``, "Stability at the extremes").

Scene: ``sj.sheet(6, 4, spacing=1000, wall="east")`` (24 polygons, 50 bonds) under a steady 22 m/s
wind towards the wall; "stable" means finite and no free particle faster than a stated fraction of
the free-drift speed ``v_fd = U sqrt(rho_a C_a / (rho_o C_o))`` (0.41 m/s at 22 m/s) at any frame.
Times are measured on the 2-core CPU with another simulation running (``-n 0``)."""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
import pytest

import seaice_jax as sj
from seaice_jax.errors import ConfigError, DivergenceError, TimestepError
from seaice_jax.scene import polygons_of

WIND = 22.0
FRAME = 10  # steps per frame


def _v_fd(p: sj.Params, u: float) -> float:
    return u * math.sqrt(p.rho_a * p.C_a / (p.rho_o * p.C_o))


def _sheet(spacing=1000.0):
    return sj.sheet(6, 4, spacing=spacing, wall="east")


def _forcing(u=WIND):
    return sj.Forcing(wind=sj.forcing.constant(u, 0.0))


def _max_free_speed(traj, scene) -> float:
    free = np.asarray(scene.active) & ~np.asarray(scene.fixed)
    return float(np.linalg.norm(traj.velocities[:, free], axis=2).max())


def _run_at(scene, params, forcing, fraction, steps, *, config=None, est=None, out=None, frame=FRAME, **kw):
    config = config or sj.Config.for_scene(scene, forcing)
    est = est or sj.stable_timestep(scene, params, forcing, config)
    dt = fraction * est.dt_max
    return sj.run(scene, params, forcing, duration=steps * dt, dt=dt, output_interval=frame * dt, config=config,
                  force=fraction > 1, out=out, progress=False, **kw), est


def _assert_stable(traj, scene, params, u, bound):
    assert np.all(np.isfinite(traj.positions)) and np.all(np.isfinite(traj.velocities))
    v = _max_free_speed(traj, scene)
    print(f"max free speed {v:.3g} m/s = {v / _v_fd(params, u):.3g} v_fd")
    assert v < bound * _v_fd(params, u)


def _assert_clean_divergence(err: DivergenceError, out, dt):
    """The message is one line naming the step, the time and how many frames the file keeps; the
    file has exactly the error's frames, all finite and before the divergence."""
    msg = str(err)
    print(msg)
    assert "\n" not in msg
    assert f"run diverged at step {err.step} (t = {err.time:.6g} s" in msg
    assert err.step > 0 and err.time == pytest.approx(err.step * dt)
    disk = sj.read_trajectory(out)
    kept = err.trajectory
    assert f"the {disk.n_frames} frames up to t = {disk.times[-1]:.6g} s are kept in {out}" in msg
    assert disk.n_frames == kept.n_frames >= 2
    np.testing.assert_array_equal(disk.positions, kept.positions)
    assert np.all(np.isfinite(disk.positions)) and np.all(np.isfinite(disk.velocities))
    assert disk.times[-1] < err.time
    # every frame before the divergence is there: frames every FRAME steps from t = 0
    assert disk.n_frames == (err.step - 1) // FRAME + 1


@pytest.fixture(scope="module")
def intact():
    scene, forcing, params = _sheet(), _forcing(), sj.Params()
    config = sj.Config.for_scene(scene, forcing)
    est = sj.stable_timestep(scene, params, forcing, config)
    assert est.limited_by == "bond modes"
    return scene, params, forcing, config, est


def test_intact_sheet_inside_the_estimate_is_stable(intact, tmp_path):
    """0.9 x the estimate, 3000 steps: measured max free speed 0.012 m/s (0.029 v_fd).  (At 1.0 x
    the same sheet diverges, cleanly, after about 2300 steps; 0.99 x runs 4000: the estimate is
    the boundary itself -- benchmarks/RESULTS.md.)"""
    scene, params, forcing, config, est = intact
    traj, _ = _run_at(scene, params, forcing, 0.9, 3000, config=config, est=est, out=tmp_path / "ok.nc")
    _assert_stable(traj, scene, params, WIND, 0.1)
    assert traj.n_frames == 301 and sj.read_trajectory(tmp_path / "ok.nc").n_frames == 301


def test_past_the_estimate_is_refused_then_diverges_cleanly(intact, tmp_path):
    """1.1 x the estimate: refused (TimestepError naming both numbers; dt_fraction > 1 is a
    ConfigError); forced, it diverges at step 65 (measured) with a clean message and file."""
    scene, params, forcing, config, est = intact
    dt = 1.1 * est.dt_max
    with pytest.raises(ConfigError, match=r"dt_fraction = 1.1: must be in \(0, 1\]"):
        sj.run(scene, params, forcing, duration=100 * dt, config=config, dt_fraction=1.1, progress=False)
    with pytest.raises(TimestepError) as e:
        sj.run(scene, params, forcing, duration=100 * dt, dt=dt, config=config, progress=False)
    assert f"{dt:.6g}" in str(e.value) and f"{est.dt_max:.6g}" in str(e.value)
    out = tmp_path / "diverged.nc"
    with pytest.raises(DivergenceError) as e:
        _run_at(scene, params, forcing, 1.1, 2000, config=config, est=est, out=out)
    assert e.value.step < 2000
    _assert_clean_divergence(e.value, out, dt)


# ----------------------------------------------------------------------------- slow: the rest of the table
BONDED = [  # (id, params, spacing, bound on max speed / v_fd: about 3 x the measured value at 0.9 x, 4000 steps)
    ("E_b x 100", sj.Params(E_b=5e10), 1000.0, 0.01),  # measured 0.0029
    ("E_b / 100", sj.Params(E_b=5e6), 1000.0, 1.0),  # 0.28
    ("particles of 10 m", sj.Params(), 10.0, 0.01),  # 0.0029
    ("particles of 20 km", sj.Params(), 20000.0, 0.4),  # 0.13
    ("ice 0.1 m thick", sj.Params(thickness=0.1), 1000.0, 0.3),  # 0.092
    ("ice 10 m thick", sj.Params(thickness=10.0), 1000.0, 0.03),  # 0.0093
]


@pytest.mark.slow  # measured 9-11 s each beside another simulation (28 s for the first when the chunk is not
# compiled yet), 78 s together: over the budget of the default selection
@pytest.mark.parametrize("case", BONDED, ids=[c[0] for c in BONDED])
def test_bonded_extremes_inside_the_estimate_are_stable(case, tmp_path):
    """E_b x 100 and / 100, particles of 10 m and 20 km, ice 0.1 m and 10 m thick: the estimate
    follows the setting (bond modes limit it), and 0.9 x it runs 4000 steps with the free ice
    slower than the case's bound."""
    _, params, spacing, bound = case
    scene, forcing = _sheet(spacing), _forcing()
    traj, est = _run_at(scene, params, forcing, 0.9, 4000, out=tmp_path / "run.nc")
    print(case[0], est)
    assert est.limited_by == "bond modes"
    _assert_stable(traj, scene, params, WIND, bound)


@pytest.mark.slow  # measured 45 s (95 s beside another simulation): the contact chunk compiles, an 8000-step spin-up
def test_broken_pack_past_the_estimate_is_stable():
    """The sheet without bonds, pressed against the wall (8000 steps at 0.5 x the contact estimate),
    then 2000 steps at 1.1 x: stays at rest (measured max free speed 1.3e-5 m/s = 3e-5 v_fd over 4000
    steps).  The bound, 1e-3 v_fd, fails at 1.5 x, where the pack starts to jitter (0.0048 m/s =
    0.012 v_fd, benchmarks/RESULTS.md) without the run stopping."""
    base = _sheet()
    loose = sj.scene_from_polygons(polygons_of(base), fixed=base.fixed, bonds="none")
    forcing, params = _forcing(), sj.Params()
    config = sj.Config.for_scene(loose, forcing)
    assert config.contact
    est = sj.stable_timestep(loose, params, forcing, config)
    assert est.limited_by == "contact stiffness"
    spin, _ = _run_at(loose, params, forcing, 0.5, 8000, config=config, est=est)
    state = spin.final_state
    # a new run segment at the new dt (time = time0 + step dt: the spin-up's step count would go on)
    state = state.replace(time0=state.time, step=jnp.zeros_like(state.step))
    assert int(np.sum(np.asarray(state.extra["contact"].f_n) > 0)) > 10  # pressed
    traj, _ = _run_at(loose, params, forcing, 1.1, 2000, config=config, est=est, state=state, primed=True)
    assert traj.times[0] == pytest.approx(8000 * 0.5 * est.dt_max)
    assert traj.times[-1] == pytest.approx(traj.times[0] + 2000 * 1.1 * est.dt_max)
    _assert_stable(traj, loose, params, WIND, 1e-3)


def _full_model_run(params, forcing, steps, state=None, spacing=1000.0):
    scene = _sheet(spacing)
    config = sj.Config.for_scene(scene, forcing, fracture=True)
    assert config.contact and config.fracture
    traj, est = _run_at(scene, params, forcing, 0.9, steps, config=config, frame=1, state=state)
    real = np.asarray(scene.bond_active)
    return scene, traj, (traj.bond_intact & real).sum(axis=1)


def _pairs_in_contact(traj) -> int:
    return int(np.sum(np.asarray(traj.final_state.extra["contact"].f_n) > 0))


@pytest.mark.slow  # measured 65 s: compiles the fracture + contact chunk, 4000 steps of one frame each
def test_sixty_metre_per_second_wind_breaks_the_ice_and_stays_stable():
    """Particles of 5 km (a 25 km fetch to the wall), fracture and contact on, 4000 steps at 0.9 x the
    estimate (contact-limited, 1.34 s): measured 27 of the 50 bonds break, 16 pairs carry contact
    at the end, max free speed 0.87 m/s = 0.78 v_fd (v_fd = 1.11 m/s at 60 m/s).  (With 1 km
    particles nothing breaks: the 35 kPa at the wall is inside the envelope.)"""
    params, forcing = sj.Params(), _forcing(60.0)
    scene, traj, intact_n = _full_model_run(params, forcing, 4000, spacing=5000.0)
    print("intact bonds at the end", intact_n[-1], "of", intact_n[0], "; pairs in contact", _pairs_in_contact(traj))
    assert 0 < intact_n[-1] < intact_n[0] and _pairs_in_contact(traj) > 0
    _assert_stable(traj, scene, params, 60.0, 1.5)


@pytest.mark.slow  # measured 9-12 s after the test above (whose chunk it reuses from the cache), about 60 s alone
def test_every_bond_breaking_at_once_stays_finite_and_contact_takes_over():
    """Cohesion 1-2 Pa and cut-offs +-10 Pa, a random 1 cm prestrain: measured 41 of the 50 bonds
    break at the first fracture test and the other 9 at the second (the side rule breaks one side of
    a failing particle per test); the run stays finite and the pack rests on contact."""
    scene = _sheet()
    weak = sj.Params().replace(c_min=1.0, c_max=2.0, sigma_Nt=10.0, sigma_Nc=-10.0)
    free = np.asarray(scene.active) & ~np.asarray(scene.fixed)
    u0 = np.where(free[:, None], np.random.default_rng(0).normal(size=(scene.n_particles, 2)) * 0.01, 0.0)
    state = sj.initial_state(scene, jnp.float64).replace(u=jnp.asarray(u0))
    scene, traj, intact_n = _full_model_run(weak, _forcing(), 300, state=state)
    print("intact bonds after steps 0..4:", intact_n[:5])
    assert intact_n[0] == scene.n_active_bonds and intact_n[1] < 0.5 * intact_n[0] and intact_n[5] == 0
    _assert_stable(traj, scene, weak, WIND, 0.1)
    assert _pairs_in_contact(traj) > 10  # contact holds the pack


@pytest.mark.slow  # measured 25 s: the float32 chunk compiles, and three estimates
def test_float32_at_a_million_metres_agrees_with_float64(tmp_path):
    """The sheet shifted by (1e6, 1e6) m, 4000 steps at 0.9 x the estimate in float64 and float32:
    the float32 displacements agree with float64: measured max |x32 - x64| = 2.0e-8 m of a 0.163 m
    displacement, 1.25e-7 relative (float32 round-off; a position in float32 at 1e6 m would be
    rounded to 0.0625 m).  Bound 1e-5: eighty times the measurement, far below the ~0.06 m / 0.163 m
    that float32 positions at 1e6 m would give."""
    base = _sheet()
    act = np.asarray(base.bond_active)
    pairs = [(int(i), int(j)) for i, j in zip(np.asarray(base.bond_i)[act], np.asarray(base.bond_j)[act])]
    scene = sj.scene_from_polygons([p + 1e6 for p in polygons_of(base)], fixed=base.fixed, bonds=pairs)
    forcing, params = _forcing(), sj.Params()
    est = sj.stable_timestep(scene, params, forcing)
    disp = {}
    for prec in ("float64", "float32"):
        config = sj.Config.for_scene(scene, forcing, precision=prec)
        traj, _ = _run_at(scene, params, forcing, 0.9, 4000, config=config, est=est)
        assert traj.final_state.u.dtype == np.dtype(prec)
        _assert_stable(traj, scene, params, WIND, 0.1)
        disp[prec] = traj.positions[-1] - traj.positions[0]
    free = np.asarray(scene.active) & ~np.asarray(scene.fixed)
    a, b = disp["float64"][free], disp["float32"][free]
    rel = np.abs(a - b).max() / np.abs(a).max()
    print(f"float32 vs float64 at 1e6 m: max |dx| {np.abs(a - b).max():.3g} m of {np.abs(a).max():.3g} m, "
          f"relative {rel:.3g}")
    assert rel < 1e-5
