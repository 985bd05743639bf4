"""Optimal quantization of the ice: Lloyd iterations of an equal-mass power (Laguerre) diagram.

The ice is a density ``rho`` on the plane: 1 on the ice region ``D`` (a polygon, e.g. the exact
union of the ice pixels of a mask), a small ``background`` on the rest of the bounding box
(the Newton solve of ``docs/model.md`` 9.2 needs a density with connected support to be well posed;
the background keeps it connected when the ice is broken into many floes, and takes a fraction
``background A_water / A_ice`` of the mass, 1e-3 by default).

Power diagram.  Seeds ``x_i [N, 2]`` (m) and weights ``w_i [N]`` (m^2) define the cells
``Lag_i = {x : |x - x_i|^2 - w_i <= |x - x_j|^2 - w_j  for all j}``.  They are computed exactly
as convex polygons: the lower convex hull of the lifted points ``(x_i, |x_i|^2 - w_i)`` (scipy's
Qhull) is the regular triangulation; the power centre of each triangle is read off its plane;
the cell of ``i`` is the polygon of the power centres of the triangles around ``i``.  Four far
points (ten box sizes away) bound every cell; cells are clipped to the box at the end.

Equal mass.  The weights solve the semi-discrete optimal-transport dual (Kitagawa, Merigot and
Thibert 2019; ``docs/model.md`` 9.2): ``m_i(w) = integral_{Lag_i(w)} rho = nu_i`` with the damped
Newton method of KMT (their Algorithm 1): the Jacobian is the weighted graph Laplacian
``dm_i/dw_j = -L_ij / (2 |x_i - x_j|)`` (``L_ij`` the rho-weighted length of the common edge; the
1/2 from the cost ``|x - y|^2``), ``dm_i/dw_i = sum_j L_ij / (2 |x_i - x_j|)``, solved with a sparse LU (scipy ``spsolve``); the step
is halved until every cell keeps at least half the smaller of its initial and target masses and
the mismatch norm has decreased by the factor ``1 - alpha/2``.

Lloyd.  After each solve every seed moves to the rho-weighted centroid of its cell
(``docs/model.md`` 9.3, step shrunk by 0.75 until every seed is in the box); the weights are warm
started.  The last diagram is solved to ``tol``.

Exact integrals use shapely (GEOS): cells entirely inside or outside ``D`` are found with
prepared predicates; the others are intersected with ``D`` cut into small pieces (a quadtree of
at most ``max_piece_vertices`` vertices per piece, indexed by an STRtree).

Everything is deterministic given the inputs and ``seed`` (numpy ``default_rng``, Qhull and GEOS
are deterministic).
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.spatial import ConvexHull

from ..errors import ConfigError, SceneError


def _shapely():
    try:
        import shapely
    except ImportError as e:  # pragma: no cover - shapely ships with the test/scene extras
        raise ConfigError("scene building needs shapely >= 2.0 (pip install shapely)") from e
    return shapely


# ================================================================================ domains
def mask_to_geometry(mask: np.ndarray, pixel_size: float, origin=(0.0, 0.0)):
    """The exact union of the True pixels of ``mask [H, W]`` as a shapely (Multi)Polygon [m].

    Pixel ``(r, c)`` is the square ``[x0 + c s, x0 + (c+1) s] x [y0 + (H-1-r) s, y0 + (H-r) s]``
    (row 0 at the top, ``origin = (x0, y0)`` the lower-left corner of the image).  The area of
    the result is exactly ``mask.sum() s^2``.
    """
    shapely = _shapely()
    m = np.asarray(mask, dtype=bool)
    h, w = m.shape
    s = float(pixel_size)
    x0, y0 = float(origin[0]), float(origin[1])
    if not m.any():
        return shapely.Polygon()
    pad = np.zeros((h, w + 2), np.int8)
    pad[:, 1:-1] = m
    dm = np.diff(pad, axis=1)
    r0, c0 = np.nonzero(dm == 1)
    r1, c1 = np.nonzero(dm == -1)
    boxes = shapely.box(x0 + c0 * s, y0 + (h - 1 - r0) * s, x0 + c1 * s, y0 + (h - r0) * s)
    return shapely.simplify(shapely.union_all(boxes), 0.0)


def _split(geom, max_vertices: int, depth: int = 0) -> list:
    """Cut a geometry into pieces of at most ``max_vertices`` vertices (quadtree on its bounds)."""
    shapely = _shapely()
    if geom.is_empty:
        return []
    if shapely.get_num_coordinates(geom) <= max_vertices or depth > 24:
        return [geom]
    x0, y0, x1, y1 = geom.bounds
    xm, ym = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    out = []
    for bx in ((x0, y0, xm, ym), (xm, y0, x1, ym), (x0, ym, xm, y1), (xm, ym, x1, y1)):
        part = shapely.intersection(geom, shapely.box(*bx))
        part = shapely.get_parts(part)
        part = [p for p in part if p.geom_type in ("Polygon", "MultiPolygon") and p.area > 0]
        for p in part:
            out.extend(_split(p, max_vertices, depth + 1))
    return out


class Density:
    """``rho = 1`` on the ice ``domain``, ``background`` on the rest of ``box`` (``x0, y0, x1, y1`` m).

    Gives exact masses, first moments and edge weights of convex cells (see the module doc).
    """

    def __init__(self, domain, box, *, background: float = 1e-3, max_piece_vertices: int = 256):
        """``background`` is the density outside the ice (a float in [0, 1))."""
        shapely = _shapely()
        x0, y0, x1, y1 = (float(v) for v in box)
        if not (x1 > x0 and y1 > y0):
            raise SceneError(f"box = {box}: expected (x0, y0, x1, y1) with x1 > x0 and y1 > y0")
        if not 0.0 <= background < 1.0:
            raise ConfigError(f"background = {background!r}: must lie in [0, 1)")
        self.box = (x0, y0, x1, y1)
        self.box_geom = shapely.box(x0, y0, x1, y1)
        d = shapely.make_valid(domain) if not domain.is_valid else domain
        d = shapely.intersection(d, self.box_geom)
        polys = [p for p in shapely.get_parts(d) if p.geom_type == "Polygon" and p.area > 0]
        if not polys:
            raise SceneError("ice domain: empty (no ice inside the box)")
        self.domain = shapely.union_all(polys) if len(polys) > 1 else polys[0]
        shapely.prepare(self.domain)
        self.background = float(background)
        self.ice_area = float(self.domain.area)
        self.box_area = (x1 - x0) * (y1 - y0)
        self.water_area = max(self.box_area - self.ice_area, 0.0)
        self.total_mass = (1.0 - self.background) * self.ice_area + self.background * self.box_area
        self.pieces = np.array(_split(self.domain, max_piece_vertices), dtype=object)
        self.tree = shapely.STRtree(self.pieces)

    # -------------------------------------------------------------- cells
    def _clip_box(self, geoms):
        """Geometries clipped to the box; those whose bounds lie inside are returned untouched."""
        shapely = _shapely()
        b = shapely.bounds(geoms)
        x0, y0, x1, y1 = self.box
        inside = (b[:, 0] >= x0) & (b[:, 1] >= y0) & (b[:, 2] <= x1) & (b[:, 3] <= y1)
        out = geoms.copy()
        if np.any(~inside):
            out[~inside] = shapely.intersection(geoms[~inside], self.box_geom)
        return out

    def ice_moments(self, cells):
        """Area and first moments of ``cells ∩ domain``: ``(A [N], Sx [N], Sy [N])`` (m^2, m^3)."""
        shapely = _shapely()
        n = len(cells)
        A = np.zeros(n)
        Sx = np.zeros(n)
        Sy = np.zeros(n)
        valid = ~shapely.is_empty(cells)
        inside = np.zeros(n, bool)
        inside[valid] = shapely.contains_properly(self.domain, cells[valid])
        if np.any(inside):
            a, c = shapely.area(cells[inside]), shapely.get_coordinates(shapely.centroid(cells[inside]))
            A[inside], Sx[inside], Sy[inside] = a, a * c[:, 0], a * c[:, 1]
        rest = np.nonzero(valid & ~inside)[0]
        if len(rest):
            ci, pj = self.tree.query(cells[rest], predicate="intersects")
            if len(ci):
                inter = shapely.intersection(cells[rest][ci], self.pieces[pj])
                a = shapely.area(inter)
                ok = a > 0
                c = np.zeros((len(a), 2))
                if np.any(ok):
                    c[ok] = shapely.get_coordinates(shapely.centroid(inter[ok]))
                idx = rest[ci]
                A += np.bincount(idx, weights=a, minlength=n)
                Sx += np.bincount(idx, weights=a * c[:, 0], minlength=n)
                Sy += np.bincount(idx, weights=a * c[:, 1], minlength=n)
        return A, Sx, Sy

    def moments(self, cells):
        """rho-mass and rho-first moments of convex cells (shapely polygons, possibly reaching out
        of the box): ``(m, Mx, My, ice_area, box_area)``."""
        shapely = _shapely()
        inbox = self._clip_box(cells)
        ab = shapely.area(inbox)
        cb = np.zeros((len(cells), 2))
        okb = ab > 0
        if np.any(okb):
            cb[okb] = shapely.get_coordinates(shapely.centroid(inbox[okb]))
        A, Sx, Sy = self.ice_moments(inbox)
        e = self.background
        m = (1 - e) * A + e * ab
        mx = (1 - e) * Sx + e * ab * cb[:, 0]
        my = (1 - e) * Sy + e * ab * cb[:, 1]
        return m, mx, my, A, ab

    def edge_weights(self, lines):
        """rho-weighted lengths of segments (shapely LineStrings) [m]."""
        shapely = _shapely()
        n = len(lines)
        if n == 0:
            return np.zeros(0)
        inbox = self._clip_box(lines)
        lb = shapely.length(inbox)
        li = np.zeros(n)
        valid = lb > 0
        inside = np.zeros(n, bool)
        inside[valid] = shapely.contains_properly(self.domain, inbox[valid])
        li[inside] = lb[inside]
        rest = np.nonzero(valid & ~inside)[0]
        if len(rest):
            ci, pj = self.tree.query(inbox[rest], predicate="intersects")
            if len(ci):
                ln = shapely.length(shapely.intersection(inbox[rest][ci], self.pieces[pj]))
                li += np.bincount(rest[ci], weights=ln, minlength=n)
        li = np.minimum(li, lb)
        e = self.background
        return (1 - e) * li + e * lb


# ================================================================================ power diagram
@dataclasses.dataclass
class PowerDiagram:
    """Power cells of ``N`` seeds (unclipped; bounded by the far points).

      vertices [M, 2] m       power centres (one per triangle of the regular triangulation)
      cell_ptr [N + 1] int    cell ``i`` is ``vertices[cell_vert[cell_ptr[i]:cell_ptr[i+1]]]``, CCW
      cell_vert [K] int
      edges [E, 2] int        seed pairs ``(i, j)``, ``i < j``, of the triangulation
      edge_ends [E, 2] int    the two power centres bounding their common edge
    """

    vertices: np.ndarray
    cell_ptr: np.ndarray
    cell_vert: np.ndarray
    edges: np.ndarray
    edge_ends: np.ndarray

    @property
    def n_cells(self) -> int:
        return len(self.cell_ptr) - 1

    def cell(self, i: int) -> np.ndarray:
        return self.vertices[self.cell_vert[self.cell_ptr[i]:self.cell_ptr[i + 1]]]

    def empty(self) -> np.ndarray:
        return np.diff(self.cell_ptr) < 3

    def polygons(self):
        """Cells as shapely polygons (empty polygons for hidden seeds)."""
        shapely = _shapely()
        n = self.n_cells
        counts = np.diff(self.cell_ptr)
        out = np.empty(n, dtype=object)
        ok = counts >= 3
        if np.any(ok):
            idx = np.repeat(np.arange(n), counts)
            keep = ok[idx]
            coords = self.vertices[self.cell_vert[keep]]
            rings = shapely.linearrings(coords, indices=np.repeat(np.arange(int(ok.sum())), counts[ok]))
            out[ok] = shapely.polygons(rings)
        out[~ok] = shapely.Polygon()
        return out

    def edge_lines(self):
        shapely = _shapely()
        if len(self.edges) == 0:
            return np.empty(0, dtype=object)
        p = self.vertices[self.edge_ends[:, 0]]
        q = self.vertices[self.edge_ends[:, 1]]
        return shapely.linestrings(np.stack([p, q], axis=1))


def power_diagram(seeds: np.ndarray, weights: np.ndarray, box) -> PowerDiagram:
    """Exact power diagram of ``seeds [N, 2]`` (m) with ``weights [N]`` (m^2); see the module doc.

    ``box = (x0, y0, x1, y1)`` sets the frame (coordinates are normalised to it for Qhull and four
    far points ten box sizes away bound the cells).  Hidden seeds get an empty cell.
    """
    x = np.asarray(seeds, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    n = len(x)
    if n < 1:
        raise SceneError("power_diagram: no seeds")
    x0, y0, x1, y1 = box
    c = np.array([0.5 * (x0 + x1), 0.5 * (y0 + y1)])
    L = max(x1 - x0, y1 - y0)
    X = (x - c) / L
    W = w / L**2
    far = 10.0 * np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    P = np.concatenate([X, far])
    z = np.concatenate([np.sum(X * X, axis=1) - W, np.sum(far * far, axis=1)])
    hull = ConvexHull(np.column_stack([P, z]))
    eq = hull.equations
    lower = eq[:, 2] < -1e-12
    tri = hull.simplices[lower]
    nrm = eq[lower]
    pc = np.column_stack([-nrm[:, 0] / (2 * nrm[:, 2]), -nrm[:, 1] / (2 * nrm[:, 2])])
    T = len(tri)
    # cells: triangles around each real seed, ordered by the angle of the triangle centroid
    tc = P[tri].mean(axis=1)
    inc_seed = tri.ravel()
    inc_tri = np.repeat(np.arange(T), 3)
    real = inc_seed < n
    inc_seed, inc_tri = inc_seed[real], inc_tri[real]
    d = tc[inc_tri] - X[inc_seed]
    ang = np.arctan2(d[:, 1], d[:, 0])
    order = np.lexsort((ang, inc_seed))
    inc_seed, inc_tri = inc_seed[order], inc_tri[order]
    counts = np.bincount(inc_seed, minlength=n)
    ptr = np.concatenate([[0], np.cumsum(counts)])
    # edges of the triangulation between real seeds, with their two triangles
    e = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    et = np.concatenate([np.arange(T)] * 3)
    e = np.sort(e, axis=1)
    ok = e[:, 1] < n
    e, et = e[ok], et[ok]
    key = e[:, 0].astype(np.int64) * (n + 4) + e[:, 1]
    o = np.argsort(key, kind="stable")
    key, e, et = key[o], e[o], et[o]
    first = np.concatenate([[True], key[1:] != key[:-1]])
    starts = np.nonzero(first)[0]
    cnt = np.diff(np.concatenate([starts, [len(key)]]))
    two = cnt == 2
    s2 = starts[two]
    edges = e[s2]
    ends = np.column_stack([et[s2], et[s2 + 1]])
    return PowerDiagram(vertices=pc * L + c, cell_ptr=ptr, cell_vert=inc_tri, edges=edges.astype(np.int64),
                        edge_ends=ends.astype(np.int64))


# ================================================================================ OT solve
def _evaluate(seeds, w, density: Density, box):
    diag = power_diagram(seeds, w, box)
    polys = diag.polygons()
    m, mx, my, ice, ab = density.moments(polys)
    return diag, polys, m, mx, my, ice, ab


def _jacobian(diag: PowerDiagram, seeds, density: Density, n: int):
    lines = diag.edge_lines()
    lw = density.edge_weights(lines)
    i, j = diag.edges[:, 0], diag.edges[:, 1]
    dist = np.linalg.norm(seeds[i] - seeds[j], axis=1)
    h = np.where(dist > 0, lw / np.maximum(dist, 1e-300), 0.0) / 2.0
    # d m_i / d w_j: the 1/2 comes from the cost |x - y|^2 (not 1/2 |x - y|^2) used here
    keep = h > 0
    i, j, h = i[keep], j[keep], h[keep]
    diag_v = np.bincount(i, weights=h, minlength=n) + np.bincount(j, weights=h, minlength=n)
    J = sp.coo_matrix((np.concatenate([-h, -h, diag_v]),
                       (np.concatenate([i, j, np.arange(n)]), np.concatenate([j, i, np.arange(n)]))),
                      shape=(n, n)).tocsc()
    return J, diag_v


def solve_weights(seeds, targets, density: Density, *, weights=None, tol: float = 1e-4, max_iter: int = 60,
                  box=None, stats: dict | None = None):
    """Damped Newton (KMT Algorithm 1) for the weights giving each cell its target mass.

    Args:
      seeds: ``[N, 2]`` m.
      targets: ``[N]`` target rho-masses (m^2), summing to ``density.total_mass``.
      weights: warm start ``[N]`` (m^2); default 0 (the Voronoi diagram).
      tol: stop when ``max_i |m_i - nu_i| / nu_i <= tol``.

    Returns:
      ``(weights, diagram, polygons, masses, moments_x, moments_y, ice_areas, box_areas, rel_err)``.

    Raises:
      SceneError: no convergence in ``max_iter`` iterations.
    """
    box = density.box if box is None else box
    n = len(seeds)
    nu = np.asarray(targets, dtype=np.float64)
    w = np.zeros(n) if weights is None else np.asarray(weights, dtype=np.float64).copy()
    diag, polys, m, mx, my, ice, ab = _evaluate(seeds, w, density, box)
    if weights is not None and np.min(m) <= 0:
        w = np.zeros(n)
        diag, polys, m, mx, my, ice, ab = _evaluate(seeds, w, density, box)
    if np.min(m) <= 0:
        k = int(np.argmin(m))
        raise SceneError(f"solve_weights: the Voronoi cell of seed {k} at {seeds[k].tolist()} holds no mass "
                         "(two seeds at the same point?)")
    eps0 = 0.5 * min(float(m.min()), float(nu.min()))
    G = m - nu
    gnorm = float(np.linalg.norm(G))
    it = 0
    n_evals = 1
    while True:
        rel = float(np.max(np.abs(G) / nu))
        if rel <= tol:
            break
        if it >= max_iter:
            raise SceneError(f"solve_weights: no convergence after {max_iter} Newton iterations "
                             f"(largest relative mass error {rel:.3g} > tol {tol:g})")
        J, dv = _jacobian(diag, seeds, density, n)
        reg = 1e-10 * float(dv.mean()) if dv.size else 1e-10
        dw = spla.spsolve(J + reg * sp.identity(n, format="csc"), -G)
        dw -= dw.mean()
        alpha = 1.0
        for _ in range(40):
            w_try = w + alpha * dw
            d2, p2, m2, mx2, my2, ice2, ab2 = _evaluate(seeds, w_try, density, box)
            n_evals += 1
            G2 = m2 - nu
            g2 = float(np.linalg.norm(G2))
            if np.min(m2) >= eps0 and g2 <= (1 - 0.5 * alpha) * gnorm:
                break
            alpha *= 0.5
        else:
            raise SceneError("solve_weights: the damped Newton step found no descent (degenerate seeds?)")
        w, diag, polys, m, mx, my, ice, ab, G, gnorm = w_try, d2, p2, m2, mx2, my2, ice2, ab2, G2, g2
        it += 1
    if stats is not None:
        stats["newton_iterations"] = stats.get("newton_iterations", 0) + it
        stats["diagram_evaluations"] = stats.get("diagram_evaluations", 0) + n_evals
    return w, diag, polys, m, mx, my, ice, ab, rel


# ================================================================================ targets
def area_fractions(n: int, distribution=None, *, seed: int = 0) -> np.ndarray:
    """Target mass fractions ``[n]`` (summing to 1) for the cells.

    ``distribution``:
      * None or ``"uniform"``: equal areas.
      * ``("powerlaw", exponent, ratio)``: areas with density ``p(A) ~ A^-exponent`` on
        ``[A_min, ratio A_min]`` (a floe size distribution by area; exponent > 0, ratio > 1).
      * ``("lognormal", sigma)``: log-areas normal with standard deviation ``sigma``.
      * an array of ``n`` positive relative areas (used as given, in seed order).
    Distribution draws are stratified (the quantiles ``(k + 1/2) / n``) and shuffled with
    ``seed``, so the sample reproduces the distribution closely at any ``n``.
    """
    if distribution is None or (isinstance(distribution, str) and distribution == "uniform"):
        return np.full(n, 1.0 / n)
    if isinstance(distribution, (tuple, list)) and distribution and isinstance(distribution[0], str):
        kind = distribution[0]
        u = (np.arange(n) + 0.5) / n
        if kind == "powerlaw":
            if len(distribution) != 3:
                raise ConfigError(f"area distribution {distribution!r}: expected ('powerlaw', exponent, ratio)")
            a, r = float(distribution[1]), float(distribution[2])
            if not (a > 0 and r > 1):
                raise ConfigError(f"area distribution {distribution!r}: need exponent > 0 and ratio > 1")
            area = powerlaw_ppf(u, a, 1.0, r)
        elif kind == "lognormal":
            from scipy.stats import norm

            sg = float(distribution[1])
            if not sg > 0:
                raise ConfigError(f"area distribution {distribution!r}: sigma must be > 0")
            area = np.exp(sg * norm.ppf(u))
        else:
            raise ConfigError(f"area distribution kind = {kind!r}: expected 'uniform', 'powerlaw' or 'lognormal'")
        area = area[np.random.default_rng(seed).permutation(n)]
    else:
        area = np.asarray(distribution, dtype=np.float64).reshape(-1)
        if area.shape != (n,):
            raise ConfigError(f"target areas: expected {n} values, got {area.shape[0]}")
        if not np.all(np.isfinite(area) & (area > 0)):
            raise ConfigError("target areas: every value must be finite and > 0")
    return area / area.sum()


def powerlaw_ppf(u, exponent: float, a_min: float, a_max: float):
    """Quantile function of the truncated power law ``p(A) ~ A^-exponent`` on ``[a_min, a_max]``."""
    u = np.asarray(u, dtype=np.float64)
    k = 1.0 - exponent
    if abs(k) < 1e-12:
        return a_min * (a_max / a_min) ** u
    return (a_min**k + u * (a_max**k - a_min**k)) ** (1.0 / k)


def powerlaw_cdf(x, exponent: float, a_min: float, a_max: float):
    x = np.clip(np.asarray(x, dtype=np.float64), a_min, a_max)
    k = 1.0 - exponent
    if abs(k) < 1e-12:
        return np.log(x / a_min) / np.log(a_max / a_min)
    return (x**k - a_min**k) / (a_max**k - a_min**k)


def fit_powerlaw_exponent(areas, a_min: float, a_max: float) -> float:
    """Maximum-likelihood exponent of a power law truncated to ``[a_min, a_max]`` (bounded search)."""
    from scipy.optimize import minimize_scalar

    x = np.asarray(areas, dtype=np.float64)
    x = x[(x >= a_min) & (x <= a_max)]
    lx = np.log(x)

    def nll(a):
        k = 1.0 - a
        if abs(k) < 1e-9:
            logz = math.log(math.log(a_max / a_min))
        else:
            logz = math.log(abs((a_max**k - a_min**k) / k))
        return a * lx.sum() + len(x) * logz

    return float(minimize_scalar(nll, bounds=(-5.0, 8.0), method="bounded").x)


# ================================================================================ Lloyd
#: default cap on the Lloyd steps of :func:`quantize`
LLOYD_MAX_STEPS = 200
#: default Lloyd tolerance: RMS seed move of one step, in mean cell radii
LLOYD_TOL = 0.01


class LloydWarning(UserWarning):
    """Lloyd's algorithm stopped at its step cap before reaching its tolerance."""


@dataclasses.dataclass
class Quantization:
    """Result of :func:`quantize`.

      seeds [N, 2] m, weights [N] m^2, targets [N] (rho-mass, m^2), masses [N] (rho-mass),
      ice_areas [N] m^2 (cell ∩ ice), cell_areas [N] m^2 (cell ∩ box),
      cells: list of N ``[V, 2]`` CCW convex polygons clipped to the box [m],
      edges [E, 2] neighbouring seed pairs, density: the :class:`Density`, info: counts and timings.
    """

    seeds: np.ndarray
    weights: np.ndarray
    targets: np.ndarray
    masses: np.ndarray
    ice_areas: np.ndarray
    cell_areas: np.ndarray
    cells: list
    edges: np.ndarray
    density: Density
    info: dict


def sample_seeds(density: Density, n: int, rng, *, candidates=None) -> np.ndarray:
    """``n`` seeds uniform on the ice domain (rejection sampling in the box, vectorised)."""
    shapely = _shapely()
    x0, y0, x1, y1 = density.box
    out = []
    need = n
    frac = max(density.ice_area / density.box_area, 1e-6)
    tries = 0
    while need > 0:
        k = int(min(max(2 * need / frac, 1024), 5e6))
        p = np.column_stack([rng.uniform(x0, x1, k), rng.uniform(y0, y1, k)])
        ok = shapely.contains_xy(density.domain, p[:, 0], p[:, 1])
        p = p[ok][:need]
        out.append(p)
        need -= len(p)
        tries += 1
        if tries > 1000:
            raise SceneError("sample_seeds: could not place the seeds in the ice domain")
    return np.concatenate(out)


def quantize(
    domain,
    n: int,
    *,
    box,
    seed: int = 0,
    targets=None,
    lloyd_steps: int = LLOYD_MAX_STEPS,
    lloyd_tol: float = LLOYD_TOL,
    tol: float = 1e-4,
    step_tol: float = 1e-2,
    background: float | None = None,
    seeds: np.ndarray | None = None,
    progress=None,
) -> Quantization:
    """Equal-mass (or target-mass) centroidal power diagram of the ice ``domain``.

    Args:
      domain: the ice region, a shapely (Multi)Polygon [m] (see :func:`mask_to_geometry`), or a
        :class:`Density` built beforehand.
      n: number of cells.
      box: ``(x0, y0, x1, y1)`` [m], the frame of the diagram (the image extent).
      seed: random seed of the initial seeds and of the target shuffle.
      targets: target distribution of the ice areas (see :func:`area_fractions`).
      lloyd_steps: maximum number of Lloyd steps (0: random seeds, only the OT solve).
      lloyd_tol: Lloyd has converged when the root-mean-square seed move of a step is at most
        ``lloyd_tol`` mean cell radii ``r = sqrt(A_ice / (pi n))`` (dimensionless; default
        :data:`LLOYD_TOL`).  The largest single move is recorded too but not used (one seed at a
        ragged ice edge can hop between two nearly equal positions for ever).  If the cap
        ``lloyd_steps`` is reached first a :class:`LloydWarning` says so; ``info`` records the
        steps, the final moves and ``lloyd_converged`` either way.
      tol: final relative mass tolerance of every cell; ``step_tol`` the one of Lloyd steps.
      background: density outside the ice (see :class:`Density`); default: such that the whole
        non-ice part of the box holds 5 % of one mean cell's mass (``0.05 A_ice / (n A_other)``),
        so that no cell is dragged onto land or open water by it.
      seeds: initial seeds ``[n, 2]`` (default: uniform random on the ice).
      progress: optional callable ``progress(step, info_dict)``.

    Returns:
      a :class:`Quantization`.
    """
    t0 = time.perf_counter()
    n = int(n)
    if n < 1:
        raise ConfigError(f"n_particles = {n}: must be >= 1")
    if isinstance(domain, Density):
        density = domain
    else:
        if background is None:
            shapely = _shapely()
            a_ice = float(shapely.area(shapely.intersection(domain, shapely.box(*box))))
            a_other = max((box[2] - box[0]) * (box[3] - box[1]) - a_ice, 1e-300)
            background = min(1e-3, 0.05 * a_ice / (n * a_other))
        density = Density(domain, box, background=background)
    rng = np.random.default_rng(seed)
    fr = area_fractions(n, targets, seed=seed)
    nu = fr * density.total_mass
    if seeds is None:
        x = sample_seeds(density, n, rng)
    else:
        x = np.asarray(seeds, dtype=np.float64).reshape(-1, 2)
        if len(x) != n:
            raise ConfigError(f"seeds: expected {n} seeds, got {len(x)}")
    r_mean = math.sqrt(density.ice_area / (math.pi * n))
    stats: dict = {}
    w = None
    moves, rms_moves = [], []
    x0, y0, x1, y1 = density.box
    converged = False
    step = 0
    for step in range(1, int(lloyd_steps) + 1):
        w, diag, polys, m, mx, my, ice, ab, rel = solve_weights(x, nu, density, weights=w, tol=step_tol, stats=stats)
        c = np.column_stack([mx / m, my / m])
        s = 1.0
        for _ in range(60):
            xn = x + s * (c - x)
            if np.all((xn[:, 0] > x0) & (xn[:, 0] < x1) & (xn[:, 1] > y0) & (xn[:, 1] < y1)):
                break
            s *= 0.75
        d = np.linalg.norm(xn - x, axis=1)
        moves.append(float(d.max()) / r_mean)
        rms_moves.append(float(np.sqrt(np.mean(d * d))) / r_mean)
        x = xn
        if progress is not None:
            progress(step - 1, {"max_move_over_radius": moves[-1], "rms_move_over_radius": rms_moves[-1],
                                "rel_mass_error": rel})
        if rms_moves[-1] <= lloyd_tol:
            converged = True
            break
    if int(lloyd_steps) > 0 and not converged:
        warnings.warn(LloydWarning(
            f"Lloyd did not converge in {int(lloyd_steps)} steps: the last step moved the seeds by "
            f"{rms_moves[-1]:.3g} mean cell radii (RMS; largest {moves[-1]:.3g}), above lloyd_tol = {lloyd_tol:g} "
            "(raise lloyd_steps, or accept the diagram as it is)"), stacklevel=2)
    w, diag, polys, m, mx, my, ice, ab, rel = solve_weights(x, nu, density, weights=w, tol=tol, stats=stats)
    cells = _final_cells(diag, density)
    info = {
        "n": n,
        "lloyd_steps": step if int(lloyd_steps) > 0 else 0,
        "lloyd_max_steps": int(lloyd_steps),
        "lloyd_tol": float(lloyd_tol),
        "lloyd_converged": bool(converged),
        "lloyd_rms_move_over_radius": rms_moves[-1] if rms_moves else None,
        "lloyd_max_move_over_radius": moves[-1] if moves else None,
        "lloyd_rms_move_history": rms_moves,
        "rel_mass_error_max": float(np.max(np.abs(m - nu) / nu)),
        "newton_iterations": stats.get("newton_iterations", 0),
        "diagram_evaluations": stats.get("diagram_evaluations", 0),
        "background": density.background,
        "seconds": time.perf_counter() - t0,
        "mean_cell_radius_m": r_mean,
        "seed": int(seed),
        "targets": "uniform" if targets is None or (isinstance(targets, str) and targets == "uniform")
        else (repr(tuple(targets)) if isinstance(targets, (tuple, list)) and targets and isinstance(targets[0], str)
              else "array"),
    }
    return Quantization(seeds=x, weights=w, targets=nu, masses=m, ice_areas=ice, cell_areas=ab, cells=cells,
                        edges=diag.edges, density=density, info=info)


def _final_cells(diag: PowerDiagram, density: Density) -> list:
    """Cells clipped to the box as CCW ``[V, 2]`` arrays (exact vertices where no clip was needed)."""
    from .sheet import clip_to_box

    x0, y0, x1, y1 = density.box
    out = []
    for i in range(diag.n_cells):
        v = diag.cell(i)
        if len(v) < 3:
            out.append(np.zeros((0, 2)))
            continue
        if v[:, 0].min() < x0 or v[:, 0].max() > x1 or v[:, 1].min() < y0 or v[:, 1].max() > y1:
            v = clip_to_box(v, x0, y0, x1, y1)
        out.append(v)
    return out
