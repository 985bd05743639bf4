"""Cohesive beam bonds (André et al. 2012) in 2D: axial, shear and bending, with damping.

A bond is an Euler-Bernoulli beam of circular section whose ends are rigidly attached to the
centroids of its two particles.  The 2D co-rotational law (``docs/model.md`` section 1.4) is exactly
``(F, M) = -dU/d(x, theta)`` of the elastic energy

    U = 1/2 k_n (L - L0)^2 + (E_b I_b / L0) (2 psi_i^2 + 2 psi_i psi_j + 2 psi_j^2)

with ``psi`` the rotation of each end relative to the chord (tested against ``jax.grad`` of
:func:`beam_energy`).  Damping is stiffness-proportional (Rayleigh-beta), written as a fraction
``zeta_b`` of critical damping:

* axial: a dashpot ``c_n = 2 zeta_b sqrt(k_n m_eff)`` on ``dL/dt``;
* bending/shear: ``psi -> psi + beta_b dpsi/dt`` in the moments, ``beta_b = 2 zeta_b / omega_b``,
  ``omega_b`` the faster of the bond's shear (``12 E_b I_b / L0^3`` on ``m_eff``) and rotation
  (``4 E_b I_b / L0`` on ``I_eff``) frequencies, so the fastest bending mode of a single bond gets
  exactly ``zeta_b`` and slower ones less.

Both damping forces derive from a Rayleigh dissipation function (the same quadratic forms applied
to the rates), so they never add energy; the shear force is taken from the moments with the
*current* length, ``V = -(M_i + M_j) / L``, which makes every bond exactly torque-free about the
pair (angular momentum is conserved to round-off).

Beam geometry (:func:`beam_section`, ``docs/model.md`` 1.2): ``r_b = beam_radius_ratio * (R_i + R_j) / 2``
with ``R = sqrt(area / pi)``, and ``Config.beam_section``:

* ``"circular"`` (the paper's reading, default): a round beam of radius ``r_b``,
  ``A_b = pi r_b^2``, ``I_b = pi r_b^4 / 4``.  ``k_n = E_b A_b / L0`` grows with the particle size
  (``r_b^2 / L0 ~ R``), so the sheet's modulus ``~ k_n / h`` does too.
* ``"rectangular"``: a beam through the ice, of depth the ice thickness ``h`` and width
  ``2 r_b``, ``A_b = 2 r_b h``, ``I_b = h (2 r_b)^3 / 12`` (bending in the plane of the ice).
  ``k_n ~ r_b / L0`` and ``k_s = 12 E_b I_b / L0^3 ~ (r_b / L0)^3`` do not depend on the particle
  size: the network's modulus and Poisson ratio are the same at every resolution.

The extreme fibre is at ``r_b`` from the beam axis in both.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp

from . import safe
from .config import BEAM_SECTIONS
from .geometry import cross2, perp


@dataclasses.dataclass(frozen=True)
class BeamCoefficients:
    """Per-bond beam constants ``[B]`` (computed from Params and the scene inside the step).

      k_n N/m        axial stiffness E_b A_b / L0
      k_b N m        bending constant E_b I_b / L0
      c_n N s/m      axial dashpot
      beta_b s       bending/shear Rayleigh-beta
      area m^2       beam cross-section A_b (stress diagnostics)
      radius m       beam radius (half-width) r_b: the extreme fibre's distance from the axis
    """

    k_n: Any
    k_b: Any
    c_n: Any
    beta_b: Any
    area: Any
    radius: Any


jax.tree_util.register_dataclass(
    BeamCoefficients, data_fields=["k_n", "k_b", "c_n", "beta_b", "area", "radius"], meta_fields=[]
)


def beam_section(section: str, beam_radius_ratio, mean_radius, thickness):
    """Beam radius (half-width) ``r_b`` [m], section area ``A_b`` [m^2] and second moment ``I_b``
    [m^4] (module doc; ``docs/model.md`` 1.2).  Works on numpy and JAX arrays alike.

    Args:
      section: ``"circular"`` or ``"rectangular"``.
      beam_radius_ratio: ``r_b / R_mean`` [1].
      mean_radius: ``[B]`` mean equivalent radius ``(R_i + R_j) / 2`` of the two particles [m].
      thickness: ice thickness ``h`` [m] (the rectangular section's depth).
    """
    r_b = beam_radius_ratio * mean_radius
    if section == "circular":
        return r_b, math.pi * r_b**2, math.pi * r_b**4 / 4.0
    if section == "rectangular":
        return r_b, 2.0 * r_b * thickness, thickness * (2.0 * r_b) ** 3 / 12.0
    raise ValueError(f"beam section = {section!r}: expected one of {BEAM_SECTIONS}")


def beam_coefficients(params, scene, inv_mass, inv_inertia, section: str = "circular") -> BeamCoefficients:
    """Beam constants of every bond.

    Args:
      params: :class:`~seaice_jax.params.Params`.
      scene: the scene (``radius``, ``bond_i``, ``bond_j``, ``bond_L0``).
      inv_mass ``[N]`` 1/kg and inv_inertia ``[N]`` 1/(kg m^2): zero on fixed and padding particles.
      section: ``Config.beam_section`` (:func:`beam_section`).
    """
    i, j = scene.bond_i, scene.bond_j
    r_b, a_b, i_b = beam_section(section, params.beam_radius_ratio, 0.5 * (scene.radius[i] + scene.radius[j]),
                                 params.thickness)
    inv_L0 = safe.reciprocal(scene.bond_L0)
    k_n = params.E_b * a_b * inv_L0
    k_b = params.E_b * i_b * inv_L0
    inv_meff = inv_mass[i] + inv_mass[j]
    inv_ieff = inv_inertia[i] + inv_inertia[j]
    m_eff = safe.reciprocal(inv_meff)
    c_n = 2.0 * params.zeta_b * safe.sqrt(k_n * m_eff)
    k_s = 12.0 * k_b * inv_L0**2
    omega_b2 = jnp.maximum(k_s * inv_meff, 4.0 * k_b * inv_ieff)
    beta_b = safe.divide(2.0 * params.zeta_b, safe.sqrt(omega_b2))
    return BeamCoefficients(k_n=k_n, k_b=k_b, c_n=c_n, beta_b=beta_b, area=a_b, radius=r_b)


def _kinematics(scene, u, theta):
    """Chord, unit chord, length, extension ``L - L0`` and end rotations of every bond.

    Written without cancellation so that float32 resolves small strains: with the relative
    displacement ``delta = u_j - u_i`` and the float64-built reference chord ``d0``,
    ``L - L0 = (2 d0.delta + delta.delta) / (L + L0)`` and the chord rotation is
    ``atan2(d0 x delta, L0^2 + d0.delta)`` (``d0 x d0 = 0`` removed exactly).
    """
    i, j = scene.bond_i, scene.bond_j
    d0 = scene.bond_d0
    delta = u[j] - u[i]
    d = d0 + delta  # current chord, from the precise reference chord
    n, L = safe.unit(d)
    d0_delta = jnp.sum(d0 * delta, axis=-1)
    ext = safe.divide(2.0 * d0_delta + jnp.sum(delta * delta, axis=-1), L + scene.bond_L0)
    # chord rotation since bond creation, measured directly (no wrap needed below |pi|)
    dphi = safe.arctan2(cross2(d0, delta), scene.bond_L0**2 + d0_delta)
    psi_i = safe.wrap_angle(theta[i] - scene.bond_theta_i0 - dphi)
    psi_j = safe.wrap_angle(theta[j] - scene.bond_theta_j0 - dphi)
    return d, n, L, ext, psi_i, psi_j


def beam_loads(coef: BeamCoefficients, scene, u, theta, vel, omega):
    """Forces and moments of every bond (intact or not; the caller masks).

    Args:
      coef: :class:`BeamCoefficients`.
      scene: bond topology and reference geometry.
      u ``[N, 2]`` m, theta ``[N]`` rad, vel ``[N, 2]`` m/s, omega ``[N]`` rad/s.

    Returns:
      dict of ``[B]``-leading arrays:
        ``force_i [B, 2]`` N, force ON particle i (particle j gets the opposite);
        ``moment_i``, ``moment_j [B]`` N m, moments ON i and j (counter-clockwise +);
        ``axial [B]`` N, axial force (tension +); ``shear [B]`` N;
        ``chord [B, 2]`` m, the current vector from i to j.
    """
    i, j = scene.bond_i, scene.bond_j
    d, n, L, ext, psi_i, psi_j = _kinematics(scene, u, theta)
    t = perp(n)
    dv = vel[j] - vel[i]
    L_dot = jnp.sum(dv * n, axis=-1)
    phi_dot = safe.divide(jnp.sum(dv * t, axis=-1), L)
    psid_i = omega[i] - phi_dot
    psid_j = omega[j] - phi_dot
    axial = coef.k_n * ext + coef.c_n * L_dot
    a_i = psi_i + coef.beta_b * psid_i
    a_j = psi_j + coef.beta_b * psid_j
    m_i = -coef.k_b * (4.0 * a_i + 2.0 * a_j)
    m_j = -coef.k_b * (2.0 * a_i + 4.0 * a_j)
    shear = -safe.divide(m_i + m_j, L)  # torque-free pair: M_i + M_j + L V = 0
    f_i = axial[:, None] * n - shear[:, None] * t
    return {"force_i": f_i, "moment_i": m_i, "moment_j": m_j, "axial": axial, "shear": shear, "chord": d}


def beam_energy(coef: BeamCoefficients, scene, u, theta, intact):
    """Elastic energy ``U`` [J] stored in the intact bonds (scalar)."""
    _, _, _, ext, psi_i, psi_j = _kinematics(scene, u, theta)
    e = 0.5 * coef.k_n * ext**2 + coef.k_b * (2 * psi_i**2 + 2 * psi_i * psi_j + 2 * psi_j**2)
    return jnp.sum(jnp.where(intact, e, 0.0))


def scatter_loads(loads, scene, intact, n_particles: int):
    """Sum bond loads onto particles: ``(force [N, 2], moment [N])`` from the ``intact`` bonds."""
    mask = intact.astype(loads["axial"].dtype)
    f = loads["force_i"] * mask[:, None]
    force = jax.ops.segment_sum(f, scene.bond_i, n_particles) - jax.ops.segment_sum(f, scene.bond_j, n_particles)
    moment = jax.ops.segment_sum(loads["moment_i"] * mask, scene.bond_i, n_particles) + jax.ops.segment_sum(
        loads["moment_j"] * mask, scene.bond_j, n_particles
    )
    return force, moment
