"""Fracture: the non-local stress of each particle, the Mohr-Coulomb envelope, bonds broken as masks.

West et al. (2022) section 3.2, eqs. 5-10; ``docs/model.md`` sections 2, 3 and 12.5.

* :func:`nonlocal_stress` -- eq. 10, the symmetric Cauchy stress of every particle from the beam
  forces of the bonds it still has, ``Omega = area x thickness``.
* :func:`principal_stresses` -- closed form (no ``eigh``), gradient-safe at isotropic stress.
* :func:`mohr_coulomb_margin` -- **the one place that owns the sign convention** of the failure
  test: its inputs are tension-positive (the model's convention, Table 1's cut-offs), it converts
  to compression-positive principal stresses for the Coulomb line of eq. 5, and applies the
  mean-stress cut-offs of eqs. 6-7 in tension-positive form.
* :func:`update_bonds` -- the step's fracture term: ``(new_intact, diag)``.  ``"nonlocal"`` mode
  (the paper; default) tests each particle's stress and, where it leaves the envelope, breaks the
  bonds on one side of the plane through the centroid perpendicular to the most tensile principal
  direction; ``"local"`` mode tests every bond on its own (to measure the paper's claim that local
  failure fragments more).

Gradient policy (``docs/model.md`` 10.3): the stresses and margins are differentiable; the
masks are hard switches computed from ``lax.stop_gradient`` copies, so the mask never carries a
gradient and, before anything breaks, a run with fracture on has the same gradient as one without.
Padding particles (area 0) have zero stress with a zero gradient (``safe.divide``).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from . import safe

_sg = jax.lax.stop_gradient


# ----------------------------------------------------------------------------- stress
def bond_virial(bond_loads):
    """Per-bond symmetric virial ``S_b = 1/2 (r_ij (x) f_ij + f_ij (x) r_ij)`` ``[B, 2, 2]`` [N m].

    ``r_ij`` is the current chord from i to j and ``f_ij`` the force ON i by the bond; for particle j
    the bond gives the same tensor (``r_ji = -r_ij``, ``f_ji = -f_ij``).  A stretched bond
    (``f_ij`` parallel to ``r_ij``) gives a positive (tensile) tensor.
    """
    r = bond_loads["chord"]
    f = bond_loads["force_i"]
    rf = r[:, :, None] * f[:, None, :]
    return 0.5 * (rf + jnp.swapaxes(rf, -1, -2))


def nonlocal_stress(scene, bond_loads, bond_intact, thickness):
    """Eq. 10: the non-local Cauchy stress of every particle, ``[N, 2, 2]`` [Pa], tension positive.

    ``sigma_i = 1 / (2 Omega_i) sum_{intact bonds b of i} S_b`` with ``Omega_i = area_i * thickness``
    [m^3] and ``S_b`` from :func:`bond_virial` (the ``1/2`` of eq. 10 with the full chord is the same
    as taking the attachment point at mid-bond).  Summed over all particles, ``sum_i Omega_i sigma_i``
    is the virial of the whole bonded network, so a space-filling tessellation gives the macroscopic
    stress as the volume-weighted mean.

    Args:
      scene: ``area [N]`` m^2, ``bond_i``, ``bond_j [B]``.
      bond_loads: dict from :func:`seaice_jax.bonds.beam_loads` (``force_i [B, 2]``, ``chord [B, 2]``).
      bond_intact: ``[B]`` bool; broken and padding bonds contribute nothing.
      thickness: ice thickness [m] (scalar).

    Returns:
      ``[N, 2, 2]`` symmetric; exactly zero (with a zero gradient) on padding particles (area 0).
    """
    n = scene.area.shape[0]
    s = bond_virial(bond_loads) * bond_intact.astype(bond_loads["chord"].dtype)[:, None, None]
    acc = jax.ops.segment_sum(s, scene.bond_i, n) + jax.ops.segment_sum(s, scene.bond_j, n)
    omega = 2.0 * scene.area * thickness
    return safe.divide(acc, omega[:, None, None])


def principal_stresses(sigma):
    """Principal stresses and the direction of the most tensile one, in closed form.

    ``s_m = (s_xx + s_yy)/2``, ``tau = sqrt(((s_xx - s_yy)/2)^2 + s_xy^2)``, ``sigma_1 = s_m + tau``,
    ``sigma_2 = s_m - tau``, ``n_1 = (cos t, sin t)`` with ``t = 1/2 atan2(2 s_xy, s_xx - s_yy)``.

    Args:
      sigma: ``[..., 2, 2]`` [Pa] (symmetrised here).

    Returns:
      ``(sigma_1 [...], sigma_2 [...], n_1 [..., 2])``: ``sigma_1 >= sigma_2`` (tension positive),
      ``n_1`` the unit eigenvector of ``sigma_1`` with ``n_1x >= 0`` (``t`` in ``(-pi/2, pi/2]``).
      At isotropic stress ``tau = 0``, ``n_1 = (1, 0)`` and both have a finite (zero) gradient
      (``safe.sqrt``, ``safe.arctan2``) instead of the inf/NaN of ``sqrt``/``atan2`` at zero.
    """
    sxx = sigma[..., 0, 0]
    syy = sigma[..., 1, 1]
    sxy = 0.5 * (sigma[..., 0, 1] + sigma[..., 1, 0])
    s_m = 0.5 * (sxx + syy)
    d = 0.5 * (sxx - syy)
    tau = safe.sqrt(d * d + sxy * sxy)
    t = 0.5 * safe.arctan2(sxy, d)
    n_1 = jnp.stack([jnp.cos(t), jnp.sin(t)], axis=-1)
    return s_m + tau, s_m - tau, n_1


# ----------------------------------------------------------------------------- envelope
class Envelope(NamedTuple):
    """Result of :func:`mohr_coulomb_margin` (arrays of the inputs' shape).

      coulomb [Pa]      ``S_1 - q S_2 - sigma_c`` (compression-positive ``S``); ``> 0``: eq. 5 violated
      tension [Pa]      ``s_m - sigma_Nt``; ``>= 0``: tensile cut-off reached (eq. 6)
      compression [Pa]  ``sigma_Nc - s_m``; ``>= 0``: compressive cut-off reached (eq. 7)
      margin [Pa]       the largest of the three (differentiable; for surrogates and plots)
      fails             bool, the particle / bond leaves the envelope
    """

    coulomb: Any
    tension: Any
    compression: Any
    margin: Any
    fails: Any


def cohesion(params, scene):
    """Per-particle cohesion ``c = c_min + cohesion_u (c_max - c_min)`` ``[N]`` [Pa]."""
    return params.c_min + scene.cohesion_u * (params.c_max - params.c_min)


def coulomb_constants(cohesion_, params):
    """``(q, sigma_c)`` of eqs. 8-9: ``q = [sqrt(mu^2 + 1) + mu]^2`` (1) and the uniaxial
    compressive strength ``sigma_c = 2 c / (sqrt(mu^2 + 1) - mu)`` [Pa] (a magnitude)."""
    s = jnp.sqrt(params.mu**2 + 1.0)
    return (s + params.mu) ** 2, 2.0 * cohesion_ / (s - params.mu)


def mohr_coulomb_margin(sigma_1, sigma_2, cohesion_, params) -> Envelope:
    """The Mohr-Coulomb test of eqs. 5-9 with the mean-stress cut-offs of eqs. 6-7.

    THE sign convention of the failure test lives here and nowhere else.

    Args:
      sigma_1, sigma_2: principal stresses [Pa], **tension positive**, ``sigma_1 >= sigma_2``
        (``sigma_1`` the most tensile).
      cohesion_: cohesion ``c`` [Pa] (broadcasts against the stresses).
      params: ``mu``, ``sigma_Nt`` (> 0, tension positive), ``sigma_Nc`` (< 0, tension positive).

    The Coulomb line of eq. 5 is written for **compression-positive** principal stresses
    ``S_1 >= S_2`` (``S_1`` the most compressive): here ``S_1 = -sigma_2`` and ``S_2 = -sigma_1``, and
    the state is inside while ``S_1 <= q S_2 + sigma_c`` with ``q = [sqrt(mu^2 + 1) + mu]^2`` (eq. 8)
    and ``sigma_c = 2 c / (sqrt(mu^2 + 1) - mu)`` (eq. 9).  So uniaxial compression
    (``sigma_1 = 0``, ``sigma_2 = -X``) fails at ``X = sigma_c`` and uniaxial tension
    (``sigma_1 = T``, ``sigma_2 = 0``) at ``T = sigma_c / q``; the two Coulomb lines meet at the
    equi-biaxial tension ``c / mu``.  The cut-offs act on the tension-positive mean stress
    ``s_m = (sigma_1 + sigma_2) / 2``: failure if ``s_m >= sigma_Nt`` (eq. 6) or ``s_m <= sigma_Nc``
    (eq. 7).  On the Coulomb line itself the state is inside (eq. 5 is ``<=``); on a cut-off it fails
    (eqs. 6-7 are ``>=`` / ``<=``).

    With Table 1 (``mu = 0.7``, ``c`` in 40-56 kPa, ``sigma_Nt = 80 kPa``) the Coulomb apex ``c / mu``
    (57-80 kPa) is at or below the tensile cut-off, so that cut-off never decides; the compressive
    cut-off (-192 kPa) bounds biaxial compression, which the Coulomb line never does.

    Returns:
      :class:`Envelope`.
    """
    q, sigma_c = coulomb_constants(cohesion_, params)  # eqs. 8, 9
    S1 = -sigma_2  # most compressive, compression positive
    S2 = -sigma_1
    coulomb = S1 - q * S2 - sigma_c
    s_m = 0.5 * (sigma_1 + sigma_2)
    tension = s_m - params.sigma_Nt
    compression = params.sigma_Nc - s_m
    margin = jnp.maximum(coulomb, jnp.maximum(tension, compression))
    fails = (coulomb > 0) | (tension >= 0) | (compression >= 0)
    return Envelope(coulomb, tension, compression, margin, fails)


# ----------------------------------------------------------------------------- bond breaking
def _segment_sum2(bi_vals, bj_vals, scene, n):
    return jax.ops.segment_sum(bi_vals, scene.bond_i, n) + jax.ops.segment_sum(bj_vals, scene.bond_j, n)


def _nonlocal_broken(scene, bond_loads, intact, particle_fails, n_1):
    """Bonds broken by the particles that fail (``[B]`` bool), all inputs gradient-free.

    Side rule (the paper does not say which side; ``docs/model.md`` 2.3).  For a failing
    particle p, each intact bond b of p lies on the side ``+`` or ``-`` of the plane through p's
    centroid perpendicular to ``n_1(p)``, by the sign of ``(x_neighbour - x_p) . n_1(p)`` with the
    current chord (a bond exactly in the plane is on neither side and survives).  The side whose
    bonds carry the larger total *tensile* axial force ``T_s = sum max(N_b, 0)`` is broken; if the
    two are equal (in practice: no bond of p is in tension, a compressive/shear failure) the side
    with the larger total bond-force magnitude is broken; an exact tie of both goes to ``+``
    (``n_1x >= 0``, see :func:`principal_stresses`).

    Why: the crack opens where the particle is being pulled hardest, so this side releases the most
    stored tensile load (which is what a tensile crack does); the rule compares the two sides, so
    it does not depend on the arbitrary sign of the eigenvector ``n_1``; it uses only this step's
    loads, so it is deterministic and identical on every device and under ``vmap``; and the two
    choices it could make give the same crack line through the particle -- only which neighbours
    stay attached differs.  A fixed rule such as "always the ``+n_1`` side" would give every crack
    a directional bias; a "cone" rule (both sides, bonds within 45 degrees of ``n_1``) would cut
    the particle out of the ice on both sides, which is not the paper's "one side of this plane".
    """
    n = scene.area.shape[0]
    bi, bj = scene.bond_i, scene.bond_j
    dtype = bond_loads["chord"].dtype
    chord = bond_loads["chord"]
    proj_i = jnp.sum(chord * n_1[bi], axis=-1)  # neighbour j seen from i
    proj_j = -jnp.sum(chord * n_1[bj], axis=-1)  # neighbour i seen from j
    w = intact.astype(dtype)
    tens = jnp.maximum(bond_loads["axial"], 0.0) * w
    mag = safe.norm(bond_loads["force_i"]) * w
    pos_i, neg_i = proj_i > 0, proj_i < 0
    pos_j, neg_j = proj_j > 0, proj_j < 0
    f = lambda x: x.astype(dtype)  # noqa: E731
    t_pos = _segment_sum2(tens * f(pos_i), tens * f(pos_j), scene, n)
    t_neg = _segment_sum2(tens * f(neg_i), tens * f(neg_j), scene, n)
    m_pos = _segment_sum2(mag * f(pos_i), mag * f(pos_j), scene, n)
    m_neg = _segment_sum2(mag * f(neg_i), mag * f(neg_j), scene, n)
    plus = (t_pos > t_neg) | ((t_pos == t_neg) & (m_pos >= m_neg))
    break_i = particle_fails[bi] & jnp.where(plus[bi], pos_i, neg_i)
    break_j = particle_fails[bj] & jnp.where(plus[bj], pos_j, neg_j)
    return intact & (break_i | break_j)


def bond_tributary_volume(scene, thickness):
    """``Omega_b = Omega_i / n_i + Omega_j / n_j`` ``[B]`` [m^3], ``n`` the particle's number of real
    bonds in the scene: every particle's volume shared equally among its bonds (so the ``Omega_b``
    sum to the ice volume).  Zero on padding bonds."""
    n = scene.area.shape[0]
    real = scene.bond_active.astype(scene.area.dtype)
    count = _segment_sum2(real, real, scene, n)
    share = safe.divide(scene.area * thickness, count)
    return (share[scene.bond_i] + share[scene.bond_j]) * real


def bond_stress(scene, bond_loads, beam_radius, thickness, fibre_factor=4.0):
    """Local stress of every bond at its two extreme fibres, ``[B, 2, 2, 2]`` [Pa] (fibre, 2 x 2).

    The per-bond test of the ``"local"`` failure mode.  The beam's own section stress at the
    extreme fibres ``y = +-r_b`` is ``N / A_b +- r_b M / I_b`` (axial plus bending, ``M`` the larger
    of the two end moments in magnitude) with shear ``V / A_b``.  It is rescaled by ``A_b L / Omega_b``
    (``L`` the current bond length, ``Omega_b`` the bond's tributary volume,
    :func:`bond_tributary_volume`) so that a bond in pure tension or compression reads exactly its
    own term of eq. 10 divided by its share of the volume:

        sigma_nn = (L / Omega_b) (N +- f |M|_max / r_b),   sigma_nt = -V L / (2 Omega_b),   sigma_tt = 0

    in the bond frame (``n`` along the chord, ``t`` across), where the shear term is the virial's.
    For a particle whose neighbours have its own size and bond count, the mean of
    ``(L / Omega_b) [N n n - V/2 (n t + t n)]`` over its bonds (broken ones counting zero) *is* the
    non-local stress of eq. 10: without bending the local test differs from the non-local one only
    by testing each term of the sum instead of their mean, and the strength scale is the same
    (unlike ``N / A_b``, which depends on the particle size through ``A_b``).  The bending term is
    small under a smooth strain field but dominates for a bond left as a hinge across an opening
    crack (the Table 1 beam is very slender: ``k_s / k_n`` is of order 1e-4), which would otherwise
    never fail.

    Args:
      scene: bond topology, ``area``, ``bond_active``.
      bond_loads: dict of :func:`seaice_jax.bonds.beam_loads`.
      beam_radius: ``[B]`` beam radius ``r_b`` [m] (``BeamCoefficients.radius``).
      thickness: [m].
      fibre_factor: ``f = A_b r_b^2 / I_b``: 4 for the circular section, 3 for the rectangular one
        (``N / A_b + M r_b / I_b = (N + f M / r_b) / A_b``).
    """
    chord = bond_loads["chord"]
    n_hat, L = safe.unit(chord)
    t_hat = jnp.stack([-n_hat[:, 1], n_hat[:, 0]], axis=-1)
    scale = safe.divide(L, bond_tributary_volume(scene, thickness))
    m_max = jnp.maximum(jnp.abs(bond_loads["moment_i"]), jnp.abs(bond_loads["moment_j"]))
    bend = fibre_factor * safe.divide(m_max, beam_radius)
    s_nt = -0.5 * scale * bond_loads["shear"]
    nn = n_hat[:, :, None] * n_hat[:, None, :]
    nt = n_hat[:, :, None] * t_hat[:, None, :]
    nt = nt + jnp.swapaxes(nt, -1, -2)
    out = []
    for sgn in (1.0, -1.0):
        s_nn = scale * (bond_loads["axial"] + sgn * bend)
        out.append(s_nn[:, None, None] * nn + s_nt[:, None, None] * nt)
    return jnp.stack(out, axis=1)


def update_bonds(config, ctx, bond_loads, bond_intact):
    """The fracture term of a step.

    Args:
      config: :class:`~seaice_jax.config.Config` (``fracture_mode``: ``"nonlocal"`` | ``"local"``).
      ctx: :class:`~seaice_jax.step.Context` (``params``, ``scene``).
      bond_loads: dict of :func:`seaice_jax.bonds.beam_loads` at this configuration.
      bond_intact: ``[B]`` bool before this step.

    Returns:
      ``(new_intact [B] bool, diag)`` with ``new_intact = bond_intact & ~broken`` (permanent; masks
      only) and ``diag``:
        ``sigma_1``, ``sigma_2 [N]`` Pa: principal non-local stresses (tension +) from the bonds
        intact before this step (differentiable);
        ``failure_margin [N]`` Pa: :attr:`Envelope.margin` of the non-local stress (differentiable);
        ``particle_failed [N]`` bool: particles that left the envelope (non-local mode) or lost a
        bond (local mode) this step;
        ``bond_broken [B]`` bool: bonds broken this step.

    Non-local mode: a particle fails if it is active (free or fixed), has at least one intact bond
    and its stress is outside the envelope (:func:`mohr_coulomb_margin`, with its own cohesion);
    it then breaks its bonds on one side of the plane through its centroid perpendicular to ``n_1``
    (the rule is in :func:`_nonlocal_broken`).  All particles are tested on the same stresses,
    then all breaks are applied at once.

    Local mode: every intact bond is tested on its own local stress at both extreme fibres
    (:func:`bond_stress`) against the same envelope, with the cohesion of the weaker of its two
    particles, and breaks alone.
    """
    p, scene = ctx.params, ctx.scene
    n = scene.area.shape[0]
    intact = bond_intact & scene.bond_active
    sigma = nonlocal_stress(scene, bond_loads, intact, p.thickness)
    s1, s2, n_1 = principal_stresses(sigma)
    c = cohesion(p, scene)
    env = mohr_coulomb_margin(s1, s2, c, p)

    # decisions: gradient-free copies (the mask never carries a gradient)
    loads_ng = jax.tree_util.tree_map(_sg, bond_loads)
    p_ng = jax.tree_util.tree_map(_sg, p)
    if config.fracture_mode == "local":
        sb = bond_stress(scene, loads_ng, _sg(ctx.beam.radius), p_ng.thickness,
                         4.0 if config.beam_section == "circular" else 3.0)  # [B, fibre, 2, 2]
        b1, b2, _ = principal_stresses(sb)
        c_ng = _sg(c)
        c_b = jnp.minimum(c_ng[scene.bond_i], c_ng[scene.bond_j])
        ok = scene.active[scene.bond_i] & scene.active[scene.bond_j]
        fails = jnp.any(mohr_coulomb_margin(b1, b2, c_b[:, None], p_ng).fails, axis=1)
        broken = intact & ok & fails
        hit = broken.astype(jnp.int32)
        failed = _segment_sum2(hit, hit, scene, n) > 0
    else:
        env_ng = mohr_coulomb_margin(_sg(s1), _sg(s2), _sg(c), p_ng)
        w = intact.astype(jnp.int32)
        has_bonds = _segment_sum2(w, w, scene, n) > 0
        failed = env_ng.fails & scene.active & has_bonds
        # the side rule costs eight scatter-adds over the bonds; most steps no particle fails, so it
        # runs only when one does (under vmap both branches run, which is what a select costs anyway)
        broken = jax.lax.cond(
            jnp.any(failed),
            lambda: _nonlocal_broken(scene, loads_ng, intact, failed, _sg(n_1)),
            lambda: jnp.zeros_like(intact))
    new_intact = bond_intact & ~broken
    diag = {
        "sigma_1": s1,
        "sigma_2": s2,
        "failure_margin": env.margin,
        "particle_failed": failed,
        "bond_broken": broken,
    }
    return new_intact, diag
