"""Stable-timestep estimate from the linearised equations of motion (host side).

The explicit integrators here (velocity Verlet with the damping force taken at the half-step
velocity, and symplectic Euler) applied to one damped mode ``x'' + 2 zeta w x' + w^2 x = 0`` are
stable for

    w dt < 2 (sqrt(1 + zeta^2) - zeta)                                    (docs/model.md 6.1)

(derived from the 2x2 amplification matrix: trace ``2 - h^2 - 2 zeta h``, determinant
``1 - 2 zeta h`` with ``h = w dt``; checked numerically in ``tests/test_timestep.py``).

The fastest mode ``w_max`` is the largest eigenvalue of ``M^-1/2 K M^-1/2`` over the free degrees
of freedom (x, y translation and rotation of every free particle, so all beam modes -- axial,
shear, bending, rotation -- are included), where the stiffness ``K = -dF/dq`` is the Jacobian of
the *actual* force function of the step, obtained by ``jax.jvp`` inside a jitted Lanczos iteration
(:func:`_largest_eigenpair`).  Its damping ratio is the Rayleigh quotient of the damping matrix
``C = -dF/dq'`` in that mode.  Quadratic ocean drag adds a damping-only limit ``dt < 2 m / c``
with ``c = 2 rho_o C_o A v_ref`` (``v_ref`` = the larger of 1 m/s and the free-drift speed in the
strongest wind of the forcing).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from . import contact
from .config import Config
from .integrator import critical_h
from .forcing import Forcing
from .state import initial_state
from .step import loads, make_context, prepare


@dataclasses.dataclass(frozen=True)
class TimestepEstimate:
    """The stable-timestep estimate and what limits it.

      dt_max s        largest stable timestep (the run refuses a larger ``dt`` unless forced)
      omega_max rad/s fastest linear mode of the bonded network (0 without bonds)
      zeta            damping ratio of that mode
      dt_elastic s    limit from that mode (inf without bonds)
      dt_drag s       limit from the quadratic ocean drag (inf without ocean drag)
      dt_contact s    limit from the contact stiffness (inf without contact)
    """

    dt_max: float
    omega_max: float
    zeta: float
    dt_elastic: float
    dt_drag: float
    dt_contact: float = math.inf

    @property
    def limited_by(self) -> str:
        limits = {"bond modes": self.dt_elastic, "ocean drag": self.dt_drag, "contact stiffness": self.dt_contact}
        return min(limits, key=limits.get)

    def __str__(self) -> str:
        parts = [f"stable dt <= {self.dt_max:.4g} s (limited by {self.limited_by})"]
        if math.isfinite(self.dt_elastic):
            parts.append(f"bonds {self.dt_elastic:.4g} s (fastest mode {self.omega_max:.4g} rad/s, "
                         f"damping ratio {self.zeta:.3g})")
        if math.isfinite(self.dt_contact):
            parts.append(f"contact {self.dt_contact:.4g} s")
        if math.isfinite(self.dt_drag):
            parts.append(f"drag {self.dt_drag:.4g} s")
        return "; ".join(parts)


def _max_wind_speed(forcing: Forcing) -> float:
    w = forcing.wind
    if w.kind in ("constant", "ramp"):
        return float(np.linalg.norm(np.asarray(w.velocity)))
    if w.kind == "grid":
        return float(np.max(np.hypot(np.asarray(w.grid_u), np.asarray(w.grid_v))))
    return 0.0


def _largest_eigenpair(matvec, nf: int, dtype, k: int = 96, seed: int = 0):
    """Largest eigenvalue (an upper estimate) and its Ritz vector of a symmetric operator on
    ``[nf, 3]`` arrays: ``k`` Lanczos steps with full re-orthogonalisation, all in one jitted call
    (``lax.scan``, no host round trip per product).

    The returned value is the largest Ritz value plus its residual norm ``|beta_k s_k|``: a symmetric
    matrix has an eigenvalue within that distance of the Ritz value, so the estimate errs on the
    safe (smaller-dt) side.  Small systems (``3 nf <= k``) are solved exactly, column by column.
    """
    ndof = 3 * nf
    if ndof <= k:
        cols = jax.jit(jax.vmap(matvec))(jnp.eye(ndof, dtype=dtype).reshape(ndof, nf, 3))
        kmat = np.asarray(cols, np.float64).reshape(ndof, ndof).T
        w, v = np.linalg.eigh(0.5 * (kmat + kmat.T))
        return float(w[-1]), jnp.asarray(v[:, -1].reshape(nf, 3), dtype)

    @jax.jit
    def run(v0):
        v0 = v0 / jnp.sqrt(jnp.sum(v0 * v0))
        basis = jnp.zeros((k, nf, 3), dtype)

        def body(carry, i):
            basis, v, v_prev, beta_prev = carry
            basis = basis.at[i].set(v)
            w = matvec(v) - beta_prev * v_prev
            alpha = jnp.sum(w * v)
            w = w - alpha * v
            # full re-orthogonalisation against the basis so far (rows > i are zero)
            w = w - jnp.tensordot(jnp.tensordot(basis, w, axes=([1, 2], [0, 1])), basis, axes=(0, 0))
            beta = jnp.sqrt(jnp.sum(w * w))
            v_next = jnp.where(beta > 0, w / jnp.where(beta > 0, beta, 1.0), 0.0)
            return (basis, v_next, v, beta), (alpha, beta)

        (basis, _, _, _), (alphas, betas) = jax.lax.scan(
            body, (basis, v0, jnp.zeros_like(v0), jnp.zeros((), dtype)), jnp.arange(k))
        return basis, alphas, betas

    v0 = jax.random.normal(jax.random.PRNGKey(seed), (nf, 3), dtype)
    basis, alphas, betas = run(v0)
    a, b = np.asarray(alphas, np.float64), np.asarray(betas, np.float64)
    t = np.diag(a) + np.diag(b[:-1], 1) + np.diag(b[:-1], -1)
    w, s = np.linalg.eigh(t)
    theta, sv = float(w[-1]), s[:, -1]
    resid = abs(b[-1] * sv[-1])
    ritz = jnp.tensordot(jnp.asarray(sv, dtype), basis, axes=(0, 0))
    return theta + resid, ritz


def stable_timestep(scene, params, forcing: Forcing | None = None, config: Config | None = None, state=None) -> TimestepEstimate:
    """Estimate the largest stable timestep of ``scene`` under ``params``.

    Args:
      scene: :class:`~seaice_jax.state.Scene`.
      params: :class:`~seaice_jax.params.Params` (concrete values).
      forcing: the forcing (for the drag limit); default none.
      config: the run's configuration (default: :meth:`Config.for_scene`).
      state: linearise about this state (default: the reference configuration at rest).
    """
    forcing = forcing or Forcing()
    config = config or Config.for_scene(scene, forcing)
    dtype = jnp.float64 if jax.config.read("jax_enable_x64") else jnp.float32
    # the linearisation leaves out fracture (no bond breaks in a probe) and contact: contact has
    # its own bound from its stiffness (contact.stable_dt, below), and tracing the narrow phase
    # through jvp / vmap made this estimate compile for minutes on small scenes
    cfg = config.replace(precision="float64" if dtype == jnp.float64 else "float32", fracture=False, contact=False)
    sc = scene.astype(dtype)
    prm = params.astype(dtype)
    frc = forcing.astype(dtype)
    st = prepare(cfg, initial_state(scene, dtype) if state is None else state, sc)
    st_extra = st.extra
    dt_probe = jnp.asarray(1.0, dtype)  # history terms see a nominal dt; stiffness does not depend on it
    ctx = make_context(cfg, prm, sc, frc)

    free = np.asarray(scene.active) & ~np.asarray(scene.fixed)
    idx = np.flatnonzero(free)
    nf = len(idx)

    # ---- drag limit
    dt_drag = math.inf
    if cfg.ocean_drag and nf:
        p = params
        v_term = _max_wind_speed(forcing) * math.sqrt(max(p.rho_a * p.C_a, 0.0) / max(p.rho_o * p.C_o, 1e-300))
        v_ref = max(1.0, v_term)
        rate = 2.0 * p.rho_o * p.C_o * v_ref / (p.rho_i * p.thickness)  # c / m
        if rate > 0:
            dt_drag = 2.0 / rate

    # ---- elastic limit
    omega_max, zeta = 0.0, 0.0
    if nf and cfg.bonds and scene.n_active_bonds:
        mass = np.asarray(ctx.mass, np.float64)[idx]
        inertia = np.asarray(ctx.inertia, np.float64)[idx]
        # mass scaling S = M^-1/2 on the [nf, 3] grid of free dofs (x, y, theta)
        scale = jnp.asarray(np.stack([mass, mass, inertia], axis=1) ** -0.5, dtype)

        def force_of(q, qd):
            u = st.u.at[idx].add(q[:, :2])
            th = st.theta.at[idx].add(q[:, 2])
            vel = st.vel.at[idx].add(qd[:, :2])
            om = st.omega.at[idx].add(qd[:, 2])
            f, m, _, _, _ = loads(cfg, ctx, u, th, vel, om, st.bond_intact, st.time, st_extra, dt_probe)
            return jnp.concatenate([f[idx], m[idx, None]], axis=1)

        zeros = jnp.zeros((nf, 3), dtype)

        def k_mv(y):  # S K S y with K = -dF/dq
            return -scale * jax.jvp(lambda q: force_of(q, zeros), (zeros,), (scale * y,))[1]

        def c_mv(y):  # S C S y with C = -dF/dq'
            return -scale * jax.jvp(lambda qd: force_of(zeros, qd), (zeros,), (scale * y,))[1]

        lam, phi = _largest_eigenpair(k_mv, nf, dtype)
        if lam > 0:
            omega_max = math.sqrt(lam)
            zeta = max(0.0, float(jnp.sum(phi * jax.jit(c_mv)(phi))) / (float(jnp.sum(phi * phi)) * 2.0 * omega_max))
    dt_elastic = critical_h(zeta) / omega_max if omega_max > 0 else math.inf
    dt_contact = math.inf
    if config.contact and nf:
        # contacts are not active in the reference configuration: the contact term states its own
        # limit from its stiffness (contact.stable_dt)
        dt_contact = float(contact.stable_dt(params, scene, config))
    dt_max = min(dt_elastic, dt_drag, dt_contact)
    return TimestepEstimate(dt_max=dt_max, omega_max=omega_max, zeta=zeta, dt_elastic=dt_elastic, dt_drag=dt_drag,
                            dt_contact=dt_contact)
