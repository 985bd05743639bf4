"""Calibration: uniaxial specimens, differentiable macroscopic response, optax fitting (issue 6).

West et al. (2022) section 3.2 calibrate the local failure parameters on a 154 km x 308 km block of
about 4,000 bonded particles loaded in uniaxial tension and compression.  This package does
the same with gradients.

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
* :func:`load_config` / :func:`fitted_toml` -- the calibration TOML files in, the fitted run
  configuration out.  The command line ``seaice-jax calibrate CONFIG.toml [--out fitted.toml]``
  is :mod:`seaice_jax.cli.calibrate`; the stress-strain figure is
  :func:`seaice_jax.plots.stress_strain_figure`.

Modules (each imports only the ones above it):

  ``errors``      :class:`CalibrationError`, the float64 requirement
  ``specimen``    :class:`Specimen`, :func:`build_specimen`, :func:`specimen_config`
  ``roots``       :func:`bracketed_root`, :func:`branch_failure_strains`, :func:`soft_min_log`
  ``coords``      :func:`to_params`, :func:`from_params`, :func:`coordinate_matrix`, :data:`BOUNDS`
  ``problem``     :class:`Problem`, :func:`make_problem`, :func:`failure_strains`, :func:`predict`
  ``targets``     :class:`Targets` and the residuals
  ``records``     :class:`FitOptions`, :class:`FitResult`
  ``calibrator``  :class:`Calibrator` (jitted loss, gradient, Jacobian)
  ``diagnose``    reachability, deciding branches, identifiability, messages
  ``fit``         :func:`make_optimizer`, :func:`relative_dead_zone`, :func:`fit`
  ``estimates``   :func:`voigt_estimate`, :func:`modulus_study`
  ``verify``      :func:`verify`
  ``configfile``  :class:`CalibrationConfig`, :func:`load_config`, :func:`fitted_toml`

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

from ..plots import stress_strain_figure
from .calibrator import Calibrator
from .configfile import CalibrationConfig, _jsonable, fitted_toml, load_config
from .coords import BOUNDS, FIT_VARIABLES, coordinate_matrix, from_params, to_params
from .errors import F64, CalibrationError
from .estimates import modulus_study, voigt_estimate
from .fit import fit, make_optimizer, relative_dead_zone
from .problem import Problem, failure_strains, make_problem, predict
from .records import FitOptions, FitResult
from .roots import BRANCHES, bracketed_root, branch_failure_strains, soft_min_log
from .specimen import Specimen, build_specimen, specimen_config
from .targets import DEFAULT_TOLERANCE, TARGET_KEYS, Targets
from .verify import verify

__all__ = [
    "BOUNDS", "BRANCHES", "DEFAULT_TOLERANCE", "F64", "FIT_VARIABLES", "TARGET_KEYS",
    "CalibrationConfig", "CalibrationError", "Calibrator", "FitOptions", "FitResult", "Problem", "Specimen",
    "Targets", "bracketed_root", "branch_failure_strains", "build_specimen", "coordinate_matrix",
    "failure_strains", "fit", "fitted_toml", "from_params", "load_config", "make_optimizer", "make_problem",
    "modulus_study", "predict", "relative_dead_zone", "soft_min_log", "specimen_config", "stress_strain_figure",
    "to_params", "verify", "voigt_estimate",
    "_jsonable",  # private, but the calibration/*.py scripts write their JSON with it
]
