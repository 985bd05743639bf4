"""Calibration files: the configuration read (``calibration/*.toml``), the fitted run configuration
and the JSON report written.

:func:`load_config` parses a calibration TOML file into a :class:`CalibrationConfig`;
:func:`fitted_toml` writes a fit as a run configuration that ``seaice-jax run`` accepts;
:func:`_jsonable` turns the report's numpy values into JSON ones.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import numpy as np

from ..config import BEAM_SECTIONS
from ..errors import ConfigError, read_toml
from ..params import Params
from .coords import FIT_VARIABLES
from .records import FitOptions, FitResult
from .specimen import Specimen
from .targets import _PRED_KEY, Targets


_CONFIG_TABLES = {"specimen", "targets", "tolerance", "sources", "fit", "params", "physics", "verify", "output"}
_PHYSICS_KEYS = {"beam_section"}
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
    physics: dict = dataclasses.field(default_factory=dict)

    @property
    def beam_section(self) -> str:
        """``Config.beam_section`` of the specimen's beams (``[physics] beam_section``)."""
        return self.physics.get("beam_section", "circular")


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
    phys = dict(data.get("physics", {}))
    _check(phys, _PHYSICS_KEYS, f"{name}:physics")
    if "beam_section" in phys and phys["beam_section"] not in BEAM_SECTIONS:
        raise ConfigError(f"{name}:physics.beam_section = {phys['beam_section']!r}: expected one of {BEAM_SECTIONS}")
    ver = dict(data.get("verify", {}))
    _check(ver, _VERIFY_KEYS, f"{name}:verify")
    out = dict(data.get("output", {}))
    _check(out, _OUTPUT_KEYS, f"{name}:output")
    # output names are relative to the current directory, not to the config's folder: running a
    # configuration shipped in the repository never rewrites the committed results beside it
    out = {k: str(Path(v).resolve()) for k, v in out.items()}
    return CalibrationConfig(specimen=spec, targets=targets, fit=fit_opts, start=start, verify=ver, output=out,
                             source=str(path), physics=phys)


def fitted_toml(result: FitResult, specimen: Specimen, *, command: str = "", verification: dict | None = None,
                beam_section: str = "circular") -> str:
    """The fitted parameters as a run configuration that ``seaice-jax run`` accepts.

    A ``[params]`` table (every field), preceded by a comment block with the calibration record,
    and a ``[scene]`` -- the built-in sheet with cells of the specimen's mean area, because the
    beam parameters are tied to the particle size (``k_n = E_b pi (r R)^2 / L0`` grows with ``R``,
    so the same ``E_b`` and ``beam_radius_ratio`` on other cells give another modulus), and a
    ``[physics]`` table with the ``beam_section`` fitted (the rectangular section's modulus does not
    depend on the cell size; the strengths' weakest-link dependence remains).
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
              "[physics]", f'beam_section = "{beam_section}"', "",
              "[wind]", 'kind = "ramp"', "velocity = [22.0, 0.0]", "ramp_hours = 24.0", "",
              "[run]", "hours = 6.0", 'dt = "auto"', "output_interval_s = 1800.0", 'precision = "float64"', ""]
    return "\n".join(lines)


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
