"""One explicit step, assembled from ``Config`` by a factory.

Order of a step (``docs/model.md`` 10.2 and 6.2), each term only if ``Config`` switches it on -- a term
that is off is never traced:

1. kinematics: the integrator's drift (velocity Verlet: half kick, then drift);
2. beam bond loads of the intact bonds (``bonds.py``);
3. (contact, issue 4);
4. drag: wind (eq. 11), ocean (eq. 12), spin (eq. 13); prescribed external loads;
5. (fracture, issue 3: the bonds that fail at this configuration are switched off before the
   bond loads are summed onto the particles);
6. the integrator's kick.  Fixed (boundary) particles never move, or move at the prescribed
   ``Forcing.boundary_velocity``; padding particles never move.

The per-particle mass properties and per-bond beam constants depend on ``Params`` only, so they
are computed once per compiled chunk (:func:`make_context`) and closed over by the step.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp

from . import bonds, contact, fracture, forcing as forcing_mod, safe
from .config import Config


@dataclasses.dataclass(frozen=True)
class Context:
    """Loop-invariant data of a chunk: the inputs plus derived particle and bond constants.

      mass [N] kg, inertia [N] kg m^2, inv_mass [N], inv_inertia [N] (zero on fixed/padding)
      free [N] bool: particles that the integrator moves
      beam: :class:`~seaice_jax.bonds.BeamCoefficients` or None (no bonds traced)
    """

    params: Any
    scene: Any
    forcing: Any
    mass: Any
    inertia: Any
    inv_mass: Any
    inv_inertia: Any
    free: Any
    beam: Any


jax.tree_util.register_dataclass(
    Context,
    data_fields=["params", "scene", "forcing", "mass", "inertia", "inv_mass", "inv_inertia", "free", "beam"],
    meta_fields=[],
)


def make_context(config: Config, params, scene, forcing) -> Context:
    """Mass properties ``m = rho_i h A``, ``I = rho_i h J`` and beam constants from ``params``."""
    free = scene.active & ~scene.fixed
    mass = params.rho_i * params.thickness * scene.area
    inertia = params.rho_i * params.thickness * scene.second_moment
    zero = jnp.zeros_like(mass)
    inv_mass = jnp.where(free, safe.reciprocal(mass), zero)
    inv_inertia = jnp.where(free, safe.reciprocal(inertia), zero)
    beam = None
    if config.bonds:
        with jax.named_scope("bond_forces"):
            beam = bonds.beam_coefficients(params, scene, inv_mass, inv_inertia, config.beam_section)
    return Context(params, scene, forcing, mass, inertia, inv_mass, inv_inertia, free, beam)


def init_extra(config: Config, scene, dtype) -> dict:
    """History carried in ``State.extra`` by the traced optional terms, at the start of a run.

    Keys: ``"fracture"`` -> ``{"sigma_1", "sigma_2"}`` [N] Pa (the last non-local stress),
    ``"contact"`` -> the contact term's per-pair history (see ``contact.py``).
    """
    extra = {}
    n = scene.area.shape[0]
    if config.fracture:
        extra["fracture"] = {"sigma_1": jnp.zeros((n,), dtype), "sigma_2": jnp.zeros((n,), dtype)}
    if config.contact:
        extra["contact"] = contact.init_history(config, scene, dtype)
    return extra


def loads(config: Config, ctx: Context, u, theta, vel, omega, bond_intact, time, extra, dt):
    """Total force ``[N, 2]`` [N] and moment ``[N]`` [N m] at a configuration.

    Args:
      u, theta, vel, omega: configuration and velocities (``[N, 2]``, ``[N]``).
      bond_intact: ``[B]`` bool mask before this evaluation.
      time: [s]; extra: the ``State.extra`` dict; dt: timestep [s] (history-dependent terms).

    Returns:
      ``(force, moment, bond_intact, extra, diagnostics)``: the mask after this step's fracture
      (unchanged when fracture is off), the updated history, and a dict of per-particle /
      per-bond arrays of the traced terms.
    """
    p, scene, frc = ctx.params, ctx.scene, ctx.forcing
    n = scene.area.shape[0]
    force = jnp.zeros_like(u)
    moment = jnp.zeros_like(theta)
    diag = {}
    extra = dict(extra)
    bond_loads = None
    if config.bonds:
        with jax.named_scope("bond_forces"):
            bond_loads = bonds.beam_loads(ctx.beam, scene, u, theta, vel, omega)
            diag["bond_axial"] = bond_loads["axial"]
    if config.contact:
        with jax.named_scope("contact"):
            fc, mc, extra["contact"] = contact.contact_loads(
                config, ctx, u, theta, vel, omega, bond_intact, extra["contact"], dt)
            force = force + fc
            moment = moment + mc
    xy = None
    if config.wind:
        with jax.named_scope("wind_drag"):
            xy = scene.x_ref + u
            u_a = forcing_mod.velocity_at(frc.wind, time, xy)
            force = force + forcing_mod.wind_drag(p, scene.area, u_a)
    if config.ocean_drag:
        with jax.named_scope("ocean_drag"):
            xy = scene.x_ref + u if xy is None else xy
            u_o = forcing_mod.velocity_at(frc.ocean, time, xy)
            force = force + forcing_mod.ocean_drag(p, scene.area, u_o, vel)
    if config.spin_drag:
        with jax.named_scope("spin_drag"):
            moment = moment + forcing_mod.spin_drag(p, scene.third_moment, omega)
    if config.relaxation_damping > 0:
        with jax.named_scope("relaxation"):
            force = force - config.relaxation_damping * ctx.mass[:, None] * vel
            moment = moment - config.relaxation_damping * ctx.inertia * omega
    if config.external_loads:
        if frc.body_force is not None:
            force = force + frc.body_force
        if frc.body_moment is not None:
            moment = moment + frc.body_moment
    if config.bonds:
        if config.fracture:
            with jax.named_scope("fracture"):
                bond_intact, fdiag = fracture.update_bonds(config, ctx, bond_loads, bond_intact)
                extra["fracture"] = {"sigma_1": fdiag["sigma_1"], "sigma_2": fdiag["sigma_2"]}
                diag.update(fdiag)
        with jax.named_scope("bond_forces"):
            fb, mb = bonds.scatter_loads(bond_loads, scene, bond_intact, n)
            force = force + fb
            moment = moment + mb
    return force, moment, bond_intact, extra, diag


def make_step(config: Config):
    """Build ``step(state, ctx, dt) -> state`` for this configuration.

    The returned function has an attribute ``n_traces`` (a one-element list) incremented each
    time JAX traces it -- tests use it to assert that a run traces its step once.
    """
    n_traces = [0]

    def kick_drift_free(ctx: Context, state, dt):
        half = 0.5 * dt
        vel_h = state.vel + half * state.force * ctx.inv_mass[:, None]
        om_h = state.omega + half * state.torque * ctx.inv_inertia
        return vel_h, om_h

    def boundary(ctx: Context, vel, omega):
        """Velocities with fixed / padding particles held (or driven)."""
        free = ctx.free
        if config.boundary_motion:
            v_fixed = jnp.where((ctx.scene.fixed & ctx.scene.active)[:, None], ctx.forcing.boundary_velocity, 0.0)
        else:
            v_fixed = jnp.zeros_like(vel)
        vel = jnp.where(free[:, None], vel, v_fixed)
        omega = jnp.where(free, omega, 0.0)
        return vel, omega

    def check(ctx: Context, state, u, vel):
        """Record the first step and particle at which the state became non-finite or runaway."""
        speed2 = jnp.sum(vel * vel, axis=-1)
        ok = (speed2 <= config.max_speed**2) & jnp.all(jnp.isfinite(u), axis=-1)
        bad = ~ok & ctx.scene.active
        newly = (state.bad_step < 0) & jnp.any(bad)
        bad_step = jnp.where(newly, state.step + 1, state.bad_step)
        bad_particle = jnp.where(newly, jnp.argmax(bad).astype(jnp.int32), state.bad_particle)
        return bad_step, bad_particle

    def step(state, ctx: Context, dt):
        n_traces[0] += 1
        dt = jnp.asarray(dt, state.time.dtype)
        t_new = state.time0 + (state.step + 1).astype(dt.dtype) * dt
        if config.integrator == "verlet":
            # velocity Verlet (kick-drift-kick); the force of the current configuration is stored
            vel_h, om_h = kick_drift_free(ctx, state, dt)
            vel_h, om_h = boundary(ctx, vel_h, om_h)
            u = state.u + dt * vel_h
            theta = state.theta + dt * om_h
            f, m, intact, extra, _ = loads(config, ctx, u, theta, vel_h, om_h, state.bond_intact, t_new,
                                           state.extra, dt)
            vel = vel_h + 0.5 * dt * f * ctx.inv_mass[:, None]
            omega = om_h + 0.5 * dt * m * ctx.inv_inertia
            vel, omega = boundary(ctx, vel, omega)
        else:
            # symplectic (semi-implicit) Euler: v += dt a(x, v); x += dt v
            f, m, intact, extra, _ = loads(config, ctx, state.u, state.theta, state.vel, state.omega,
                                           state.bond_intact, state.time, state.extra, dt)
            vel = state.vel + dt * f * ctx.inv_mass[:, None]
            omega = state.omega + dt * m * ctx.inv_inertia
            vel, omega = boundary(ctx, vel, omega)
            u = state.u + dt * vel
            theta = state.theta + dt * omega
        bad_step, bad_particle = check(ctx, state, u, vel)
        return state.replace(
            u=u, theta=theta, vel=vel, omega=omega, force=f, torque=m, bond_intact=intact,
            time=t_new, step=state.step + 1, bad_step=bad_step, bad_particle=bad_particle, extra=extra,
        )

    step.n_traces = n_traces
    return step


def prepare(config: Config, state, scene):
    """The state with the ``extra`` history that this configuration's terms carry (added if
    missing, e.g. for a fresh or restarted state)."""
    wanted = init_extra(config, scene, state.u.dtype)
    return state.replace(extra={k: state.extra.get(k, v) for k, v in wanted.items()})


def prime(config: Config, state, ctx: Context, dt):
    """The state with ``force`` / ``torque`` evaluated at its configuration (needed once before
    the first velocity-Verlet step, and after a restart).  Bonds are not broken here and the
    history is not advanced; the contact history takes only this evaluation's overflow flags and
    buffer needs, so that the host can see a buffer too small for the first forces
    (``contact_buffers.overflowed``) and prime again with larger ones."""
    f, m, _, extra, _ = loads(config, ctx, state.u, state.theta, state.vel, state.omega, state.bond_intact,
                              state.time, state.extra, dt)
    out = state.replace(force=f, torque=m)
    if "contact" in extra:
        h, e = state.extra["contact"], extra["contact"]
        h = h.replace(flags=(h.flags | e.flags).astype(h.flags.dtype), n_near=jnp.maximum(h.n_near, e.n_near),
                      n_clip=jnp.maximum(h.n_clip, e.n_clip), n_wide=jnp.maximum(h.n_wide, e.n_wide))
        out = out.replace(extra={**state.extra, "contact": h})
    return out
