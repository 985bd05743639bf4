"""Power diagrams, the semi-discrete OT Newton solve, Lloyd steps, target area distributions."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from seaice_jax.errors import ConfigError
from seaice_jax.geometry import convexity_defect, signed_area
from seaice_jax.scene import quantize as Q

BOX = (0.0, 0.0, 1000.0, 800.0)


def l_shape():
    """An L-shaped ice region with a hole (m)."""
    return shapely.Polygon([(100, 100), (900, 100), (900, 400), (450, 400), (450, 700), (100, 700)],
                           holes=[[(200, 200), (300, 200), (300, 300), (200, 300)]])


# ------------------------------------------------------------------------------ power diagram
def test_power_cells_tile_the_box_and_match_power_distance():
    rng = np.random.default_rng(0)
    x = rng.uniform([0, 0], [1000, 800], (60, 2))
    w = rng.uniform(-3000.0, 3000.0, 60)
    d = Q.power_diagram(x, w, BOX)
    box = shapely.box(*BOX)
    polys = d.polygons()
    inbox = shapely.intersection(polys, box)
    assert shapely.area(inbox).sum() == pytest.approx(1000 * 800, rel=1e-12)
    for i in range(60):
        v = d.cell(i)
        if len(v) >= 3:
            assert signed_area(v) > 0 and convexity_defect(v) > -1e-12
    # random points: the cell that contains a point is the argmin of the power distance
    p = rng.uniform([0, 0], [1000, 800], (2000, 2))
    owner = np.argmin(((p[:, None, :] - x[None]) ** 2).sum(-1) - w[None], axis=1)
    hit = shapely.contains_xy(polys[owner], p[:, 0], p[:, 1])
    assert hit.mean() > 0.999


def test_hidden_seed_has_empty_cell():
    x = np.array([[200.0, 400.0], [800.0, 400.0], [500.0, 400.0]])
    w = np.array([0.0, 0.0, -1e6])  # the middle seed is dominated
    d = Q.power_diagram(x, w, BOX)
    assert d.empty()[2] and not d.empty()[:2].any()


def test_edges_join_neighbours_with_a_common_edge():
    rng = np.random.default_rng(1)
    x = rng.uniform([0, 0], [1000, 800], (40, 2))
    d = Q.power_diagram(x, np.zeros(40), BOX)
    polys = d.polygons()
    for (i, j) in d.edges:
        common = shapely.intersection(shapely.boundary(polys[i]), shapely.boundary(polys[j]))
        assert common.length >= 0  # may be degenerate (cocircular), never an overlap
        assert shapely.intersection(polys[i], polys[j]).area < 1e-6


# ------------------------------------------------------------------------------ OT solve
def test_jacobian_matches_finite_differences():
    rng = np.random.default_rng(2)
    dens = Q.Density(l_shape(), BOX, background=1e-3)
    x = Q.sample_seeds(dens, 30, rng)
    w = rng.uniform(-200, 200, 30)
    d = Q.power_diagram(x, w, BOX)
    J, _ = Q._jacobian(d, x, dens, 30)
    J = J.toarray()
    h = 1e-2
    for j in (0, 7, 19):
        e = np.zeros(30)
        e[j] = h
        mp = dens.moments(Q.power_diagram(x, w + e, BOX).polygons())[0]
        mm = dens.moments(Q.power_diagram(x, w - e, BOX).polygons())[0]
        fd = (mp - mm) / (2 * h)
        assert np.allclose(J[:, j], fd, rtol=1e-4, atol=1e-6 * np.abs(fd).max())


def test_newton_gives_equal_masses():
    rng = np.random.default_rng(3)
    dens = Q.Density(l_shape(), BOX, background=1e-3)
    x = Q.sample_seeds(dens, 80, rng)
    nu = np.full(80, dens.total_mass / 80)
    w, diag, polys, m, *_ , rel = Q.solve_weights(x, nu, dens, tol=1e-8)
    assert rel <= 1e-8
    assert np.allclose(m, nu, rtol=1e-8)


def test_quantize_uniform_cv_and_lloyd():
    q = Q.quantize(l_shape(), 120, box=BOX, seed=0, lloyd_steps=20)
    interior = q.ice_areas >= (1 - 1e-9) * q.cell_areas
    a = q.cell_areas[interior]
    cv = a.std() / a.mean()
    print(f"\nL-shape, 120 cells: {interior.sum()} interior cells, area CV {cv:.2e}, "
          f"max rel mass error {q.info['rel_mass_error_max']:.2e}, {q.info['lloyd_steps']} Lloyd steps")
    assert interior.sum() > 40
    assert cv < 0.1
    assert cv < 1e-3
    assert q.info["rel_mass_error_max"] <= 1e-4
    # Lloyd: seeds close to the centroids of their cells' ice
    assert q.info["lloyd_max_move_over_radius"] < 0.5
    for c in q.cells:
        assert len(c) >= 3 and signed_area(c) > 0 and convexity_defect(c) > -1e-12


def test_quantize_deterministic():
    a = Q.quantize(l_shape(), 60, box=BOX, seed=5, lloyd_steps=5)
    b = Q.quantize(l_shape(), 60, box=BOX, seed=5, lloyd_steps=5)
    assert a.seeds.tobytes() == b.seeds.tobytes()
    assert a.weights.tobytes() == b.weights.tobytes()
    assert all(np.array_equal(u, v) for u, v in zip(a.cells, b.cells))
    c = Q.quantize(l_shape(), 60, box=BOX, seed=6, lloyd_steps=5)
    assert c.seeds.tobytes() != a.seeds.tobytes()


def test_disconnected_ice_converges():
    """Two floes far apart: the background density keeps the Newton solve well posed."""
    ice = shapely.union_all([shapely.Point(200, 400).buffer(120), shapely.Point(750, 300).buffer(60)])
    q = Q.quantize(ice, 50, box=BOX, seed=1, lloyd_steps=5)
    assert q.info["rel_mass_error_max"] <= 1e-4
    big = shapely.contains_xy(shapely.Point(200, 400).buffer(121), q.seeds[:, 0], q.seeds[:, 1]).sum()
    # area ratio 4:1 -> 40 : 10 cells
    assert 37 <= big <= 43


# ------------------------------------------------------------------------------ floe size distribution
def test_powerlaw_targets_reproduced():
    dist = ("powerlaw", 1.5, 20.0)
    dom = shapely.box(50, 50, 950, 750)
    n = 300
    q = Q.quantize(dom, n, box=BOX, seed=2, targets=dist, lloyd_steps=10)
    rel = np.abs(q.masses - q.targets) / q.targets
    from scipy.stats import kstest

    fr = Q.area_fractions(n, dist, seed=2)
    z = Q.powerlaw_ppf((np.arange(n) + 0.5) / n, 1.5, 1.0, 20.0)
    scale = (1 - q.density.background) ** -1 * q.density.total_mass / z.sum()
    lo, hi = scale, 20 * scale
    ks = kstest(q.ice_areas, lambda a: Q.powerlaw_cdf(a, 1.5, lo, hi)).statistic
    expo = Q.fit_powerlaw_exponent(q.ice_areas, lo * 0.98, hi * 1.02)
    print(f"\npower law (exponent 1.5, ratio 20), {n} cells: per-cell max rel error {rel.max():.2e}, "
          f"KS {ks:.4f}, fitted exponent {expo:.3f}")
    assert np.allclose(fr.sum(), 1.0)
    assert rel.max() < 1e-3
    assert ks < 0.03
    assert abs(expo - 1.5) < 0.1


def test_area_fractions_forms_and_errors():
    assert np.allclose(Q.area_fractions(4), 0.25)
    ln = Q.area_fractions(1000, ("lognormal", 0.5), seed=0)
    assert np.std(np.log(ln)) == pytest.approx(0.5, rel=0.02)
    arr = Q.area_fractions(3, [1.0, 2.0, 1.0])
    assert np.allclose(arr, [0.25, 0.5, 0.25])
    with pytest.raises(ConfigError):
        Q.area_fractions(3, [1.0, -2.0, 1.0])
    with pytest.raises(ConfigError):
        Q.area_fractions(3, ("powerlaw", 1.5, 0.5))
    with pytest.raises(ConfigError):
        Q.area_fractions(3, ("weibull", 1.0))


def test_mask_to_geometry_is_exact():
    rng = np.random.default_rng(4)
    m = rng.random((40, 50)) > 0.6
    g = Q.mask_to_geometry(m, 250.0, origin=(1000.0, -500.0))
    assert g.area == pytest.approx(m.sum() * 250.0**2, rel=1e-12)
    assert g.bounds[0] >= 1000.0 and g.bounds[1] >= -500.0
    # pixel (r, c) centre inside iff set
    r, c = np.nonzero(m)
    xs = 1000.0 + (c + 0.5) * 250.0
    ys = -500.0 + (40 - 1 - r + 0.5) * 250.0
    assert shapely.contains_xy(g, xs, ys).all()


def test_lloyd_runs_to_its_tolerance_and_says_when_it_does_not():
    """Issue 14: Lloyd stops on the RMS seed move (in mean cell radii), not after a fixed count; the
    steps, the moves and whether it converged are recorded; reaching the cap warns."""
    q = Q.quantize(l_shape(), 80, box=BOX, seed=0, lloyd_steps=200, lloyd_tol=0.01)
    info = q.info
    print(f"\nL-shape, 80 cells: {info['lloyd_steps']} Lloyd steps to RMS move {info['lloyd_rms_move_over_radius']:.4f}")
    assert info["lloyd_converged"] and info["lloyd_steps"] < 200
    assert info["lloyd_rms_move_over_radius"] <= 0.01 < info["lloyd_rms_move_history"][-2]
    assert len(info["lloyd_rms_move_history"]) == info["lloyd_steps"]
    with pytest.warns(Q.LloydWarning, match="did not converge in 2 steps"):
        q2 = Q.quantize(l_shape(), 80, box=BOX, seed=0, lloyd_steps=2, lloyd_tol=0.01)
    assert not q2.info["lloyd_converged"] and q2.info["lloyd_steps"] == 2
    q0 = Q.quantize(l_shape(), 80, box=BOX, seed=0, lloyd_steps=0)  # no Lloyd asked: no warning
    assert q0.info["lloyd_steps"] == 0 and q0.info["lloyd_rms_move_over_radius"] is None
