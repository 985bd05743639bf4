"""The channel analysis scripts (experiments/channel/summarize.py, figures.py, ensemble_summary.py;
issue 12): the bottom-arch crossing measure, the Mohr-Coulomb envelope drawn in Fig 5c against the
closed-form strengths, and a compact summary written and read back.  Toy scenes only, no run."""

from __future__ import annotations

import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from _paths import load_script

CHANNEL = Path(__file__).resolve().parents[1] / "experiments" / "channel"


def _load(name):
    return load_script(f"experiments/channel/{name}.py", f"channel_{name}")


summarize = _load("summarize")
figures = _load("figures")


def _toy_scene():
    """Four unit-area square particles: one of the outlet (y = 40 km), two of the channel
    (y = 100 km), one fixed wall particle (y = 100 km)."""
    x_ref = np.array([[70e3, 40e3], [70e3, 100e3], [72e3, 100e3], [10e3, 100e3]])
    return SimpleNamespace(x_ref=x_ref, area=np.array([4e6, 4e6, 5e6, 4e6]), active=np.ones(4, bool),
                           fixed=np.array([False, False, False, True]))


def test_arch_crossing_counts_only_ice_from_north_of_the_exit():
    sc = _toy_scene()
    assert summarize.arch_crossing_km2(sc, sc.x_ref) == 0.0  # at rest: the arch holds
    pos = sc.x_ref.copy()
    pos[0, 1] = -20e3  # the outlet's own ice leaving the domain: not an arch failure
    assert summarize.arch_crossing_km2(sc, pos) == 0.0
    pos[2, 1] = 79.9e3  # a channel particle just south of the exit
    assert summarize.arch_crossing_km2(sc, pos) == pytest.approx(5.0)
    pos[3, 1] = 10e3  # a fixed wall particle never counts (it cannot move; here moved by hand)
    assert summarize.arch_crossing_km2(sc, pos) == pytest.approx(5.0)
    pos[1, 1] = 80.0e3  # exactly on the exit line: not south of it
    assert summarize.arch_crossing_km2(sc, pos) == pytest.approx(5.0)


@pytest.mark.parametrize("c", [40e3, 56e3])
def test_fig5_envelope_is_the_closed_form_envelope(c):
    """The zero contour of Fig 5c is drawn from fracture.mohr_coulomb_margin; check it crosses the
    axes where eqs. 5-9 say: uniaxial compression fails at sigma_c = 2c / (sqrt(mu^2 + 1) - mu),
    uniaxial tension at sigma_c / q with q = (sqrt(mu^2 + 1) + mu)^2."""
    from seaice_jax.params import Params

    p = Params()
    params = {k: float(getattr(p, k)) for k in Params.info()}
    s2, s1, m = figures.envelope_grid(params, c, 400.0, n=1601)  # 0.5 kPa grid
    root = np.sqrt(p.mu**2 + 1.0)
    sigma_c, q = 2.0 * c / (root - p.mu) / 1e3, (root + p.mu) ** 2
    h = s2[0, 1] - s2[0, 0]
    # along sigma_1 = 0 (row of the grid where s1 == 0): the margin changes sign at sigma_2 = -sigma_c
    row = np.argmin(np.abs(s1[:, 0]))
    line = m[row]
    inside = np.flatnonzero(line < 0)
    assert s2[row, inside.min()] == pytest.approx(-sigma_c, abs=h)
    # along sigma_2 = 0 (column where s2 == 0; sigma_1 >= 0): the sign change is at sigma_1 = sigma_c / q
    col = np.argmin(np.abs(s2[0]))
    up = m[:, col]
    ok = np.flatnonzero((up < 0) & (s1[:, col] >= 0))
    assert s1[ok.max(), col] == pytest.approx(sigma_c / q, abs=h)
    # below the diagonal the grid is not a principal-stress state: left blank
    assert np.all(np.isnan(m[s1 < s2]))


def test_summary_round_trip(tmp_path):
    """summarize.py's frame file and the scene file read back by figures.load (fingerprint checked)."""
    sys.path.insert(0, str(CHANNEL.parent / "nares"))
    import snapshots

    sc = _toy_scene()
    verts = np.array([[-1e3, -1e3], [1e3, -1e3], [1e3, 1e3], [-1e3, 1e3]])
    scene = SimpleNamespace(**vars(sc), vertices=np.repeat(verts[None], 4, 0), n_vertices=np.full(4, 4),
                            bond_i=np.array([1]), bond_j=np.array([2]), bond_active=np.array([True]))
    snapshots.write_scene_npz(tmp_path / "toy_scene.npz", scene, name="channel")
    t = np.array([0.0, 3600.0])
    pos = np.stack([sc.x_ref, sc.x_ref + 10.0]).astype(np.float32)
    intact = np.array([[True], [False]])
    np.savez_compressed(tmp_path / "toy_frames.npz", time_s=t, positions=pos, theta=np.zeros((2, 4), np.float32),
                        velocity=np.zeros((2, 4, 2), np.float32), sigma_1=np.zeros((2, 4), np.float32),
                        sigma_2=np.zeros((2, 4), np.float32),
                        bond_intact_packed=np.stack([np.packbits(b) for b in intact]), n_bonds=np.int64(1),
                        fingerprint=np.array(snapshots.scene_fingerprint(scene)))
    (tmp_path / "toy.json").write_text('{"frames": []}')
    s, fr, meta = figures.load(tmp_path, "toy")
    assert fr["bond_intact"].tolist() == intact.tolist()
    assert figures.frame_index(fr, 1.0, "test") == 1
    with pytest.raises(SystemExit, match="no frame of the summary"):
        figures.frame_index(fr, 2.0, "test")
    row = summarize.frame_row(s, 3600.0, fr["positions"][1].astype(np.float64), fr["velocity"][1], fr["bond_intact"][1])
    assert row["broken_bonds"] == 1 and row["floes"] == 3  # three free particles, the one bond broken


def test_local_calibration_step_meets_the_coulomb_model():
    """calibration/local_equal_strength.py: mu_of_q inverts eq. 8, and one step lands on the targets
    when the peaks follow the Coulomb line (T = a s / r, C = b s r, r = sqrt(q(mu)))."""
    m = load_script("calibration/local_equal_strength.py", "cal_local_eq")
    for mu in (0.0, 0.3, 0.7, 1.5):
        assert m.mu_of_q(m.coulomb_q(mu)) == pytest.approx(mu, abs=1e-12)
    assert m.coulomb_q(0.7) == pytest.approx((np.sqrt(1.49) + 0.7) ** 2, rel=1e-14)
    a, b = 3.3e3, 2.1e4  # any material constants

    def peaks(s, mu):
        r = np.sqrt(m.coulomb_q(mu))
        return a * s / r, b * s * r

    t_target, c_target = peaks(3.0, 0.9)
    s1, mu1 = m.next_step(1.0, 0.7, *peaks(1.0, 0.7), t_target, c_target)
    assert (s1, mu1) == (pytest.approx(3.0, rel=1e-12), pytest.approx(0.9, rel=1e-12))
