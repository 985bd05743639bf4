"""Host-side diagnostics of the experiments: ice export through a gate, profiles along a transect."""

from __future__ import annotations

import numpy as np
import pytest

import seaice_jax as sj
from seaice_jax import diagnostics

KM = 1000.0


def _squares(centres, fixed=None):
    polys = [np.array([[x - 500, y - 500], [x + 500, y - 500], [x + 500, y + 500], [x - 500, y + 500]])
             for x, y in centres]
    return sj.scene_from_polygons(polys, fixed=fixed, bonds="none")


def test_exported_area_counts_free_ice_past_the_gate():
    # a column of four 1 km^2 squares above a gate at y = 0, the top one fixed, moved down 2 km
    centres = [(0.0, (k + 0.5) * KM) for k in range(4)]
    scene = _squares(centres, fixed=[False, False, False, True])
    x0 = np.array(centres)
    frames = np.stack([x0 - [0.0, d * KM] for d in (0.0, 1.0, 2.0, 3.7)])
    out = diagnostics.exported_area(scene, frames, point=(0.0, 0.0), normal=(0.0, -1.0))
    # centroids past y = 0: none, then 1 (y = -0.5 km), 2, 3 free squares (the fixed one never counts)
    np.testing.assert_allclose(out, np.array([0.0, 1.0, 2.0, 3.0]) * KM**2, rtol=1e-12)
    # one frame: the area downstream, no subtraction; the normal's length does not matter
    assert diagnostics.exported_area(scene, frames[2], (0.0, 0.0), (0.0, -7.0)) == pytest.approx(2 * KM**2)
    with pytest.raises(ValueError, match="normal"):
        diagnostics.exported_area(scene, frames, (0.0, 0.0), (0.0, 0.0))


def test_transect_recovers_a_linear_profile():
    # a 10 x 3 grid of 1 km squares; a field linear in x; a transect along the middle row
    centres = [((i + 0.5) * KM, (j + 0.5) * KM) for j in range(3) for i in range(10)]
    scene = _squares(centres)
    x = np.array(centres)
    u = 2.0 * x[:, 0] + 1.0
    both = np.stack([u, -x[:, 1]], axis=1)
    s, mean, count = diagnostics.transect(scene, x, both, start=(0.0, 1.5 * KM), end=(10 * KM, 1.5 * KM),
                                          width=1.0 * KM, n_bins=10)
    np.testing.assert_allclose(s, (np.arange(10) + 0.5) * KM)
    np.testing.assert_array_equal(count, np.ones(10))           # the middle row only
    np.testing.assert_allclose(mean[:, 0], 2.0 * s + 1.0, rtol=1e-12)
    np.testing.assert_allclose(mean[:, 1], -1.5 * KM)
    # a wider band averages three rows at each x (same mean of u); finer bins than particles leave NaN
    s3, m3, c3 = diagnostics.transect(scene, x, u, (0.0, 1.5 * KM), (10 * KM, 1.5 * KM), width=3.0 * KM, n_bins=20)
    assert c3.sum() == 30 and np.isnan(m3[c3 == 0]).all()
    np.testing.assert_allclose(m3[c3 > 0], 2.0 * x[:10, 0] + 1.0, rtol=1e-12)


def _grid(nx, ny, size):
    """``nx x ny`` squares of side ``size`` [m] filling the box [0, nx size] x [0, ny size], bonded
    along their shared edges."""
    polys = [np.array([[i, j], [i + 1, j], [i + 1, j + 1], [i, j + 1]], float) * size
             for j in range(ny) for i in range(nx)]
    return sj.scene_from_polygons(polys)


def test_crack_length_is_the_broken_shared_edges_and_does_not_depend_on_particle_size():
    """A straight crack across a 3 km x 2 km box at y = 1 km is 3 km long whether the box is cut into
    1 km squares (3 of its 7 bonds broken) or 0.5 km squares (6 of its 38): the crack length is the
    sum of the broken bonds' shared edges, while the broken fraction halves with the particle size."""
    for size, n_bonds, n_cut in ((1000.0, 7, 3), (500.0, 38, 6)):
        g = _grid(int(3000 / size), int(2000 / size), size)
        real = np.asarray(g.bond_active, bool)
        assert int(real.sum()) == n_bonds
        lengths = diagnostics.bond_lengths(g)
        np.testing.assert_allclose(lengths[real], size, rtol=1e-9)  # every bond one whole edge
        assert np.all(lengths[~real] == 0.0)
        x = np.asarray(g.x_ref)
        bi, bj = np.asarray(g.bond_i), np.asarray(g.bond_j)
        across = real & ((x[bi, 1] < 1000.0) != (x[bj, 1] < 1000.0))  # bonds that straddle y = 1 km
        assert int(across.sum()) == n_cut
        intact = real & ~across
        assert diagnostics.crack_length(g, intact) == pytest.approx(3000.0, rel=1e-9)
        assert diagnostics.crack_length(g, intact, lengths) == pytest.approx(3000.0, rel=1e-9)
        assert diagnostics.crack_length(g, real) == 0.0
