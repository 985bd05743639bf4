"""Calibration: uniaxial specimens, differentiable macroscopic response, optax fitting (issue 6).

West et al. (2022) section 3.2 calibrate the local failure parameters on a 154 km x 308 km block of
about 4,000 bonded particles loaded in uniaxial tension and compression.  This module does the
same with gradients.

The pieces:

* :func:`build_specimen` -- the bonded block (by the scene pipeline from a rectangular ice mask,
  or a jittered Voronoi sheet), with **grips**: the particles touching the two ends of the load
  axis ``y``, fixed (clamped in ``x`` and ``y``) and moved apart / together.
* :class:`Problem` / :func:`make_problem` -- the elastic phase as a differentiable function of
  ``Params``.  The linear static response to a unit nominal strain of the grips is solved on the
  free degrees of freedom (``x``, ``y``, ``theta`` of every free particle) by a Jacobi-
  preconditioned conjugate gradient inside ``jax.lax.custom_linear_solve``: the matrix-vector
  product is the ``jax.linearize`` of the engine's own force function (``step.loads``), so the
  stiffness is never re-derived, and the derivative with respect to ``Params`` is the implicit
  one (one more solve with the same operator), never an unrolled iteration.  From the solution:
  the effective Young's modulus (grip reaction / cross-section / nominal strain), the Poisson
  ratio (affine fit of the displacements in the central third) and the per-particle non-local
  stress per unit strain (``fracture.nonlocal_stress``).
* :func:`failure_strains` -- the strength predicted from the pre-failure phase.  The stress of
  every particle is linear in the imposed strain ``lam``, so the strain at which it reaches the
  envelope is a 1-D root along the loading ray of the three components of
  ``fracture.mohr_coulomb_margin`` (Coulomb line, tensile cut-off, compressive cut-off; the one
  function that owns the sign convention; its ``.margin`` is their maximum, so its first zero is
  the smallest of the three roots).  The roots are found by a fixed number of bisections in
  ``log lam`` (no ``while_loop``, no traced bound) and differentiated implicitly
  (``jax.custom_jvp``: ``d lam = -(dm/dtheta) / (dm/dlam)``).  The specimen's first failure is
  the exact minimum over the particles the fracture step tests (grips included); predicted
  strength = effective stress at that strain.
* :func:`fit` -- an optax loop over chosen parameters in log space (``log(-sigma_Nc)`` for the
  negative compressive cut-off, a cohesion scale multiplying ``c_min`` and ``c_max``; ``E_b`` as
  ``log(E_b r^2)`` when ``beam_radius_ratio`` is fitted too, :func:`coordinate_matrix`), to targets
  read from a TOML file, with a progress line per iteration, stop criteria, a clear error for an
  unreachable target, and an identifiability report (which branch decides each strength, the
  parameters that decide nothing, the null directions of the Jacobian).  The optimiser is
  ``optax.chain(clip_by_global_norm, rprop)`` by default, or ``chain(clip_by_global_norm, adam,
  decaying step)`` (:func:`make_optimizer`): on this small deterministic problem Adam's momentum
  overshoots and its normalised steps do not shrink near the answer, rprop's per-coordinate step
  halves on every sign change (13-54 against 22-240 iterations on the synthetic tests).
* :func:`verify` -- the full, non-smooth run (fracture on) of the specimen loaded to failure,
  started on the quasi-static path, with the measured effective stress-strain curve and peak.
* :func:`modulus_study` -- the effective modulus against ``E_b`` and ``beam_radius_ratio``
  compared with the Voigt (uniform-strain) estimate of ``docs/model.md`` section 7.
* :func:`add_calibrate_parser` / :func:`calibrate_command` -- ``seaice-jax calibrate CONFIG.toml
  [--out fitted.toml]``.

Branches of the envelope and identifiability.  A strength is decided by one branch (at the first
failing particle): with Table 1 values the Coulomb line decides both uniaxial strengths and the two
cut-offs do not (``experiments/specimen/README.md``), so their exact gradient is zero.  The
Coulomb branch alone fixes the ratio of the compressive to the tensile strength (through ``mu``
and the network), so two strength targets of another ratio need one cut-off: the tensile cut-off
if the compressive target is relatively larger, the compressive one if it is relatively smaller;
the other cut-off is then not determined (only bounded).  The fit copes in two ways.  (1) During
the first iterations the *loss* uses a smooth minimum over the three branches (a soft-min in
``log lam`` with a temperature annealed to zero, ``FitOptions.branch_temperature``): every branch
then has a non-zero gradient, and the optimiser, whose step does not depend on the gradient's size
(rprop, Adam), moves a cut-off that has to become active until it does (gradient components below
1e-6 of the largest are zeroed, :func:`relative_dead_zone`, so that a branch far out of reach is
not pushed further away).  The reported predictions and the stop test always use
the exact minimum.  (2) At the end, :class:`FitResult` lists for every strength the deciding
branch, and for a parameter that decides nothing the bound it must respect to stay inactive.  The
modulus fixes only ``E_b * f(beam_radius_ratio)`` (almost ``E_b r^2``); ``beam_radius_ratio`` is
fixed by a Poisson-ratio target or, without one, is reported as not identified.

Units: SI (Pa, m).  Stresses tension positive.  Strengths are reported as positive magnitudes.
All computations are float64 (``jax_enable_x64`` must be on: the CLI turns it on).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import sys
import time
from pathlib import Path
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from . import fracture
from .config import Config
from .errors import ConfigError, SceneError, SeaIceError, read_toml
from .forcing import Forcing
from .params import Params
from .state import Scene, initial_state
from .step import loads, make_context

F64 = jnp.float64

#: names of the fitted variables and how they map onto Params (all fitted in log space)
FIT_VARIABLES = ("E_b", "beam_radius_ratio", "cohesion_scale", "sigma_Nt", "sigma_Nc", "mu")
#: targets understood in a targets file (``[targets]`` table), SI units
TARGET_KEYS = ("modulus", "poisson_ratio", "tensile_strength", "compressive_strength")
BRANCHES = ("coulomb", "tension_cutoff", "compression_cutoff")


class CalibrationError(SeaIceError, RuntimeError):
    """The fit cannot reach its targets (or the calibration input is inconsistent)."""


def _require_x64():
    if not jax.config.read("jax_enable_x64"):
        raise ConfigError("calibration runs in float64: call jax.config.update('jax_enable_x64', True) first "
                          "(the library never changes global JAX state; the CLI does it for you)")


# ============================================================================ specimen
@dataclasses.dataclass(frozen=True)
class Specimen:
    """A bonded rectangular block with two grips (host data).

      scene: the :class:`~seaice_jax.state.Scene`; ``fixed`` = the grip particles.
      bottom, top: ``[N]`` bool, the grip at ``y = 0`` and at ``y = height``.
      width [m] (lateral, ``x``), height [m] (load axis, ``y``), thickness via Params.
      gauge_length [m]: distance between the grips (mean centroid ``y`` of the top grip minus
        that of the bottom grip); nominal strain = change of grip separation / gauge_length.
      builder: "pipeline" (``scene.pipeline.build_scene_from_image`` on a rectangular mask) or
        "voronoi" (a jittered-grid Voronoi block).
      info: sizes and the builder's report (JSON-able).
    """

    scene: Scene
    bottom: np.ndarray
    top: np.ndarray
    width: float
    height: float
    gauge_length: float
    builder: str
    info: dict

    @property
    def n_particles(self) -> int:
        return self.scene.n_active

    @property
    def mean_cell_area(self) -> float:
        return float(np.mean(np.asarray(self.scene.area)[np.asarray(self.scene.active)]))


def _voronoi_polygons(width, height, n_particles, seed, jitter=0.3):
    from .scene.sheet import voronoi_cells_in_box

    s = math.sqrt(width * height / n_particles)
    nx, ny = max(2, round(width / s)), max(3, round(height / s))
    sx, sy = width / nx, height / ny
    rng = np.random.default_rng(seed)
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    seeds = np.stack([(ix.ravel() + 0.5) * sx, (iy.ravel() + 0.5) * sy], 1)
    seeds = seeds + (rng.random(seeds.shape) - 0.5) * jitter * np.array([sx, sy])
    cells = voronoi_cells_in_box(seeds, (0.0, 0.0, width, height))
    out = []
    for c in cells:  # drop repeated consecutive vertices created by the box clip
        keep = [k for k in range(len(c)) if np.linalg.norm(c[k] - c[k - 1]) > 1e-9 * s]
        out.append(c[keep])
    return out, None, {"nx": nx, "ny": ny, "jitter": jitter}


def _pipeline_polygons(width, height, n_particles, seed, pixel_size=None, lloyd_steps=30):
    from .scene.build import polygons_of
    from .scene.pipeline import build_scene_from_image

    if pixel_size is None:  # about 36 pixels per cell, a whole number of pixels across the width
        pixel_size = width / math.ceil(width / (math.sqrt(width * height / n_particles) / 6.0))
    nx_px, ny_px = round(width / pixel_size), round(height / pixel_size)
    if abs(nx_px * pixel_size - width) > 1e-6 * width or abs(ny_px * pixel_size - height) > 0.01 * height:
        raise ConfigError(f"specimen: width {width} m (and height {height} m, to 1 %) must be whole multiples "
                          f"of pixel_size {pixel_size} m")
    mask = np.ones((ny_px, nx_px), bool)  # rows = y (top row = y max), columns = x
    scene, report = build_scene_from_image(mask, n_particles, pixel_size=pixel_size, seed=seed,
                                           lloyd_steps=lloyd_steps, clean=False)
    polys = polygons_of(scene)
    s = scene.to_numpy()
    pairs = np.stack([s.bond_i[s.bond_active], s.bond_j[s.bond_active]], 1)
    rep = {"pipeline_" + k: report[k] for k in ("n_cells", "n_ice", "n_bonds", "area_cv_ice_particles",
                                                 "vertices_max") if k in report}
    rep["pixel_size_m"] = pixel_size
    rep["lloyd_steps"] = lloyd_steps
    rep["seconds"] = report.get("seconds", {}).get("total")
    rep["height_m_actual"] = ny_px * pixel_size
    return polys, pairs, rep


def build_specimen(width: float = 154e3, height: float = 308e3, n_particles: int = 4000, *,
                   builder: str = "pipeline", seed: int = 0, cohesion_seed: int = 0,
                   pixel_size: float | None = None, lloyd_steps: int = 30) -> Specimen:
    """The uniaxial specimen: a ``width`` x ``height`` [m] block of about ``n_particles`` bonded
    polygons, load axis ``y``; the grips are the particles that touch ``y = 0`` and ``y = height``.

    Args:
      builder: "pipeline" -- equal-area power-diagram cells of a rectangular ice mask by
        :func:`seaice_jax.scene.pipeline.build_scene_from_image` (the paper's scene pipeline;
        ``pixel_size`` [m] default: cell diameter / 6, ``lloyd_steps``); "voronoi" -- Voronoi
        cells of a jittered grid (fast, for tests).
      seed: seed of the cell generation; cohesion_seed: seed of the per-particle cohesion draw.

    Bonds: every shared edge except grip-grip pairs (they carry nothing that matters).
    """
    from .scene.build import scene_from_polygons

    if not (width > 0 and height > 0):
        raise ConfigError(f"specimen: width = {width!r}, height = {height!r}: must be > 0 [m]")
    if int(n_particles) < 12:
        raise ConfigError(f"specimen.n_particles = {n_particles!r}: need at least 12")
    t0 = time.perf_counter()
    if builder == "pipeline":
        polys, pairs, rep = _pipeline_polygons(width, height, int(n_particles), seed, pixel_size, lloyd_steps)
    elif builder == "voronoi":
        polys, pairs, rep = _voronoi_polygons(width, height, int(n_particles), seed)
    else:
        raise ConfigError(f"specimen.builder = {builder!r}: expected 'pipeline' or 'voronoi'")
    height = float(rep.get("height_m_actual", height))
    tol = 1e-6 * math.sqrt(width * height / len(polys))
    bottom = np.array([p[:, 1].min() < tol for p in polys])
    top = np.array([p[:, 1].max() > height - tol for p in polys])
    if not bottom.any() or not top.any() or np.any(bottom & top):
        raise SceneError("specimen: could not identify two separate grips at y = 0 and y = height")
    fixed = bottom | top
    if pairs is None:
        scene = scene_from_polygons(polys, fixed=fixed, cohesion_seed=cohesion_seed, bond_fixed_pairs=False,
                                    provenance={"scene": "calibration specimen"})
    else:
        pairs = pairs[~(fixed[pairs[:, 0]] & fixed[pairs[:, 1]])]
        scene = scene_from_polygons(polys, fixed=fixed, bonds=pairs, cohesion_seed=cohesion_seed,
                                    provenance={"scene": "calibration specimen"})
    scene = scene.with_provenance(specimen=f"{builder} {width:g} x {height:g} m, n={len(polys)}, seed={seed}")
    y = np.asarray(scene.x_ref)[:, 1]
    n = len(polys)
    gauge = float(y[:n][top].mean() - y[:n][bottom].mean())
    info = {"builder": builder, "width_m": width, "height_m": height, "n_particles": n,
            "n_bonds": scene.n_active_bonds, "n_grip_bottom": int(bottom.sum()), "n_grip_top": int(top.sum()),
            "gauge_length_m": gauge, "mean_cell_area_m2": float(np.mean(np.asarray(scene.area)[:n])),
            "seed": seed, "cohesion_seed": cohesion_seed, "build_s": time.perf_counter() - t0, **rep}
    return Specimen(scene=scene, bottom=bottom, top=top, width=float(width), height=float(height),
                    gauge_length=gauge, builder=builder, info=info)


# ============================================================================ bracketed root
@functools.partial(jax.custom_jvp, nondiff_argnums=(0, 2, 3, 4))
def bracketed_root(fn: Callable, args, lo: float, hi: float, n_iter: int = 64):
    """Element-wise first zero of ``fn(lam, args)`` for ``lam`` in ``[lo, hi]``, by bisection in ``log lam``.

    ``fn(lam, args)`` must be element-wise in ``lam`` (element ``k`` of the output depends only on
    element ``k`` of ``lam``), negative at ``lo`` and increasing through zero.  ``n_iter`` fixed
    bisection steps (``lax.fori_loop`` with static bounds: no traced bound, reverse-mode safe;
    64 steps in ``log`` over ``[1e-12, 1]`` resolve ``lam`` to ``1e-17`` relative).  Elements with
    ``fn(hi) <= 0`` (no failure before ``hi``) return ``hi`` with a zero derivative.

    Derivative: implicit (``custom_jvp``), ``d lam = -(d fn / d args . d args) / (d fn / d lam)``.
    """
    shape = jax.eval_shape(lambda a: fn(jnp.full((), lo, F64), a), args).shape
    a = jnp.full(shape, math.log(lo), F64)
    b = jnp.full(shape, math.log(hi), F64)

    def body(_, ab):
        a, b = ab
        m = 0.5 * (a + b)
        pos = fn(jnp.exp(m), args) > 0
        return jnp.where(pos, a, m), jnp.where(pos, m, b)

    a, b = jax.lax.fori_loop(0, n_iter, body, (a, b))
    found = fn(jnp.full(shape, hi, F64), args) > 0
    return jnp.where(found, jnp.exp(b), hi)


@bracketed_root.defjvp
def _bracketed_root_jvp(fn, lo, hi, n_iter, primals, tangents):
    (args,), (targs,) = primals, tangents
    lam = bracketed_root(fn, args, lo, hi, n_iter)
    _, d_args = jax.jvp(lambda a: fn(lam, a), (args,), (targs,))
    _, d_lam = jax.jvp(lambda l: fn(l, args), (lam,), (jnp.ones_like(lam),))
    ok = (lam < hi) & (d_lam > 0)
    return lam, jnp.where(ok, -d_args / jnp.where(ok, d_lam, 1.0), 0.0)


def branch_failure_strains(params, s1, s2, cohesion, *, lo: float = 1e-12, hi: float = 1.0, n_iter: int = 64):
    """The strain ``lam`` at which each particle reaches each branch of the envelope, ``[3, N]``.

    Args:
      params: :class:`Params` (``mu``, ``sigma_Nt``, ``sigma_Nc``).
      s1, s2: ``[N]`` principal stresses per unit imposed strain [Pa] (tension +, ``s1 >= s2``)
        along the loading ray ``sigma(lam) = lam sigma^(1)``, ``lam > 0``.
      cohesion: ``[N]`` [Pa].

    Returns:
      ``[3, N]``: rows are the zeros of the ``coulomb``, ``tension`` and ``compression``
      components of :func:`seaice_jax.fracture.mohr_coulomb_margin` at ``(lam s1, lam s2)``;
      ``hi`` where a branch is not reached.  The zero of its ``.margin`` (their maximum) is the
      row minimum.  Implicitly differentiable (:func:`bracketed_root`).
    """

    def fn(lam, a):
        p, s1_, s2_, c_ = a
        out = []
        for k, name in enumerate(("coulomb", "tension", "compression")):
            env = fracture.mohr_coulomb_margin(lam[k] * s1_, lam[k] * s2_, c_, p)
            out.append(getattr(env, name))
        return jnp.stack(out)

    def fn_b(lam, a):  # broadcast a scalar lam (shape probe) to the [3, N] layout
        lam = jnp.broadcast_to(lam, (3,) + jnp.shape(a[1]))
        return fn(lam, a)

    return bracketed_root(fn_b, (params, s1, s2, cohesion), lo, hi, n_iter)


def soft_min_log(x, tau):
    """``exp(-tau logsumexp(-log x / tau))`` over the last axis: a smooth minimum of positive ``x``
    in log space (relative bias at most ``tau log n``); the exact minimum when ``tau == 0``."""
    logx = jnp.log(x)
    safe_tau = jnp.where(tau > 0, tau, 1.0)
    soft = -safe_tau * jax.scipy.special.logsumexp(-logx / safe_tau, axis=-1)
    return jnp.where(tau > 0, jnp.exp(soft), jnp.min(x, axis=-1))


# ============================================================================ elastic problem
def specimen_config(specimen: Specimen, forcing=None, *, fracture: bool = False, contact: bool = False,
                    relaxation_damping: float = 0.0, **kw) -> Config:
    """The specimen's Config: beams (+ fracture), no wind, ocean or spin drag (a material test),
    float64; ``boundary_motion`` on when ``forcing`` carries grip velocities."""
    return Config.for_scene(specimen.scene, forcing, fracture=fracture, contact=contact, wind=False,
                            ocean_drag=False, spin_drag=False, precision="float64",
                            relaxation_damping=float(relaxation_damping), **kw)


def _pcg(matvec, b, diag, tol, maxiter):
    """Jacobi-preconditioned conjugate gradient (``lax.while_loop``; used as the ``solve`` of a
    ``custom_linear_solve``, so it is never differentiated).  Stops at ``|r| <= tol |b|``."""
    inv_d = 1.0 / diag
    bnorm = jnp.sqrt(jnp.vdot(b, b))
    x0 = jnp.zeros_like(b)
    r0 = b
    z0 = inv_d * r0
    state = (jnp.asarray(0), x0, r0, z0, jnp.vdot(r0, z0))

    def cond(s):
        k, _, r, _, _ = s
        return (k < maxiter) & (jnp.sqrt(jnp.vdot(r, r)) > tol * bnorm)

    def body(s):
        k, x, r, p, rz = s
        ap = matvec(p)
        alpha = rz / jnp.vdot(p, ap)
        x = x + alpha * p
        r = r - alpha * ap
        z = inv_d * r
        rz_new = jnp.vdot(r, z)
        p = z + (rz_new / rz) * p
        return k + 1, x, r, p, rz_new

    k, x, r, _, _ = jax.lax.while_loop(cond, body, state)
    return x, k


class Problem:
    """The specimen's elastic phase as differentiable functions of ``Params`` (float64).

    ``response(params, x0)`` returns, per unit nominal tensile strain of the grips (compression is
    the same field with the opposite sign):

      ``modulus`` [Pa]          effective Young's modulus = grip reaction / (width x thickness)
      ``poisson`` [1]           ``-e_xx / e_yy`` of an affine fit of the central third
      ``modulus_local`` [Pa]    effective stress / ``e_yy`` of the central third
      ``sigma`` [N, 2, 2] Pa    non-local stress of every particle (eq. 10)
      ``u`` [N, 2] m, ``theta`` [N] rad  the displacement field
      ``q`` [nf, 3]             the solution on the free dofs (a warm start for the next call)
      ``cg_iterations``, ``residual`` (relative, ``|K q - b| / |b|``)

    ``x0`` (optional, ``[nf, 3]``) is a warm start: the solve is ``q = x0 + K^-1 (b - K x0)``, which
    has the exact implicit derivative for any ``x0`` (``x0`` itself carries none).
    """

    def __init__(self, specimen: Specimen, *, cg_tol: float = 1e-11, cg_maxiter: int = 20000):
        _require_x64()
        self.specimen = specimen
        sc = specimen.scene
        self.scene = sc.astype(F64)
        self.config = specimen_config(specimen).replace(bonds=True)
        self.cg_tol = float(cg_tol)
        self.cg_maxiter = int(cg_maxiter)
        n = sc.n_particles
        active = np.asarray(sc.active)
        self.free_idx = np.flatnonzero(active & ~np.asarray(sc.fixed))
        self.nf = len(self.free_idx)
        self.top = np.zeros(n, bool)
        self.bottom = np.zeros(n, bool)
        self.top[: len(specimen.top)] = specimen.top
        self.bottom[: len(specimen.bottom)] = specimen.bottom
        # unit nominal strain: top grip +L/2, bottom grip -L/2 along y
        ug = np.zeros((n, 2))
        ug[self.top, 1] = 0.5 * specimen.gauge_length
        ug[self.bottom, 1] = -0.5 * specimen.gauge_length
        self.u_grip = jnp.asarray(ug)
        # particles the fracture step tests: active with at least one bond
        s = sc.to_numpy()
        deg = np.zeros(n, int)
        np.add.at(deg, s.bond_i[s.bond_active], 1)
        np.add.at(deg, s.bond_j[s.bond_active], 1)
        self.tested = jnp.asarray(active & (deg > 0))
        # central third: affine fit u = a + G (x, y)
        x = s.x_ref
        ymid = 0.5 * specimen.height
        xmid = 0.5 * (x[active, 0].min() + x[active, 0].max())
        band = np.flatnonzero(active & ~np.asarray(sc.fixed) & (np.abs(x[:, 1] - ymid) <= specimen.height / 6)
                              & (np.abs(x[:, 0] - xmid) <= 0.4 * specimen.width))
        A = np.stack([np.ones(len(band)), x[band, 0], x[band, 1]], 1)
        self.band = band
        self.band_pinv = jnp.asarray(np.linalg.pinv(A))  # [3, nb]
        self.forcing = Forcing().astype(F64)
        self.intact = jnp.asarray(s.bond_active)
        self._response = jax.jit(self._response_impl)

    # ------------------------------------------------------------------ internals
    def _ctx(self, params):
        return make_context(self.config, params, self.scene, self.forcing)

    def _field(self, q, eps):
        u = jnp.zeros_like(self.u_grip).at[self.free_idx].set(q[:, :2]) + eps * self.u_grip
        th = jnp.zeros(self.u_grip.shape[0], F64).at[self.free_idx].set(q[:, 2])
        return u, th

    def _loads(self, ctx, u, th):
        zero_v = jnp.zeros_like(u)
        zero_w = jnp.zeros_like(th)
        f, m, _, _, _ = loads(self.config, ctx, u, th, zero_v, zero_w, self.intact, jnp.asarray(0.0, F64), {},
                              jnp.asarray(1.0, F64))
        return f, m

    def _free_force(self, ctx, q, eps):
        f, m = self._loads(ctx, *self._field(q, eps))
        return jnp.concatenate([f[self.free_idx], m[self.free_idx, None]], axis=1)

    def _diag(self, ctx):
        """Exact diagonal of the free-dof stiffness at the reference (Jacobi preconditioner)."""
        sc = self.scene
        beam = jax.tree_util.tree_map(jax.lax.stop_gradient, ctx.beam)
        n_hat = sc.bond_d0 / sc.bond_L0[:, None]
        w = sc.bond_active.astype(F64)
        k_s = 12.0 * beam.k_b / sc.bond_L0**2
        dxx = (beam.k_n * n_hat[:, 0] ** 2 + k_s * n_hat[:, 1] ** 2) * w
        dyy = (beam.k_n * n_hat[:, 1] ** 2 + k_s * n_hat[:, 0] ** 2) * w
        dth = 4.0 * beam.k_b * w
        n = sc.area.shape[0]

        def acc(v):
            return jax.ops.segment_sum(v, sc.bond_i, n) + jax.ops.segment_sum(v, sc.bond_j, n)

        d = jnp.stack([acc(dxx), acc(dyy), acc(dth)], axis=1)[self.free_idx]
        return jnp.where(d > 0, d, 1.0)

    def _response_impl(self, params, x0):
        ctx = self._ctx(params)
        q0 = jnp.zeros((self.nf, 3), F64)
        eps0 = jnp.asarray(0.0, F64)
        _, lin_q = jax.linearize(lambda q: self._free_force(ctx, q, eps0), q0)
        _, b = jax.jvp(lambda e: self._free_force(ctx, q0, e), (eps0,), (jnp.asarray(1.0, F64),))

        def matvec(v):  # K_ff v = -dF/dq v
            return -lin_q(v)

        diag = self._diag(ctx)
        x0 = jax.lax.stop_gradient(x0)
        rhs = b - matvec(x0)

        def solve(mv, r):
            return _pcg(mv, r, diag, self.cg_tol, self.cg_maxiter)

        dq, n_cg = jax.lax.custom_linear_solve(matvec, rhs, solve, symmetric=True, has_aux=True)
        q = x0 + dq
        residual = jnp.linalg.norm(jax.lax.stop_gradient(matvec(q) - b)) / jnp.linalg.norm(jax.lax.stop_gradient(b))
        u1, th1 = self._field(q, jnp.asarray(1.0, F64))

        # stress and grip forces: tangent of the loads along (u1, th1) at the reference
        from . import bonds

        def observables(u, th):
            bl = bonds.beam_loads(ctx.beam, self.scene, u, th, jnp.zeros_like(u), jnp.zeros_like(th))
            sig = fracture.nonlocal_stress(self.scene, bl, self.intact, params.thickness)
            f, _ = bonds.scatter_loads(bl, self.scene, self.intact, u.shape[0])
            return sig, f

        zu = jnp.zeros_like(u1)
        zt = jnp.zeros_like(th1)
        _, (sig1, f1) = jax.jvp(observables, (zu, zt), (u1, th1))
        area = self.specimen.width * params.thickness
        # the machine holds each grip against the bond forces on it: tension + on both grips
        f_top = jnp.sum(jnp.where(self.top, f1[:, 1], 0.0))
        f_bot = jnp.sum(jnp.where(self.bottom, f1[:, 1], 0.0))
        modulus = 0.5 * (-f_top + f_bot) / area
        gx = self.band_pinv @ u1[self.band, 0]
        gy = self.band_pinv @ u1[self.band, 1]
        e_xx, e_yy = gx[1], gy[2]
        return {"modulus": modulus, "poisson": -e_xx / e_yy, "modulus_local": modulus / e_yy, "e_yy_mid": e_yy,
                "sigma": sig1, "u": u1, "theta": th1, "q": q, "residual": residual,
                "cg_iterations": n_cg}

    # ------------------------------------------------------------------ public
    def response(self, params: Params, x0=None) -> dict:
        """See the class docstring.  ``params``: a Params of float64 scalars (or tracers)."""
        if x0 is None:
            x0 = jnp.zeros((self.nf, 3), F64)
        return self._response(params.astype(F64) if _concrete_params(params) else params, x0)

    def response_fn(self):
        """The un-jitted ``(params, x0) -> dict`` (to compose inside a caller's ``jit``/``grad``)."""
        return self._response_impl

    def cohesion(self, params):
        return fracture.cohesion(params, self.scene)


def _concrete_params(p) -> bool:
    return all(not isinstance(v, jax.core.Tracer) for v in jax.tree_util.tree_leaves(p))


def make_problem(specimen: Specimen, **kw) -> Problem:
    """A :class:`Problem` for ``specimen`` (``cg_tol``, ``cg_maxiter``)."""
    return Problem(specimen, **kw)


def failure_strains(problem: Problem, params, resp: dict, load: str, *, n_iter: int = 64):
    """First-failure strain of the specimen in ``load`` = "tension" | "compression".

    Returns a dict: ``branch_strain [3]`` (the smallest strain over the tested particles at which
    each branch is reached; ``1.0`` = not reached), ``strain`` (their minimum: the first failure),
    ``branch_particle [3]`` (argmin particles), ``per_particle [3, N]``.
    """
    sign = 1.0 if load == "tension" else -1.0
    s1, s2, _ = fracture.principal_stresses(sign * resp["sigma"])
    c = fracture.cohesion(params, problem.scene)
    lam = branch_failure_strains(params, s1, s2, c, n_iter=n_iter)  # [3, N]
    lam_t = jnp.where(problem.tested[None, :], lam, 1.0)
    return {"branch_strain": jnp.min(lam_t, axis=1), "strain": jnp.min(lam_t),
            "branch_particle": jnp.argmin(lam_t, axis=1), "per_particle": lam_t}


# ============================================================================ parametrisation
def to_params(base: Params, names: Sequence[str], z) -> Params:
    """``base`` with the fitted variables set from log-space values ``z [len(names)]``.

    ``E_b``, ``beam_radius_ratio``, ``sigma_Nt``, ``mu``: ``exp(z)``; ``sigma_Nc``: ``-exp(z)``;
    ``cohesion_scale``: ``c_min = exp(z) c_min(base)``, ``c_max = exp(z) c_max(base)``.
    """
    kw = {}
    for k, name in enumerate(names):
        v = jnp.exp(z[k])
        if name == "sigma_Nc":
            kw["sigma_Nc"] = -v
        elif name == "cohesion_scale":
            kw["c_min"] = v * base.c_min
            kw["c_max"] = v * base.c_max
        else:
            kw[name] = v
    return dataclasses.replace(base, **kw)


def from_params(p: Params, names: Sequence[str], base: Params | None = None) -> np.ndarray:
    """Inverse of :func:`to_params` (``cohesion_scale`` relative to ``base``; 1 if base is None)."""
    out = []
    for name in names:
        if name == "sigma_Nc":
            out.append(math.log(-float(p.sigma_Nc)))
        elif name == "cohesion_scale":
            out.append(0.0 if base is None else math.log(float(p.c_min) / float(base.c_min)))
        else:
            out.append(math.log(float(getattr(p, name))))
    return np.array(out)


def coordinate_matrix(names: Sequence[str]) -> np.ndarray:
    """The optimiser's coordinates ``y = A z`` from the log-space values ``z`` of :func:`to_params`.

    The identity, except that when both ``E_b`` and ``beam_radius_ratio`` are fitted the ``E_b``
    coordinate is ``log(E_b r^2)`` (``z_E + 2 z_r``): the beam's axial stiffness scale, which the
    modulus follows almost alone (``k_n = E_b pi r_b^2 / L0``), while the Poisson ratio follows ``r``
    alone.  In ``(log E_b, log r)`` the two targets form a narrow curved valley (the modulus moves
    twice as fast with ``log r`` as with ``log E_b``, the Poisson ratio barely with either) in which
    Adam's per-coordinate steps zig-zag; in these coordinates the Jacobian is nearly diagonal.
    """
    A = np.eye(len(names))
    if "E_b" in names and "beam_radius_ratio" in names:
        A[names.index("E_b"), names.index("beam_radius_ratio")] = 2.0
    return A


#: log-space box bounds of the fitted variables (values, not logs)
BOUNDS = {"E_b": (1e4, 1e14), "beam_radius_ratio": (1e-4, 1.0), "cohesion_scale": (1e-6, 1e6),
          "sigma_Nt": (1.0, 1e10), "sigma_Nc": (1.0, 1e10), "mu": (1e-3, 10.0)}


# ============================================================================ predictions
def predict(problem: Problem, params, x0=None, *, tau=0.0):
    """Macroscopic predictions of ``params`` (differentiable; un-jitted building block).

    Returns a dict: ``modulus``, ``poisson``, ``tensile_strength``, ``compressive_strength`` (Pa,
    magnitudes, exact first failure), their ``*_soft`` versions (branch soft-min with temperature
    ``tau``; equal to the exact ones at ``tau = 0``), ``tension``/``compression`` (the
    :func:`failure_strains` dicts) and ``response``.
    """
    resp = problem._response_impl(params, jnp.zeros((problem.nf, 3), F64) if x0 is None else x0)
    out = {"modulus": resp["modulus"], "poisson": resp["poisson"], "modulus_local": resp["modulus_local"],
           "response": resp}
    for load, key in (("tension", "tensile_strength"), ("compression", "compressive_strength")):
        fs = failure_strains(problem, params, resp, load)
        out[load] = fs
        out[key] = resp["modulus"] * fs["strain"]
        out[key + "_soft"] = resp["modulus"] * soft_min_log(fs["branch_strain"], tau)
    return out


# ============================================================================ targets
@dataclasses.dataclass(frozen=True)
class Targets:
    """Target macroscopic properties (SI) and relative tolerances; None = not a target."""

    modulus: float | None = None
    poisson_ratio: float | None = None
    tensile_strength: float | None = None
    compressive_strength: float | None = None
    tolerance: dict = dataclasses.field(default_factory=dict)
    sources: dict = dataclasses.field(default_factory=dict)

    def items(self):
        return [(k, getattr(self, k)) for k in TARGET_KEYS if getattr(self, k) is not None]

    def tol(self, key: str) -> float:
        return float(self.tolerance.get(key, DEFAULT_TOLERANCE[key]))

    @classmethod
    def from_dict(cls, d: dict, where: str = "targets") -> "Targets":
        tab = d.get("targets", d)
        if not isinstance(tab, dict):
            raise ConfigError(f"{where}: [targets] must be a table")
        kw = {}
        for k, v in tab.items():
            if k not in TARGET_KEYS:
                raise ConfigError(f"{where}.{k}: unknown target; known: {', '.join(TARGET_KEYS)}")
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigError(f"{where}.{k} = {v!r}: expected a finite number")
            if k != "poisson_ratio" and not v > 0:
                raise ConfigError(f"{where}.{k} = {v!r}: must be > 0 (strengths are magnitudes) [Pa]")
            if k == "poisson_ratio" and not -1 < v < 1:
                raise ConfigError(f"{where}.{k} = {v!r}: a 2D Poisson ratio lies in (-1, 1)")
            kw[k] = float(v)
        if not kw:
            raise ConfigError(f"{where}: no target given (known: {', '.join(TARGET_KEYS)})")
        tol = d.get("tolerance", {})
        for k, v in tol.items():
            if k not in TARGET_KEYS:
                raise ConfigError(f"{where}: tolerance.{k}: unknown target")
            if not (isinstance(v, (int, float)) and 0 < v < 1):
                raise ConfigError(f"{where}: tolerance.{k} = {v!r}: a relative tolerance in (0, 1)")
        src = d.get("sources", {})
        return cls(**kw, tolerance=dict(tol), sources={k: str(v) for k, v in src.items()})

    @classmethod
    def from_toml(cls, path) -> "Targets":
        path = Path(path)
        return cls.from_dict(read_toml(path, "targets file"), where=path.name)


#: default stop tolerances (relative), tighter than the issue's acceptance (1 % / 2 %)
DEFAULT_TOLERANCE = {"modulus": 2e-3, "poisson_ratio": 5e-3, "tensile_strength": 2e-3, "compressive_strength": 2e-3}


# ============================================================================ fit
@dataclasses.dataclass(frozen=True)
class FitOptions:
    """Settings of :func:`fit`.

      parameters: fitted variables (:data:`FIT_VARIABLES`).
      max_iterations: hard cap; optimizer: "rprop" (default) or "adam" (:func:`make_optimizer`);
      learning_rate: the initial step (in log units, so 0.1 is about 10 % per step); lr_decay,
        lr_min, adam_b1, adam_b2: Adam's decaying step and moments;
      dead_zone: gradient components below this fraction of the largest are zeroed;
      clip_norm: ``optax.clip_by_global_norm`` of the log-space gradient;
      branch_temperature: initial temperature of the branch soft-min in the loss (log units),
        annealed linearly to 0 over ``anneal_iterations`` (0: exact minimum from the start);
      patience: iterations without a 1 % improvement of the loss (after the anneal) before the
        fit is declared stuck;
      weights: per-target weights of the squared log residuals.
    """

    parameters: tuple = ("E_b", "beam_radius_ratio", "cohesion_scale", "sigma_Nt", "sigma_Nc")
    max_iterations: int = 300
    learning_rate: float = 0.1
    lr_decay: float = 0.98
    lr_min: float = 2e-3
    clip_norm: float = 1.0
    branch_temperature: float = 0.1
    anneal_iterations: int = 60
    patience: int = 60
    optimizer: str = "rprop"
    dead_zone: float = 1e-6
    adam_b1: float = 0.9
    adam_b2: float = 0.999
    weights: dict = dataclasses.field(default_factory=dict)


@dataclasses.dataclass
class FitResult:
    """Outcome of :func:`fit`.

      params: the fitted :class:`Params`; predictions: exact predicted properties [SI];
      targets; converged (bool); iterations; wall_s; history: one dict per iteration;
      branches: for each strength the deciding branch and particle;
      identifiability: sensitivities ``d log(prediction) / d log(parameter)``, the inactive
        parameters with the bound that keeps them inactive, and the null directions;
      message: a one-paragraph summary.
    """

    params: Params
    predictions: dict
    targets: Targets
    converged: bool
    iterations: int
    wall_s: float
    history: list
    branches: dict
    identifiability: dict
    message: str
    start: Params | None = None
    names: tuple = ()

    def relative_errors(self) -> dict:
        return {k: self.predictions[_PRED_KEY[k]] / v - 1.0 for k, v in self.targets.items()}

    def to_json(self) -> dict:
        return {
            "converged": self.converged, "iterations": self.iterations, "wall_s": self.wall_s,
            "parameters": list(self.names),
            "start": None if self.start is None else {k: self.start.to_dict()[k] for k in _PARAM_FIELDS},
            "fitted": {k: self.params.to_dict()[k] for k in _PARAM_FIELDS},
            "targets": dict(self.targets.items()), "predictions": self.predictions,
            "relative_errors": self.relative_errors(), "branches": self.branches,
            "identifiability": self.identifiability, "message": self.message,
        }


_PARAM_FIELDS = ("E_b", "beam_radius_ratio", "mu", "sigma_Nt", "sigma_Nc", "c_min", "c_max", "thickness")
_PRED_KEY = {"modulus": "modulus", "poisson_ratio": "poisson", "tensile_strength": "tensile_strength",
             "compressive_strength": "compressive_strength"}


def _residuals(pred, targets: Targets, soft: bool):
    r = []
    for k, v in targets.items():
        key = _PRED_KEY[k]
        if soft and k in ("tensile_strength", "compressive_strength"):
            key = key + "_soft"
        x = pred[key]
        r.append(jnp.log(x / v) if k != "poisson_ratio" else (x - v) / abs(v))
    return jnp.stack(r)


class Calibrator:
    """Jitted loss/gradient/Jacobian of one specimen, one target set and one parametrisation."""

    def __init__(self, problem: Problem, targets: Targets, names: Sequence[str], base: Params, weights=None):
        for n in names:
            if n not in FIT_VARIABLES:
                raise ConfigError(f"fit.parameters: unknown variable {n!r}; known: {', '.join(FIT_VARIABLES)}")
        if len(set(names)) != len(names):
            raise ConfigError(f"fit.parameters: {list(names)} lists a variable twice")
        self.problem, self.targets, self.names = problem, targets, tuple(names)
        self.base = base.astype(F64)
        w = dict(weights or {})
        self.w = jnp.asarray([float(w.get(k, 1.0)) for k, _ in targets.items()])

        self.A = jnp.asarray(coordinate_matrix(self.names))
        self.A_inv = jnp.asarray(np.linalg.inv(coordinate_matrix(self.names)))

        keys4 = ("modulus", "poisson", "tensile_strength", "compressive_strength")

        def objective(y, x0, tau, alpha, c):
            """``alpha * loss + c . log(predictions)``: with ``alpha = 1, c = 0`` the fit's loss; with
            ``alpha = 0, c = e_k`` its gradient is row ``k`` of the Jacobian of the log predictions
            (one compiled function for both, so the diagnosis costs no second compilation)."""
            p = to_params(self.base, self.names, self.A_inv @ y)
            pred = predict(problem, p, x0, tau=tau)
            r = _residuals(pred, targets, soft=True)
            lp = jnp.stack([jnp.log(jnp.abs(pred[k])) for k in keys4])
            aux = {k: pred[k] for k in ("modulus", "poisson", "modulus_local", "tensile_strength",
                                        "compressive_strength")}
            aux["log_preds"] = lp
            aux["q"] = pred["response"]["q"]
            aux["cg_iterations"] = pred["response"]["cg_iterations"]
            aux["residual"] = pred["response"]["residual"]
            for load in ("tension", "compression"):
                aux[load + "_branch_strain"] = pred[load]["branch_strain"]
                aux[load + "_branch_particle"] = pred[load]["branch_particle"]
            return alpha * 0.5 * jnp.sum(self.w * r * r) + jnp.sum(c * lp), aux

        self._vg = jax.jit(jax.value_and_grad(objective, has_aux=True))

    def value_and_grad(self, y, x0, tau):
        """``((loss, aux), d loss / d y)`` of the fit."""
        return self._vg(y, x0, jnp.asarray(tau, F64), jnp.asarray(1.0, F64), jnp.zeros(4, F64))

    def diagnose(self, z, x0):
        """``(J [4, n] = d log(prediction) / d z, aux)`` at log-space values ``z`` (4 adjoint solves)."""
        y = self.A @ jnp.asarray(z)
        rows = []
        aux = None
        for k in range(4):
            (_, aux), g = self._vg(y, x0, jnp.asarray(0.0, F64), jnp.asarray(0.0, F64), jnp.eye(4, dtype=F64)[k])
            rows.append(np.asarray(self.A.T @ g))
        return np.stack(rows), aux


def relative_dead_zone(threshold: float):
    """An optax transformation that zeroes the gradient components below ``threshold`` x the largest
    one.  Sign-based and normalising optimisers (rprop, Adam) take full-size steps on any non-zero
    component: an inactive branch that the soft-min still gives a vanishing weight (``1e-30``) would
    otherwise be pushed away at the full step for as long as its sign holds."""
    import optax

    def update(updates, state, params=None):
        gmax = jnp.max(jnp.abs(updates))
        return jnp.where(jnp.abs(updates) >= threshold * gmax, updates, 0.0), state

    return optax.GradientTransformation(lambda params: optax.EmptyState(), update)


def make_optimizer(opts: FitOptions):
    """The optax transformation of :func:`fit`.

    ``"rprop"`` (default): ``chain(clip_by_global_norm(clip_norm), rprop(learning_rate,
    max_step_size=4 learning_rate))``: sign steps whose size grows by 1.2 while a coordinate's
    gradient keeps its sign and halves when it flips (robust on this small, deterministic,
    anisotropic problem).  ``"adam"``: ``chain(clip_by_global_norm(clip_norm), scale_by_adam(b1,
    b2), step)`` with the step ``-max(lr_min, learning_rate * lr_decay^k)``.  Both start with
    :func:`relative_dead_zone`.
    """
    import optax

    clip = optax.chain(relative_dead_zone(opts.dead_zone), optax.clip_by_global_norm(opts.clip_norm))
    if opts.optimizer == "adam":
        return optax.chain(clip, optax.scale_by_adam(b1=opts.adam_b1, b2=opts.adam_b2),
                           optax.scale_by_schedule(lambda k: -jnp.maximum(opts.lr_min,
                                                                          opts.learning_rate * opts.lr_decay ** k)))
    if opts.optimizer == "rprop":
        return optax.chain(clip, optax.rprop(opts.learning_rate, min_step_size=1e-7,
                                             max_step_size=4 * opts.learning_rate))
    raise ConfigError(f"fit.optimizer = {opts.optimizer!r}: expected 'adam' or 'rprop'")


def _lr(opts: FitOptions, k: int) -> float:
    return max(opts.lr_min, opts.learning_rate * opts.lr_decay**k)


def fit(specimen_or_problem, targets: Targets, start: Params | None = None, options: FitOptions | None = None,
        *, progress: Callable[[str], None] | None = None, check_reachable: bool = True) -> FitResult:
    """Fit ``options.parameters`` of ``start`` (default Table 1) to ``targets`` with optax.

    Each iteration: one value-and-gradient (one forward and one adjoint linear solve, warm-
    started), one optimiser step (:func:`make_optimizer`) in log space, projection on
    :data:`BOUNDS`.  Stops when every target is met within its tolerance (exact predictions), or
    raises :class:`CalibrationError` with the reason when a target cannot be reached: the Poisson
    ratio outside the range the network spans (checked first), a parameter pinned at its bound,
    no progress for ``options.patience`` iterations, or ``max_iterations`` spent.

    Returns:
      :class:`FitResult`.
    """
    import optax

    _require_x64()
    opts = options or FitOptions()
    problem = specimen_or_problem if isinstance(specimen_or_problem, Problem) else make_problem(specimen_or_problem)
    start = (start or Params()).validate()
    names = tuple(opts.parameters)
    say = progress or (lambda s: None)
    if "poisson_ratio" in dict(targets.items()) and "beam_radius_ratio" not in names:
        say("note: a poisson_ratio target without beam_radius_ratio among the fitted parameters")
    cal = Calibrator(problem, targets, names, start, opts.weights)
    z = jnp.asarray(from_params(start, names, start))
    y = cal.A @ z
    lo = jnp.asarray([math.log(BOUNDS[n][0]) for n in names])
    hi = jnp.asarray([math.log(BOUNDS[n][1]) for n in names])
    if bool(jnp.any(z < lo) | jnp.any(z > hi)):
        raise ConfigError(f"fit: the start lies outside the bounds {BOUNDS}")
    if check_reachable:
        _check_poisson_reachable(problem, targets, start, names, say)

    tx = make_optimizer(opts)
    state = tx.init(y)
    x0 = jnp.zeros((problem.nf, 3), F64)
    history = []
    t0 = time.perf_counter()
    best = (math.inf, -1)
    converged = False
    reason = ""
    keys = [k for k, _ in targets.items()]
    k = 0
    for k in range(opts.max_iterations):
        tau = opts.branch_temperature * max(0.0, 1.0 - k / max(opts.anneal_iterations, 1))
        (loss, aux), g = cal.value_and_grad(y, x0, tau)
        z = cal.A_inv @ y
        g_z = cal.A.T @ g  # d loss / d z (for the bound test and the report)
        x0 = aux["q"]
        pred = {"modulus": float(aux["modulus"]), "poisson": float(aux["poisson"]),
                "tensile_strength": float(aux["tensile_strength"]),
                "compressive_strength": float(aux["compressive_strength"])}
        rel = {kk: pred[_PRED_KEY[kk]] / v - 1.0 for kk, v in targets.items()}
        met = all(abs(rel[kk]) <= targets.tol(kk) for kk in keys)
        p_now = to_params(start, names, np.asarray(z))
        rec = {"iteration": k, "loss_soft": float(loss), "tau": tau,
               "lr": _lr(opts, k) if opts.optimizer == "adam" else None,
               "grad_norm": float(jnp.linalg.norm(g)), "cg_iterations": int(aux["cg_iterations"]),
               "cg_residual": float(aux["residual"]), "wall_s": time.perf_counter() - t0,
               "params": {n: _value_of(p_now, n, start) for n in names}, "predictions": pred,
               "relative_errors": rel,
               "branches": {load: BRANCHES[int(np.argmin(np.asarray(aux[load + "_branch_strain"])))]
                            for load in ("tension", "compression")}}
        history.append(rec)
        say(_progress_line(rec, names, keys))
        if not np.all(np.isfinite(np.asarray(g))) or not math.isfinite(float(loss)):
            raise CalibrationError(f"fit: non-finite loss or gradient at iteration {k} ({rec})")
        if met:
            converged = True
            break
        exact_loss = 0.5 * sum(float(cal.w[i]) * _res_value(rel[kk], kk) ** 2 for i, kk in enumerate(keys))
        if k >= opts.anneal_iterations and exact_loss < 0.99 * best[0]:
            best = (exact_loss, k)  # progress is judged once the branch soft-min is off
        pinned = _pinned(np.asarray(z), np.asarray(g_z), np.asarray(lo), np.asarray(hi), names)
        if best[1] >= 0 and k - best[1] >= opts.patience:
            reason = f"no progress for {opts.patience} iterations"
            break
        if pinned and best[1] >= 0 and k - best[1] >= max(10, opts.patience // 3):
            reason = "parameter(s) pinned at their bounds: " + ", ".join(pinned)
            break
        updates, state = tx.update(g, state, y)
        y = cal.A @ jnp.clip(cal.A_inv @ optax.apply_updates(y, updates), lo, hi)
    wall = time.perf_counter() - t0
    z = cal.A_inv @ y
    params = to_params(start, names, np.asarray(z))
    params = Params.from_dict({f: float(np.asarray(getattr(params, f))) for f in Params.names()})
    last = history[-1]
    result = FitResult(params=params, predictions=dict(last["predictions"]), targets=targets, converged=converged,
                       iterations=len(history), wall_s=wall, history=history, branches={},
                       identifiability={}, message="", start=start, names=names)
    result.branches, result.identifiability = _diagnose(cal, problem, np.asarray(z), x0, params, names, start)
    if converged and result.identifiability["inactive"]:
        # a parameter that decides nothing has drifted wherever the branch soft-min pushed it (it may
        # run far off: its gradient is tiny but of constant sign, and the step ignores its size);
        # put it back to its start value if the predictions stay the same there
        z_start = from_params(start, names, start)
        z_try = np.asarray(z).copy()
        inact = list(result.identifiability["inactive"])
        for nm in inact:
            z_try[names.index(nm)] = z_start[names.index(nm)]
        params_try = to_params(start, names, z_try)
        params_try = Params.from_dict({f: float(np.asarray(getattr(params_try, f))) for f in Params.names()})
        br, idt = _diagnose(cal, problem, z_try, x0, params_try, names, start)
        a = np.asarray(result.identifiability["log_predictions"])
        b = np.asarray(idt["log_predictions"])
        if np.all(np.abs(a - b) < 1e-12):
            z, params = jnp.asarray(z_try), params_try
            result.params, result.branches, result.identifiability = params, br, idt
            result.identifiability["reset_to_start"] = inact
    if not converged:
        if not reason:
            reason = f"max_iterations = {opts.max_iterations} spent"
        raise CalibrationError(_unreachable_message(result, reason))
    result.message = _summary(result)
    return result


def _res_value(rel, key):
    return math.log1p(rel) if key != "poisson_ratio" else rel


def _value_of(p, name, base):
    if name == "cohesion_scale":
        return float(np.asarray(p.c_min)) / float(base.c_min)
    return float(np.asarray(getattr(p, name)))


def _pinned(z, g, lo, hi, names):
    out = []
    for i, n in enumerate(names):
        if (z[i] <= lo[i] + 1e-9 and g[i] > 0) or (z[i] >= hi[i] - 1e-9 and g[i] < 0):
            out.append(f"{n} = {math.exp(z[i]):.4g} (bound)")
    return out


def _progress_line(rec, names, keys) -> str:
    short = {"modulus": "E", "poisson_ratio": "nu", "tensile_strength": "T", "compressive_strength": "C"}
    errs = " ".join(f"{short[k]} {100 * rec['relative_errors'][k]:+.2f}%" for k in keys)
    ps = " ".join(f"{n}={v:.4g}" for n, v in rec["params"].items())
    return (f"it {rec['iteration']:4d}  loss {rec['loss_soft']:.3e}  [{errs}]  {ps}  "
            f"(T: {rec['branches']['tension']}, C: {rec['branches']['compression']}; cg {rec['cg_iterations']}; "
            f"{rec['wall_s']:.1f} s)")


def _check_poisson_reachable(problem, targets, start, names, say):
    nu_t = targets.poisson_ratio
    if nu_t is None:
        return
    if "beam_radius_ratio" not in names:
        return
    lo_r, hi_r = BOUNDS["beam_radius_ratio"]
    vals = []
    for r in (lo_r, 0.3, hi_r):
        vals.append(float(problem.response(start.replace(beam_radius_ratio=r))["poisson"]))
    nmin, nmax = min(vals), max(vals)
    say(f"Poisson ratio of this specimen for beam_radius_ratio in [{lo_r:g}, {hi_r:g}]: "
        f"{vals[0]:.4f} .. {vals[-1]:.4f}")
    tol = targets.tol("poisson_ratio")
    if nu_t < nmin * (1 - tol) or nu_t > nmax * (1 + tol):
        raise CalibrationError(
            f"target poisson_ratio = {nu_t:g} cannot be reached: this specimen's Poisson ratio stays within "
            f"[{nmin:.4f}, {nmax:.4f}] for beam_radius_ratio in [{lo_r:g}, {hi_r:g}] (it depends on the beam "
            f"radius ratio only, through k_s / k_n = 3 r_b^2 / L0^2, and on the bond network); choose a target "
            f"in that range or drop it")


def _diagnose(cal: Calibrator, problem, z, x0, params, names, base):
    """Deciding branches and the sensitivities d log(prediction) / d log(parameter)."""
    J, pred = cal.diagnose(z, x0)  # [4, n]
    branches = {}
    for load in ("tension", "compression"):
        bs = np.asarray(pred[load + "_branch_strain"])
        bp = np.asarray(pred[load + "_branch_particle"])
        b = int(np.argmin(bs))
        E = float(pred["modulus"])
        branches[load] = {
            "deciding_branch": BRANCHES[b], "first_particle": int(bp[b]),
            "first_particle_fixed": bool(np.asarray(problem.specimen.scene.fixed)[int(bp[b])]),
            "strain": float(bs[b]),
            "branch_strengths_Pa": {BRANCHES[i]: (float(E * bs[i]) if bs[i] < 1.0 else None) for i in range(3)},
        }
    rows = ("modulus", "poisson", "tensile_strength", "compressive_strength")
    sens = {rows[i]: {n: float(J[i, j]) for j, n in enumerate(names)} for i in range(4)}
    tkeys = [_PRED_KEY[k] for k, _ in cal.targets.items()]
    Jt = np.stack([J[rows.index(k)] for k in tkeys]) if tkeys else np.zeros((0, len(names)))
    u, s, vt = np.linalg.svd(Jt, full_matrices=True)
    smax = s.max() if s.size else 1.0
    rank = int(np.sum(s > 1e-6 * smax))
    null = []
    for v in vt[rank:]:
        v = v / np.abs(v).max()
        null.append({n: round(float(v[j]), 4) for j, n in enumerate(names) if abs(v[j]) > 1e-3})
    inactive = {}
    for j, n in enumerate(names):
        if np.all(np.abs(Jt[:, j]) < 1e-9):
            inactive[n] = _inactive_bound(n, branches, params)
    ident = {"sensitivity_dlog_pred_dlog_param": sens, "singular_values": [float(x) for x in s],
             "rank": rank, "n_parameters": len(names), "null_directions": null, "inactive": inactive,
             "log_predictions": [float(x) for x in np.asarray(pred["log_preds"])]}
    return branches, ident


def _inactive_bound(name, branches, params):
    """Why a fitted parameter has no influence, and the bound that keeps it so."""
    bt = branches["tension"]["branch_strengths_Pa"]
    bc = branches["compression"]["branch_strengths_Pa"]
    if name == "sigma_Nt":
        ratio = branches["tension"]
        decided = min(v for v in bt.values() if v is not None)
        cut = bt["tension_cutoff"]
        if cut is None:
            return "the tensile cut-off is never reached in these tests"
        # branch strength is proportional to sigma_Nt: inactive while sigma_Nt > sigma_Nt * decided / cut
        bound = float(params.sigma_Nt) * decided / cut
        return (f"the {ratio['deciding_branch']} branch decides the tensile strength; sigma_Nt only needs to stay "
                f"above {bound:.4g} Pa (now {float(params.sigma_Nt):.4g} Pa): not determined by these targets")
    if name == "sigma_Nc":
        decided = min(v for v in bc.values() if v is not None)
        cut = bc["compression_cutoff"]
        if cut is None:
            return "the compressive cut-off is never reached in these tests"
        bound = float(params.sigma_Nc) * decided / cut
        return (f"the {branches['compression']['deciding_branch']} branch decides the compressive strength; "
                f"sigma_Nc only needs to stay below {bound:.4g} Pa (now {float(params.sigma_Nc):.4g} Pa): not "
                f"determined by these targets")
    if name == "cohesion_scale":
        return "neither strength is decided by the Coulomb branch: the cohesion only needs to stay large enough"
    return "no target depends on it"


def _unreachable_message(res: FitResult, reason: str) -> str:
    rel = res.relative_errors()
    bad = [f"{k} = {v:.6g} (best {res.predictions[_PRED_KEY[k]]:.6g}, {100 * rel[k]:+.2f} %, tolerance "
           f"{100 * res.targets.tol(k):.2g} %)" for k, v in res.targets.items() if abs(rel[k]) > res.targets.tol(k)]
    lines = [f"calibration failed: the target(s) {'; '.join(bad)} cannot be reached with the fitted parameters "
             f"{list(res.names)} ({reason}, after {res.iterations} iterations)."]
    ident = res.identifiability
    if ident.get("inactive"):
        lines.append("Parameters without influence: " + "; ".join(f"{k}: {v}" for k, v in ident["inactive"].items()))
    if ident and len(res.targets.items()) > ident.get("rank", 0):
        lines.append(f"The Jacobian of the targets has rank {ident['rank']} < {len(res.targets.items())} targets: "
                     "these targets cannot all be met by these parameters (fit more parameters, e.g. sigma_Nt / "
                     "sigma_Nc / mu, or drop a target).")
    lines.append(f"Deciding branches: tension {res.branches['tension']['deciding_branch']}, compression "
                 f"{res.branches['compression']['deciding_branch']}.")
    return " ".join(lines)


def _summary(res: FitResult) -> str:
    rel = res.relative_errors()
    s = [f"converged in {res.iterations} iterations ({res.wall_s:.1f} s): " +
         ", ".join(f"{k} {100 * rel[k]:+.3f} %" for k, _ in res.targets.items())]
    s.append(f"tension decided by the {res.branches['tension']['deciding_branch']} branch, compression by the "
             f"{res.branches['compression']['deciding_branch']} branch")
    ident = res.identifiability
    if ident["inactive"]:
        s.append("not determined: " + "; ".join(f"{k} ({v})" for k, v in ident["inactive"].items()))
    if ident.get("reset_to_start"):
        s.append(f"reset to the start value (no influence on any prediction): {', '.join(ident['reset_to_start'])}")
    if ident["null_directions"]:
        s.append("unconstrained combinations (d log param): " + "; ".join(str(d) for d in ident["null_directions"]))
    return ". ".join(s)


# ============================================================================ Voigt estimate
def voigt_estimate(specimen: Specimen, params: Params) -> dict:
    """Uniform-strain (Voigt) estimates of the 2D modulus and Poisson ratio (``docs/model.md`` 7).

    ``formula``: the section's closed form ``E = (2 Z phi / pi) k_n (k_n + k_t) / (3 k_n + k_t) / h``,
    ``nu = (k_n - k_t) / (3 k_n + k_t)`` with ``Z = 2 B / N``, ``phi = 1`` (a tessellation) and
    the bond-mean ``k_n = E_b A_b / L0``, ``k_t = 12 E_b I_b / L0^3``.  ``network``: the same
    uniform-strain assumption evaluated exactly on this network (every bond's own length, direction
    and stiffness; no assumption ``L0 = 2R``): ``C = (1 / (A h)) sum_b L0^2 [k_n n n n n + k_t (t n)(t n)]``,
    ``E_yy = 1 / S_yyyy``, ``nu_yx = -S_xxyy / S_yyyy`` (plane stress, ``S = C^-1``).
    """
    sc = specimen.scene.to_numpy()
    ba = sc.bond_active
    i, j = sc.bond_i[ba], sc.bond_j[ba]
    r_b = float(params.beam_radius_ratio) * 0.5 * (sc.radius[i] + sc.radius[j])
    L0 = sc.bond_L0[ba]
    E_b = float(params.E_b)
    k_n = E_b * np.pi * r_b**2 / L0
    k_t = 12.0 * E_b * (np.pi * r_b**4 / 4.0) / L0**3
    h = float(params.thickness)
    n_part = int(sc.active.sum())
    Z = 2.0 * int(ba.sum()) / n_part
    kn, kt = k_n.mean(), k_t.mean()
    E_f = (2 * Z * 1.0 / np.pi) * kn * (kn + kt) / (3 * kn + kt) / h
    nu_f = (kn - kt) / (3 * kn + kt)
    n = sc.bond_d0[ba] / L0[:, None]
    t = np.stack([-n[:, 1], n[:, 0]], 1)
    # Voigt vectors (xx, yy, xy engineering): bond strain measures
    a_n = np.stack([n[:, 0] ** 2, n[:, 1] ** 2, n[:, 0] * n[:, 1]], 1)      # n.eps.n
    a_t = np.stack([t[:, 0] * n[:, 0], t[:, 1] * n[:, 1], 0.5 * (t[:, 0] * n[:, 1] + t[:, 1] * n[:, 0])], 1)  # t.eps.n
    A = float(sc.area[sc.active].sum())
    C = ((k_n * L0**2)[:, None, None] * a_n[:, :, None] * a_n[:, None, :]
         + (k_t * L0**2)[:, None, None] * a_t[:, :, None] * a_t[:, None, :]).sum(0) / (A * h)
    S = np.linalg.inv(C)
    return {"formula": {"modulus": float(E_f), "poisson": float(nu_f), "Z": Z, "phi": 1.0, "k_n_mean": float(kn),
                        "k_t_mean": float(kt)},
            "network": {"modulus": float(1.0 / S[1, 1]), "poisson": float(-S[0, 1] / S[1, 1])}}


def modulus_study(specimen: Specimen, base: Params | None = None, ratios=(0.0125, 0.05, 0.1, 0.2, 0.3, 0.5, 1.0),
                  E_b_values=(1e8, 5e8, 2.5e9)) -> dict:
    """Effective modulus and Poisson ratio against ``E_b`` and ``beam_radius_ratio``, with the
    Voigt estimates (:func:`voigt_estimate`) and their ratios."""
    base = base or Params()
    prob = make_problem(specimen)
    rows = []
    for r in ratios:
        p = base.replace(beam_radius_ratio=float(r))
        resp = prob.response(p)
        v = voigt_estimate(specimen, p)
        E, El, nu = float(resp["modulus"]), float(resp["modulus_local"]), float(resp["poisson"])
        rows.append({"beam_radius_ratio": float(r), "E_b": float(p.E_b), "modulus": E, "modulus_local": El,
                     "poisson": nu, "voigt_formula_modulus": v["formula"]["modulus"],
                     "voigt_network_modulus": v["network"]["modulus"], "voigt_formula_poisson": v["formula"]["poisson"],
                     "voigt_network_poisson": v["network"]["poisson"],
                     "ratio_to_formula": E / v["formula"]["modulus"],
                     "ratio_local_to_formula": El / v["formula"]["modulus"],
                     "ratio_to_network": E / v["network"]["modulus"],
                     "ratio_local_to_network": El / v["network"]["modulus"],
                     "cg_iterations": int(resp["cg_iterations"]), "cg_residual": float(resp["residual"])})
    lin = []
    p0 = base
    E0 = float(prob.response(p0)["modulus"])
    for Eb in E_b_values:
        E = float(prob.response(p0.replace(E_b=float(Eb)))["modulus"])
        lin.append({"E_b": float(Eb), "modulus": E, "modulus_over_E_b": E / Eb,
                    "linearity_error": E / (E0 * Eb / float(p0.E_b)) - 1.0})
    return {"specimen": specimen.info, "by_radius_ratio": rows, "by_E_b": lin}


# ============================================================================ full verification run
def verify(specimen: Specimen, params: Params, load: str = "tension", *, strain_rate: float = 1e-8,
           start_fraction: float = 0.7, end_fraction: float = 2.0, frame_strain: float | None = None,
           frames_per_segment: int = 100, contact: bool = False, relaxation_damping: float = 0.0,
           dt_fraction: float = 0.5, problem: Problem | None = None, stop_after_drop: float = 0.5,
           from_rest: bool = False, progress: Callable[[str], None] | None = None) -> dict:
    """The full, non-smooth run: the specimen with fracture on, loaded to failure at ``strain_rate``.

    The run starts *on the quasi-static path*: at ``start_fraction`` x the predicted first-failure
    strain, from the linear static solution and with its velocity field (``strain_rate`` x the
    unit-strain displacement and rotation fields), so there is no start-up transient to wait out;
    the grips then move at constant speed (``Forcing.boundary_velocity``) towards ``end_fraction``
    x the predicted strain (``from_rest=True``: the free particles start at rest instead, the
    classic start with a loading transient).  The run is the pure :func:`seaice_jax.simulate` (compiled once) in
    segments of ``frames_per_segment`` frames, one frame every ``frame_strain`` of strain (default
    predicted strain / 1000, so the sampled peak is within 0.1 % of the true one), and stops at the
    end of the segment in which the stress has dropped below ``stop_after_drop`` x its peak.  Timestep: ``dt_fraction`` x :func:`stable_timestep`.

    Effective stress of every frame: the bond forces on the grips (the reactions, from the frame's
    bond mask, positions and velocities, so damping forces count) / (width x thickness), both grips
    averaged; reported as a positive magnitude for the load.  Nominal strain = change of grip
    separation / gauge length.

    Returns:
      dict: ``strain``, ``stress``, ``broken_bonds`` arrays, ``peak_stress`` [Pa], ``strain_at_peak``,
      ``predicted_strength``, ``predicted_strain``, ``gap`` = peak / predicted - 1,
      ``first_break_strain``, ``modulus_measured`` (slope of the frames before the first broken
      bond), run statistics.
    """
    from . import bonds
    from .rollout import simulate
    from .timestep import stable_timestep

    _require_x64()
    if load not in ("tension", "compression"):
        raise ConfigError(f"verify: load = {load!r}: expected 'tension' or 'compression'")
    say = progress or (lambda s: None)
    sign = 1.0 if load == "tension" else -1.0
    prob = problem or make_problem(specimen)
    p64 = params.astype(F64)
    pred = jax.jit(lambda p: predict(prob, p))(p64)
    lam_pred = float(pred[load]["strain"])
    strength_pred = float(pred["tensile_strength" if load == "tension" else "compressive_strength"])
    E = float(pred["modulus"])
    u1 = np.asarray(pred["response"]["u"])
    th1 = np.asarray(pred["response"]["theta"])
    sc = specimen.scene
    fixed = np.asarray(sc.fixed) & np.asarray(sc.active)
    lam0 = start_fraction * lam_pred
    lam1 = end_fraction * lam_pred
    forcing = Forcing(boundary_velocity=sign * strain_rate * u1 * fixed[:, None])
    cfg = specimen_config(specimen, forcing, fracture=True, contact=contact, relaxation_damping=relaxation_damping)
    if contact:
        from . import contact as contact_mod

        cfg = contact_mod.sized_config(cfg, sc)
    t_e = time.perf_counter()
    est = stable_timestep(sc, params, forcing, cfg)
    dt = dt_fraction * est.dt_max
    t_est = time.perf_counter() - t_e
    frame_strain = frame_strain or lam_pred / 1000.0
    spf = max(1, round(frame_strain / strain_rate / dt))
    dt = frame_strain / strain_rate / spf  # whole steps per frame
    cfg = cfg.replace(steps_per_frame=int(spf))
    n_total = math.ceil((lam1 - lam0) / frame_strain)
    n_seg = math.ceil(n_total / frames_per_segment)
    say(f"verify {load}: predicted first failure at strain {lam_pred:.4e} ({strength_pred / 1e3:.2f} kPa); "
        f"start at {start_fraction:g} x, rate {strain_rate:g}/s, dt {dt:.4g} s ({est.limited_by}), "
        f"{spf} steps/frame, up to {n_total} frames; {cfg.describe()}")
    d_sc, d_fo = sc.astype(F64), forcing.astype(F64)
    st = initial_state(sc, F64, velocity=sign * strain_rate * u1, omega=sign * strain_rate * th1)
    # grips too (initial_state zeroes the velocity of fixed particles; the step drives them)
    st = st.replace(u=jnp.asarray(sign * lam0 * u1), theta=jnp.asarray(sign * lam0 * th1),
                    vel=jnp.asarray(sign * strain_rate * u1), omega=jnp.asarray(sign * strain_rate * th1))
    if from_rest:
        st = st.replace(vel=jnp.asarray(sign * strain_rate * u1 * fixed[:, None]), omega=jnp.zeros_like(st.omega))

    cfg_nf = specimen_config(specimen)
    ctx = make_context(cfg_nf, p64, d_sc, Forcing().astype(F64))
    n = sc.n_particles
    top_m = np.zeros(n, bool)
    bot_m = np.zeros(n, bool)
    top_m[: len(specimen.top)] = specimen.top
    bot_m[: len(specimen.bottom)] = specimen.bottom
    area = specimen.width * float(params.thickness)
    real = jnp.asarray(sc.bond_active)

    def grip_stress(u, th, v, om, intact):
        bl = bonds.beam_loads(ctx.beam, d_sc, u, th, v, om)
        f, _ = bonds.scatter_loads(bl, d_sc, intact, u.shape[0])
        return 0.5 * (-jnp.sum(jnp.where(top_m, f[:, 1], 0.0)) + jnp.sum(jnp.where(bot_m, f[:, 1], 0.0))) / area

    @jax.jit
    def frame_obs(fr):
        s = jax.vmap(grip_stress)(fr["u"], fr["theta"], fr["vel"], fr["omega"], fr["bond_intact"])
        nb = jnp.sum(real[None, :] & ~fr["bond_intact"], axis=1)
        return s, nb, fr["time"]

    s0 = float(jax.jit(grip_stress)(st.u, st.theta, st.vel, st.omega, st.bond_intact))
    strains, stresses, broken = [lam0], [sign * s0], [0]
    t0 = time.perf_counter()
    state = st
    peak = sign * s0
    steps = 0
    compile_s = None
    for seg in range(n_seg):
        ts = time.perf_counter()
        state, frames = simulate(cfg, p64, d_sc, d_fo, dt, frames_per_segment, state)
        s, nb, tt = jax.device_get(frame_obs(frames))
        if compile_s is None:
            compile_s = time.perf_counter() - ts
        if int(state.bad_step) >= 0:
            raise CalibrationError(f"verify {load}: the run diverged at step {int(state.bad_step)} "
                                   f"(particle {int(state.bad_particle)})")
        steps += frames_per_segment * spf
        strains.extend(lam0 + strain_rate * np.asarray(tt))
        stresses.extend(sign * np.asarray(s))
        broken.extend(np.asarray(nb).tolist())
        peak = max(peak, max(stresses))
        say(f"  segment {seg + 1}/{n_seg}: strain {strains[-1]:.4e}, stress {stresses[-1] / 1e3:.2f} kPa "
            f"(peak {peak / 1e3:.2f}), broken bonds {broken[-1]}, {time.perf_counter() - t0:.1f} s")
        if stresses[-1] < stop_after_drop * peak and broken[-1] > 0:
            break
    wall = time.perf_counter() - t0
    strains, stresses, broken = np.array(strains), np.array(stresses), np.array(broken)
    kp = int(np.argmax(stresses))
    fb = np.flatnonzero(broken > 0)
    # modulus: least-squares slope of the pre-failure frames (before the first broken bond)
    n_lin = max(3, int(fb[0]) if len(fb) else kp)
    slope = float(np.polyfit(strains[:n_lin], stresses[:n_lin], 1)[0])
    return {
        "load": load, "strain_rate": strain_rate, "start_fraction": start_fraction, "from_rest": from_rest,
        "contact": bool(cfg.contact),
        "relaxation_damping": relaxation_damping,
        "strain": strains, "stress": stresses, "broken_bonds": broken,
        "peak_stress": float(stresses[kp]), "strain_at_peak": float(strains[kp]),
        "predicted_strength": strength_pred, "predicted_strain": lam_pred,
        "gap": float(stresses[kp]) / strength_pred - 1.0,
        "first_break_strain": float(strains[fb[0]]) if len(fb) else None,
        "first_break_over_predicted": float(strains[fb[0]] / lam_pred) if len(fb) else None,
        "broken_bonds_at_peak": int(broken[kp]), "broken_bonds_final": int(broken[-1]),
        "n_bonds": int(np.asarray(sc.bond_active).sum()), "modulus_predicted": E, "modulus_measured": slope,
        "stress_at_start_over_linear": float(stresses[0] / (E * lam0)) if lam0 > 0 else None,
        "dt": dt, "dt_estimate": est.dt_max, "estimate_s": t_est, "steps": steps, "wall_s": wall,
        "compile_s": compile_s, "physics": cfg.describe(),
        "first_particle": int(pred[load]["branch_particle"][int(np.argmin(np.asarray(pred[load]["branch_strain"])))]),
        "final_positions": np.asarray(sc.x_ref) + np.asarray(state.u), "final_angles": np.asarray(state.theta),
        "final_bond_intact": np.asarray(state.bond_intact),
    }


# ============================================================================ configuration files
_CONFIG_TABLES = {"specimen", "targets", "tolerance", "sources", "fit", "params", "verify", "output"}
_SPECIMEN_KEYS = {"builder", "width", "height", "n_particles", "seed", "cohesion_seed", "pixel_size", "lloyd_steps"}
_FIT_KEYS = {f.name for f in dataclasses.fields(FitOptions)}
_VERIFY_KEYS = {"enabled", "loads", "strain_rate", "start_fraction", "end_fraction", "contact",
                "relaxation_damping", "frame_strain", "tolerance"}
_OUTPUT_KEYS = {"params", "report", "figure"}


@dataclasses.dataclass
class CalibrationConfig:
    """A parsed calibration configuration (see ``calibration/README.md`` for the layout)."""

    specimen: dict
    targets: Targets
    fit: FitOptions
    start: Params
    verify: dict
    output: dict
    source: str


def _check(table, allowed, where):
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: expected a table")
    for k in table:
        if k not in allowed:
            raise ConfigError(f"{where}.{k}: unknown key; allowed: {', '.join(sorted(allowed))}")


def load_config(path) -> CalibrationConfig:
    """Parse a calibration TOML file.

    Tables: ``[specimen]`` (:func:`build_specimen` arguments), ``[targets]`` (values, or
    ``file = "targets.toml"`` relative to this file, which holds ``[targets]``, ``[tolerance]``,
    ``[sources]``), ``[fit]`` (:class:`FitOptions` fields), ``[params]`` (the start; Table 1 for the
    rest), ``[verify]`` (the full fracture runs), ``[output]`` (``params``, ``report``, ``figure``
    paths relative to this file).
    """
    path = Path(path)
    data = read_toml(path, "calibration configuration")
    name = path.name
    _check(data, _CONFIG_TABLES, name)
    base = path.parent
    spec = dict(data.get("specimen", {}))
    _check(spec, _SPECIMEN_KEYS, f"{name}:specimen")
    tg = data.get("targets")
    if not isinstance(tg, dict):
        raise ConfigError(f"{name}: a [targets] table is required (values, or file = 'targets.toml')")
    if "file" in tg:
        if set(tg) != {"file"}:
            raise ConfigError(f"{name}:targets: give either file = ... or the target values, not both")
        targets = Targets.from_toml((base / tg["file"]).resolve())
    else:
        targets = Targets.from_dict({"targets": tg, "tolerance": data.get("tolerance", {}),
                                     "sources": data.get("sources", {})}, where=f"{name}:targets")
    fit_t = dict(data.get("fit", {}))
    _check(fit_t, _FIT_KEYS, f"{name}:fit")
    if "parameters" in fit_t:
        fit_t["parameters"] = tuple(fit_t["parameters"])
    try:
        fit_opts = FitOptions(**fit_t)
    except TypeError as e:
        raise ConfigError(f"{name}:fit: {e}") from None
    for n in fit_opts.parameters:
        if n not in FIT_VARIABLES:
            raise ConfigError(f"{name}:fit.parameters: unknown variable {n!r}; known: {', '.join(FIT_VARIABLES)}")
    start = Params.from_dict(data.get("params", {}), where=f"{name}:params")
    ver = dict(data.get("verify", {}))
    _check(ver, _VERIFY_KEYS, f"{name}:verify")
    out = dict(data.get("output", {}))
    _check(out, _OUTPUT_KEYS, f"{name}:output")
    # output names are relative to the current directory, not to the config's folder: running a
    # configuration shipped in the repository never rewrites the committed results beside it
    out = {k: str(Path(v).resolve()) for k, v in out.items()}
    return CalibrationConfig(specimen=spec, targets=targets, fit=fit_opts, start=start, verify=ver, output=out,
                             source=str(path))


def fitted_toml(result: FitResult, specimen: Specimen, *, command: str = "", verification: dict | None = None) -> str:
    """The fitted parameters as a run configuration that ``seaice-jax run`` accepts.

    A ``[params]`` table (every field), preceded by a comment block with the calibration record,
    and a ``[scene]`` -- the built-in sheet with cells of the specimen's mean area, because the
    beam parameters are tied to the particle size (``k_n = E_b pi (r R)^2 / L0`` grows with ``R``,
    so the same ``E_b`` and ``beam_radius_ratio`` on other cells give another modulus).
    """
    rel = result.relative_errors()
    spacing = math.sqrt(specimen.mean_cell_area)
    lines = [
        "# Fitted by seaice_jax.calibrate" + (f": {command}" if command else ""),
        f"# {time.strftime('%Y-%m-%d %H:%M:%S')}; {result.message}",
        f"# specimen: {specimen.builder} block {specimen.width / 1e3:g} km x {specimen.height / 1e3:g} km, "
        f"{specimen.n_particles} particles (mean cell area {specimen.mean_cell_area / 1e6:.4g} km^2), "
        f"{specimen.scene.n_active_bonds} bonds",
        f"# fitted: {', '.join(result.names)} (log space); {result.iterations} iterations, {result.wall_s:.1f} s",
    ]
    for k, v in result.targets.items():
        src = result.targets.sources.get(k, "")
        lines.append(f"#   {k:22s} target {v:.6g}  predicted {result.predictions[_PRED_KEY[k]]:.6g}  "
                     f"({100 * rel[k]:+.3f} %)" + (f"  [{src}]" if src else ""))
    for load in ("tension", "compression"):
        b = result.branches[load]
        lines.append(f"#   {load}: decided by the {b['deciding_branch']} branch (first particle {b['first_particle']})")
    for k, v in result.identifiability.get("inactive", {}).items():
        lines.append(f"#   not determined: {k}: {v}")
    if verification:
        for load, v in verification.items():
            lines.append(f"#   full fracture run, {load}: peak {v['peak_stress'] / 1e3:.3f} kPa, predicted "
                         f"{v['predicted_strength'] / 1e3:.3f} kPa (gap {100 * v['gap']:+.2f} %)")
    lines.append("# These beam parameters hold for particles of the specimen's size: the scene below is the")
    lines.append("# built-in sheet with cells of the same mean area.")
    lines += ["", "[scene]", 'builtin = "sheet"', "", "[scene.sheet]", "nx = 30", "ny = 15",
              f"spacing = {spacing:.6g}   # m, sqrt(mean cell area of the specimen)", "jitter = 0.3", "seed = 0",
              'wall = "east"', "", result.params.to_toml().rstrip(), "",
              "[wind]", 'kind = "ramp"', "velocity = [22.0, 0.0]", "ramp_hours = 24.0", "",
              "[run]", "hours = 6.0", 'dt = "auto"', "output_interval_s = 1800.0", 'precision = "float64"', ""]
    return "\n".join(lines)


def stress_strain_figure(runs: dict, path, *, targets: Targets | None = None, title: str = "",
                         specimen: Specimen | None = None):
    """Effective stress against nominal strain of the verification runs (one column per load),
    with the linear elastic solution, the predicted first failure, the measured peak and the
    target; with ``specimen``, a second row shows the specimen at the end of each run (broken bonds
    red, the first particle to fail ringed).  Written to ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection, PolyCollection

    loads_ = [k for k in ("tension", "compression") if k in runs]
    maps = specimen is not None and all("final_positions" in runs[k] for k in loads_)
    nrow = 2 if maps else 1
    fig, axs = plt.subplots(nrow, len(loads_), figsize=(5.8 * len(loads_), 4.2 + (5.6 if maps else 0)),
                            squeeze=False, gridspec_kw={"height_ratios": [1, 1.6] if maps else [1]})
    for col, load in enumerate(loads_):
        ax = axs[0, col]
        r = runs[load]
        eps = np.asarray(r["strain"]) * 1e3
        ax.plot(eps, np.asarray(r["stress"]) / 1e3, "k-", lw=1.2, label="full fracture run")
        E = r["modulus_predicted"]
        e_lin = np.array([0.0, r["predicted_strain"]])
        ax.plot(e_lin * 1e3, E * e_lin / 1e3, "b--", lw=1, label="linear elastic solve")
        ax.plot([r["predicted_strain"] * 1e3], [r["predicted_strength"] / 1e3], "bo",
                label=f"predicted first failure {r['predicted_strength'] / 1e3:.2f} kPa")
        ax.plot([r["strain_at_peak"] * 1e3], [r["peak_stress"] / 1e3], "rx", ms=9,
                label=f"measured peak {r['peak_stress'] / 1e3:.2f} kPa ({100 * r['gap']:+.2f} %)")
        key = "tensile_strength" if load == "tension" else "compressive_strength"
        tv = getattr(targets, key) if targets is not None else None
        if tv is not None:
            ax.axhline(tv / 1e3, color="g", ls=":", lw=1, label=f"target {tv / 1e3:.2f} kPa")
        ax.set_xlabel(f"nominal {load} strain [1e-3]")
        ax.set_ylabel(f"effective {load} stress [kPa]")
        ax.set_title(f"{load}, strain rate {r['strain_rate']:g}/s (run starts at {r['start_fraction']:g} x)",
                     fontsize=9)
        ax.set_xlim(0, None)
        ax.set_ylim(0, None)
        ax.legend(fontsize=7, loc="lower right")
        if maps:
            ax = axs[1, col]
            sc = specimen.scene.to_numpy()
            pos, th = np.asarray(r["final_positions"]), np.asarray(r["final_angles"])
            polys = []
            for k in range(sc.n_particles):
                if not sc.active[k]:
                    continue
                m = int(sc.n_vertices[k])
                c, s_ = math.cos(th[k]), math.sin(th[k])
                v = sc.vertices[k, :m] @ np.array([[c, s_], [-s_, c]])
                polys.append((v + pos[k]) / 1e3)
            colors = np.where(sc.fixed[sc.active], "0.55", "0.9")
            ax.add_collection(PolyCollection(polys, facecolors=colors, edgecolors="0.6", linewidths=0.1))
            br = sc.bond_active & ~np.asarray(r["final_bond_intact"])
            seg = np.stack([pos[sc.bond_i[br]], pos[sc.bond_j[br]]], 1) / 1e3
            ax.add_collection(LineCollection(seg, colors="r", linewidths=0.8))
            fp = r.get("first_particle")
            if fp is not None:
                ax.plot([pos[fp, 0] / 1e3], [pos[fp, 1] / 1e3], "o", mfc="none", mec="b", ms=10, mew=1.5)
            ax.set_aspect("equal")
            ax.autoscale()
            ax.set_xlabel("x [km]")
            ax.set_ylabel("y [km] (load axis; grips dark)")
            ax.set_title(f"end of the run: {int(br.sum())} of {r['n_bonds']} bonds broken (red); "
                         f"first failure ringed", fontsize=9)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ============================================================================ command line
def add_calibrate_parser(subparsers):
    """Add ``calibrate CONFIG.toml [--out fitted.toml]`` to an argparse sub-parser collection and
    return the sub-parser (its default ``func`` is :func:`calibrate_command`)."""
    p = subparsers.add_parser(
        "calibrate", help="fit beam and failure parameters to target uniaxial strengths (optax, gradients)",
        description="Fit Params of a uniaxial specimen to target modulus / Poisson ratio / strengths "
                    "(calibration/README.md); writes the fitted Params as a run configuration.")
    p.add_argument("config", help="calibration configuration (TOML), e.g. calibration/geophysical.toml")
    p.add_argument("--out", help="fitted parameters (TOML run configuration); default: the config's output.params "
                   "(relative to the current directory), else CONFIG-STEM_fitted.toml in the current directory")
    p.add_argument("--report", help="JSON report (default: OUT with .json when --out is given, else the config's "
                   "output.report, else OUT with .json)")
    p.add_argument("--verify", dest="verify", action="store_true", default=None,
                   help="run the full fracture verification (default: the config's verify.enabled)")
    p.add_argument("--no-verify", dest="verify", action="store_false", help="skip the verification runs")
    p.add_argument("--max-iterations", type=int, help="override fit.max_iterations")
    p.add_argument("--quiet", action="store_true", help="no per-iteration progress")
    p.set_defaults(func=calibrate_command)
    return p


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    return x


def calibrate_command(args) -> int:
    """``seaice-jax calibrate``: returns 0 on success, 3 when a target cannot be reached (the
    message says why), 4 when the verification misses its tolerance, 2 on a configuration error."""
    jax.config.update("jax_enable_x64", True)  # the application (not the library) chooses
    say = (lambda s: None) if getattr(args, "quiet", False) else (lambda s: print(s, file=sys.stderr, flush=True))
    try:
        cc = load_config(args.config)
    except ConfigError as e:
        print(f"seaice-jax calibrate: error: {e}", file=sys.stderr)
        return 2
    asked = getattr(args, "out", None)
    out = asked or cc.output.get("params") or str(Path.cwd() / (Path(args.config).stem + "_fitted.toml"))
    if asked:  # the report and figure go with the output that was asked for, not to the config's names
        report_path = getattr(args, "report", None) or str(Path(out).with_suffix(".json"))
        figure_path = str(Path(out).with_suffix(".png")) if cc.output.get("figure") else None
    else:
        report_path = getattr(args, "report", None) or cc.output.get("report") or str(Path(out).with_suffix(".json"))
        figure_path = cc.output.get("figure")
    opts = cc.fit
    if getattr(args, "max_iterations", None):
        opts = dataclasses.replace(opts, max_iterations=int(args.max_iterations))
    do_verify = cc.verify.get("enabled", False) if getattr(args, "verify", None) is None else bool(args.verify)
    t0 = time.perf_counter()
    say(f"seaice-jax calibrate {args.config}")
    spec = build_specimen(**cc.specimen)
    say(f"  specimen: {spec.builder}, {spec.width / 1e3:g} x {spec.height / 1e3:g} km, {spec.n_particles} particles "
        f"({spec.info['n_grip_bottom']} + {spec.info['n_grip_top']} in the grips), {spec.scene.n_active_bonds} bonds, "
        f"mean cell area {spec.mean_cell_area / 1e6:.4g} km^2 ({spec.info['build_s']:.1f} s)")
    say("  targets: " + ", ".join(f"{k} = {v:.6g}" for k, v in cc.targets.items()))
    say(f"  fitting {list(opts.parameters)} with {opts.optimizer} (log space)")
    problem = make_problem(spec)
    report = {"config": str(args.config), "specimen": spec.info, "targets": dict(cc.targets.items()),
              "sources": cc.targets.sources, "fit_options": _jsonable(dataclasses.asdict(opts))}
    try:
        res = fit(problem, cc.targets, cc.start, opts, progress=say)
    except CalibrationError as e:
        print(f"seaice-jax calibrate: {e}", file=sys.stderr)
        report["error"] = str(e)
        Path(report_path).write_text(json.dumps(_jsonable(report), indent=2))
        return 3
    say("  " + res.message)
    report["fit"] = _jsonable(res.to_json())
    report["fit"]["history"] = _jsonable(res.history)
    verification = {}
    rc = 0
    if do_verify:
        vt = float(cc.verify.get("tolerance", 0.10))
        for load in cc.verify.get("loads", ["tension", "compression"]):
            r = verify(spec, res.params, load, strain_rate=float(cc.verify.get("strain_rate", 1e-8)),
                       start_fraction=float(cc.verify.get("start_fraction", 0.7)),
                       end_fraction=float(cc.verify.get("end_fraction", 2.0)),
                       frame_strain=cc.verify.get("frame_strain"), contact=bool(cc.verify.get("contact", False)),
                       relaxation_damping=float(cc.verify.get("relaxation_damping", 0.0)), problem=problem,
                       progress=say)
            key = "tensile_strength" if load == "tension" else "compressive_strength"
            tv = getattr(cc.targets, key)
            r["target"] = tv
            r["peak_vs_target"] = None if tv is None else r["peak_stress"] / tv - 1.0
            verification[load] = r
            msg = (f"  full fracture run, {load}: peak {r['peak_stress'] / 1e3:.3f} kPa at strain "
                   f"{r['strain_at_peak']:.4e}; predicted first failure {r['predicted_strength'] / 1e3:.3f} kPa "
                   f"(gap {100 * r['gap']:+.2f} %)")
            if tv is not None:
                msg += f"; target {tv / 1e3:.3f} kPa ({100 * r['peak_vs_target']:+.2f} %)"
                if abs(r["peak_vs_target"]) > vt:
                    rc = 4
                    msg += f"  -- OUTSIDE the verification tolerance {100 * vt:g} %"
            say(msg + f" [{r['wall_s']:.1f} s]")
        report["verification"] = _jsonable({k: {kk: vv for kk, vv in v.items() if not kk.startswith("final_")}
                                            for k, v in verification.items()})
        fig = figure_path
        if fig:
            stress_strain_figure(verification, fig, targets=cc.targets, specimen=spec,
                                 title=f"{Path(args.config).name}: fitted {', '.join(res.names)}")
            say(f"  wrote {fig}")
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    Path(out).write_text(fitted_toml(res, spec, command=f"seaice-jax calibrate {args.config}",
                                     verification=verification or None))
    report["wall_s"] = time.perf_counter() - t0
    Path(report_path).write_text(json.dumps(_jsonable(report), indent=2))
    say(f"  wrote {out} and {report_path} ({report['wall_s']:.1f} s in all)")
    return rc


def main(argv=None) -> int:
    """``python -m seaice_jax.calibrate CONFIG.toml [--out ...]`` (the same as ``seaice-jax calibrate``)."""
    from .cli import main as cli_main

    return cli_main(["calibrate", *(sys.argv[1:] if argv is None else argv)])

if __name__ == "__main__":
    sys.exit(main())
