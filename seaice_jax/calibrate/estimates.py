"""The effective elastic constants against the beam parameters, and the Voigt estimate.

:func:`voigt_estimate` -- the uniform-strain (Voigt) estimate of ``docs/model.md`` section 7;
:func:`modulus_study` -- the effective modulus against ``E_b`` and ``beam_radius_ratio``,
compared with it.
"""

from __future__ import annotations

import numpy as np

from ..bonds import beam_section as _section
from ..params import Params
from .problem import make_problem
from .specimen import Specimen


def voigt_estimate(specimen: Specimen, params: Params, beam_section: str = "circular") -> dict:
    """Uniform-strain (Voigt) estimates of the 2D modulus and Poisson ratio (``docs/model.md`` 7).

    ``formula``: the section's closed form ``E = (2 Z phi / pi) k_n (k_n + k_t) / (3 k_n + k_t) / h``,
    ``nu = (k_n - k_t) / (3 k_n + k_t)`` with ``Z = 2 B / N``, ``phi = 1`` (a tessellation) and
    the bond-mean ``k_n = E_b A_b / L0``, ``k_t = 12 E_b I_b / L0^3``.  ``network``: the same
    uniform-strain assumption evaluated exactly on this network (every bond's own length, direction
    and stiffness; no assumption ``L0 = 2R``): ``C = (1 / (A h)) sum_b L0^2 [k_n n n n n + k_t (t n)(t n)]``,
    ``E_yy = 1 / S_yyyy``, ``nu_yx = -S_xxyy / S_yyyy`` (plane stress, ``S = C^-1``).
    ``beam_section``: ``Config.beam_section`` (:func:`seaice_jax.bonds.beam_section`).
    """
    sc = specimen.scene.to_numpy()
    ba = sc.bond_active
    i, j = sc.bond_i[ba], sc.bond_j[ba]
    h = float(params.thickness)
    _, a_b, i_b = _section(beam_section, float(params.beam_radius_ratio), 0.5 * (sc.radius[i] + sc.radius[j]), h)
    L0 = sc.bond_L0[ba]
    E_b = float(params.E_b)
    k_n = E_b * a_b / L0
    k_t = 12.0 * E_b * i_b / L0**3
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
                  E_b_values=(1e8, 5e8, 2.5e9), beam_section: str = "circular") -> dict:
    """Effective modulus and Poisson ratio against ``E_b`` and ``beam_radius_ratio``, with the
    Voigt estimates (:func:`voigt_estimate`) and their ratios (``beam_section``: the
    ``Config.beam_section``)."""
    base = base or Params()
    prob = make_problem(specimen, beam_section=beam_section)
    rows = []
    for r in ratios:
        p = base.replace(beam_radius_ratio=float(r))
        resp = prob.response(p)
        v = voigt_estimate(specimen, p, beam_section)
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
    return {"specimen": specimen.info, "beam_section": beam_section, "by_radius_ratio": rows, "by_E_b": lin}
