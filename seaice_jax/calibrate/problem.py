"""The specimen's elastic phase as a differentiable function of ``Params``, and its predictions.

:class:`Problem` / :func:`make_problem`: the linear static response to a unit nominal strain of the
grips is solved on the free degrees of freedom (``x``, ``y``, ``theta`` of every free particle) by
a Jacobi-preconditioned conjugate gradient (:func:`_pcg`) inside ``jax.lax.custom_linear_solve``:
the matrix-vector product is the ``jax.linearize`` of the engine's own force function
(``step.loads``), so the stiffness is never re-derived, and the derivative with respect to
``Params`` is the implicit one (one more solve with the same operator), never an unrolled
iteration.  From the solution: the effective Young's modulus (grip reaction / cross-section /
nominal strain), the Poisson ratio (affine fit of the displacements in the central third) and the
per-particle non-local stress per unit strain (``fracture.nonlocal_stress``).

:func:`failure_strains`: the specimen's first failure is the exact minimum over the particles the
fracture step tests (grips included) of the branch roots (:mod:`.roots`); :func:`predict`: the
macroscopic predictions (modulus, Poisson ratio, strengths = effective stress at that strain).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .. import bonds, fracture
from ..forcing import Forcing
from ..params import Params
from ..step import loads, make_context
from .errors import F64, _require_x64
from .roots import branch_failure_strains, soft_min_log
from .specimen import Specimen, specimen_config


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

    def __init__(self, specimen: Specimen, *, cg_tol: float = 1e-11, cg_maxiter: int = 20000,
                 beam_section: str = "circular"):
        _require_x64()
        self.specimen = specimen
        sc = specimen.scene
        self.scene = sc.astype(F64)
        self.config = specimen_config(specimen).replace(bonds=True, beam_section=beam_section)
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
    """A :class:`Problem` for ``specimen`` (``cg_tol``, ``cg_maxiter``, ``beam_section``: the
    ``Config.beam_section`` of the beams, ``"circular"`` or ``"rectangular"``)."""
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
