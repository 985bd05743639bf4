"""The jitted loss, gradient and Jacobian of one specimen, one target set and one parametrisation."""

from __future__ import annotations

from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import ConfigError
from ..params import Params
from .coords import FIT_VARIABLES, coordinate_matrix, to_params
from .errors import F64
from .problem import Problem, predict
from .targets import Targets, _residuals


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
