"""First failure along a loading ray: bracketed, implicitly differentiated roots.

The stress of every particle is linear in the imposed strain ``lam``, so the strain at which it
reaches the envelope is a 1-D root along the loading ray of the three components of
``fracture.mohr_coulomb_margin`` (Coulomb line, tensile cut-off, compressive cut-off: the
:data:`BRANCHES`).  The roots are found by a fixed number of bisections in ``log lam`` (no
``while_loop``, no traced bound) and differentiated implicitly (``jax.custom_jvp``:
``d lam = -(dm/dtheta) / (dm/dlam)``).  :func:`soft_min_log` is the smooth minimum over the
branches used by the fit's loss while its temperature anneals.
"""

from __future__ import annotations

import functools
import math
from typing import Callable

import jax
import jax.numpy as jnp

from .. import fracture
from .errors import F64

BRANCHES = ("coulomb", "tension_cutoff", "compression_cutoff")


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
