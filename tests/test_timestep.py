"""Stability at the extremes (issue 2, item 6) and the stable-timestep estimate."""

import numpy as np
import pytest

import seaice_jax as sj
from seaice_jax import runconfig
from seaice_jax.errors import DivergenceError, TimestepError
from seaice_jax.timestep import critical_h


def _amplification(h, zeta):
    """One damped mode under velocity Verlet with the damping force at the half-step velocity:
    the linear map on (x, dt v, dt^2 a), exactly as step.py updates a single degree of freedom."""
    cols = []
    for x, w, b in np.eye(3):
        wh = w + 0.5 * b
        x1 = x + wh
        b1 = -h * h * x1 - 2 * zeta * h * wh
        cols.append([x1, wh + 0.5 * b1, b1])
    return np.array(cols).T


@pytest.mark.parametrize("zeta", [0.0, 0.3, 0.7, 1.25, 3.0])
def test_critical_h_is_the_stability_boundary(zeta):
    hc = critical_h(zeta)
    rho = lambda h: np.max(np.abs(np.linalg.eigvals(_amplification(h, zeta))))
    assert rho(0.99 * hc) <= 1 + 1e-12
    assert rho(1.01 * hc) > 1 + 1e-6


@pytest.fixture(scope="module")
def default_scene():
    spec = runconfig.load(runconfig.default_config_path())
    est = sj.stable_timestep(spec.scene, spec.params, spec.forcing)
    return spec, est


def test_estimate_includes_rotation_and_damping(default_scene):
    spec, est = default_scene
    assert est.omega_max > 0 and est.zeta > 0.7  # Rayleigh damping raises zeta of the fastest mode
    assert est.dt_max == pytest.approx(critical_h(est.zeta) / est.omega_max)


def test_half_the_estimate_runs(default_scene):
    spec, est = default_scene
    tr = sj.run(spec.scene, spec.params, spec.forcing, duration=2000 * 0.5 * est.dt_max,
                dt=0.5 * est.dt_max, progress=False)
    assert np.all(np.isfinite(tr.positions)) and np.abs(tr.velocities).max() < 1.0


def test_estimate_is_sharp(default_scene):
    """Measured on the default scene: 3000 steps at 1.00x the estimate stay bounded, 1.03x
    diverges after ~430 steps, 1.1x after ~160.  Here: 0.97x is stable, 1.1x diverges."""
    spec, est = default_scene
    ok = sj.run(spec.scene, spec.params, spec.forcing, duration=3000 * 0.97 * est.dt_max,
                dt=0.97 * est.dt_max, force=True, progress=False)
    assert np.abs(ok.velocities).max() < 1.0
    with pytest.raises(DivergenceError):
        sj.run(spec.scene, spec.params, spec.forcing, duration=3000 * 1.1 * est.dt_max,
               dt=1.1 * est.dt_max, force=True, progress=False)


def test_three_times_the_estimate_is_refused(default_scene):
    spec, est = default_scene
    with pytest.raises(TimestepError) as e:
        sj.run(spec.scene, spec.params, spec.forcing, duration=3600.0, dt=3 * est.dt_max, progress=False)
    msg = str(e.value)
    assert f"{3 * est.dt_max:.6g}" in msg and f"{est.dt_max:.6g}" in msg  # both numbers


def test_forced_divergence_stops_with_message_and_keeps_output(default_scene, tmp_path):
    spec, est = default_scene
    out = tmp_path / "diverged.nc"
    dt = 3 * est.dt_max
    with pytest.raises(DivergenceError) as e:
        sj.run(spec.scene, spec.params, spec.forcing, duration=400 * dt, dt=dt, output_interval=2 * dt,
               force=True, out=out, progress=False)
    err = e.value
    msg = str(err)
    assert "diverged at step" in msg and f"particle {err.particle}" in msg and "frames up to" in msg
    assert err.step > 0 and err.time == pytest.approx(err.step * dt)
    kept = err.trajectory
    assert kept.n_frames >= 2 and np.all(np.isfinite(kept.positions))
    on_disk = sj.read_trajectory(out)
    assert on_disk.n_frames == kept.n_frames  # the file has every frame before the divergence
    np.testing.assert_allclose(on_disk.positions, kept.positions)
    assert on_disk.times[-1] < err.time


@pytest.mark.slow  # over 30 s on 2 CPU cores: long physics runs (issue 15, item 3)
def test_float32_agrees_with_float64_on_the_default_scene(default_scene):
    """Measured (6 h of the default scene, dt = 0.7 s, 31k steps): max |x32 - x64| / max |x64|
    = 4.2e-7 (1.5e-6 over 12 h).  Before the bond extension was written without cancellation (bonds._kinematics)
    it was 2.9e-4: ``|d| - L0`` in float32 loses eps * L0 = 1e-4 m on a 2 km bond.  What is left is
    the float32 accumulation of ``u += dt v``.  Tolerance 2e-5: ten times the measurement, far
    below the 3e-4 that the cancellation would give, so the test guards against its return."""
    spec, est = default_scene
    out = {}
    for prec in ("float64", "float32"):
        cfg = sj.Config.for_scene(spec.scene, spec.forcing, precision=prec)
        tr = sj.run(spec.scene, spec.params, spec.forcing, duration=6 * 3600.0, dt=0.7, config=cfg,
                    output_interval=3 * 3600.0, progress=False)
        assert tr.final_state.u.dtype == np.dtype(prec)
        out[prec] = tr.positions[-1] - tr.positions[0]
    free = np.asarray(spec.scene.active & ~spec.scene.fixed)
    a, b = out["float64"][free], out["float32"][free]
    rel = np.abs(a - b).max() / np.abs(a).max()
    print("float32 vs float64 relative displacement difference", rel)
    assert rel < 2e-5


@pytest.mark.parametrize("contact", [False, True])
def test_frame_schedule_keeps_the_timestep(contact):
    """The automatic dt shrinks only as far as needed to end on ``duration`` (a regression: rounding
    the steps per frame down once made a 1,800 s contact run take two frames at half the dt), and a
    given dt is kept, the run covering ``duration`` with less than one step per frame beyond it."""
    from seaice_jax.driver import frame_schedule

    cfg = sj.Config(contact=contact, precision="float32")
    rng = np.random.default_rng(3)
    cases = [(1800.0, 0.3205, 1800.0), (36 * 3600.0, 0.3205, 1800.0), (7.0, 3.0, 1800.0)]
    cases += [(rng.uniform(100, 2e5), rng.uniform(0.05, 5.0), rng.uniform(10, 5e4)) for _ in range(300)]
    for duration, dt, interval in cases:
        d, n, c = frame_schedule(cfg, duration, dt, interval, exact_dt=False)
        spf = c.steps_per_frame
        assert n == max(1, round(duration / interval)) and n % c.frames_per_chunk == 0
        assert n * spf * d == pytest.approx(duration, rel=1e-12)
        assert d <= dt * (1 + 1e-12)
        # per frame at most one step, plus one per rebuild period, is added to reach the multiple
        rebuilds = spf // c.contact_rebuild_steps if contact else 0
        assert d >= dt * (1 - (1 + rebuilds) / spf) - 1e-12
        if contact:
            assert spf % c.contact_rebuild_steps == 0
            assert c.contact_rebuild_steps * d <= 600.0 + d
        d2, n2, c2 = frame_schedule(cfg, duration, dt, interval, exact_dt=True)
        assert d2 == dt and n2 == n
        assert duration <= n2 * c2.steps_per_frame * dt < duration + n2 * (1 + rebuilds) * dt
    d, _, _ = frame_schedule(sj.Config(contact=True, precision="float32"), 1800.0, 0.3205, 1800.0, exact_dt=False)
    assert d > 0.32
