"""Polygon mass properties against closed forms and an independent quadrature."""

import numpy as np
import pytest
from scipy import integrate

from seaice_jax import geometry
from seaice_jax.errors import SceneError
from _builders import regular_polygon, square


def test_square_properties():
    a = 3.0
    p = square(1.0, 2.0, a)
    assert geometry.signed_area(p) == pytest.approx(a * a)
    np.testing.assert_allclose(geometry.centroid(p), [1.0, 2.0], atol=1e-14)
    assert geometry.polar_second_moment(p) == pytest.approx(a**4 / 6, rel=1e-13)  # (a^4/12) * 2


def test_triangle_second_moment():
    # right triangle legs b, h: polar moment about centroid = b h (b^2 + h^2) / 36
    b, h = 2.0, 5.0
    p = np.array([[0, 0], [b, 0], [0, h]], float)
    assert geometry.polar_second_moment(p) == pytest.approx(b * h * (b * b + h * h) / 36, rel=1e-13)


def test_third_moment_square_against_quadrature():
    a = 2.0
    exact, _ = integrate.dblquad(lambda y, x: (x * x + y * y) ** 1.5, -a / 2, a / 2, -a / 2, a / 2, epsabs=1e-13)
    assert geometry.third_polar_moment(square(5.0, -3.0, a)) == pytest.approx(exact, rel=1e-10)


def test_third_moment_disk_limit():
    # a 720-gon approximates a disk: integral |x|^3 dA = 2 pi R^5 / 5
    R = 1.5
    p = regular_polygon(720, R)
    assert geometry.third_polar_moment(p) == pytest.approx(2 * np.pi * R**5 / 5, rel=1e-4)


def test_clean_polygon_orients_and_rejects():
    cw = square(0, 0, 1)[::-1]
    out = geometry.clean_polygon(cw)
    assert geometry.signed_area(out) > 0
    with pytest.raises(SceneError, match="not convex"):
        geometry.clean_polygon(np.array([[0, 0], [2, 0], [1, 0.2], [2, 2], [0, 2]], float))
    with pytest.raises(SceneError, match="fewer than 3"):
        geometry.clean_polygon(np.array([[0, 0], [1, 0], [2, 0]], float))


def test_clean_polygon_keeps_close_vertices_far_from_the_origin():
    """Issue 14: the closing-vertex test was relative to the coordinates (np.allclose), so at 1e5 m a
    real vertex 1-2 m from the first one was dropped.  Tolerances are now in metres of the polygon's
    own size: 1.5 m apart survives at any offset; a repeated closing vertex still goes."""
    base = np.array([[0.0, 0.0], [3000.0, 0.0], [3000.0, 2000.0], [0.0, 2000.0], [-1.0, 1.2]])  # 1.56 m
    for offset in (0.0, 1e5, 2e6):
        v = base + offset
        out = geometry.clean_polygon(v)
        assert len(out) == 5, offset
        closed = np.vstack([v, v[:1]])
        assert len(geometry.clean_polygon(closed)) == 5, offset
        # a closing vertex off by round-off is still the same vertex
        closed[-1] += 1e-9 * max(offset, 1.0)
        assert len(geometry.clean_polygon(closed)) == 5, offset
