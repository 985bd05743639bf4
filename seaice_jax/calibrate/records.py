"""The fit's records: its settings (:class:`FitOptions`) and its outcome (:class:`FitResult`)."""

from __future__ import annotations

import dataclasses

from ..params import Params
from .targets import _PRED_KEY, Targets


@dataclasses.dataclass(frozen=True)
class FitOptions:
    """Settings of :func:`fit`.

      parameters: fitted variables (:data:`FIT_VARIABLES`).
      max_iterations: hard cap; optimizer: "rprop" (default) or "adam" (:func:`make_optimizer`);
      learning_rate: the initial step (in log units, so 0.1 is about 10 % per step); lr_decay,
        lr_min, adam_b1, adam_b2: Adam's decaying step and moments;
      dead_zone: gradient components below this fraction of the largest are zeroed;
      clip_norm: ``optax.clip_by_global_norm`` of the log-space gradient;
      branch_temperature: initial temperature of the branch soft-min in the loss (log units),
        annealed linearly to 0 over ``anneal_iterations`` (0: exact minimum from the start);
      patience: iterations without a 1 % improvement of the loss (after the anneal) before the
        fit is declared stuck;
      weights: per-target weights of the squared log residuals.
    """

    parameters: tuple = ("E_b", "beam_radius_ratio", "cohesion_scale", "sigma_Nt", "sigma_Nc")
    max_iterations: int = 300
    learning_rate: float = 0.1
    lr_decay: float = 0.98
    lr_min: float = 2e-3
    clip_norm: float = 1.0
    branch_temperature: float = 0.1
    anneal_iterations: int = 60
    patience: int = 60
    optimizer: str = "rprop"
    dead_zone: float = 1e-6
    adam_b1: float = 0.9
    adam_b2: float = 0.999
    weights: dict = dataclasses.field(default_factory=dict)


@dataclasses.dataclass
class FitResult:
    """Outcome of :func:`fit`.

      params: the fitted :class:`Params`; predictions: exact predicted properties [SI];
      targets; converged (bool); iterations; wall_s; history: one dict per iteration;
      branches: for each strength the deciding branch and particle;
      identifiability: sensitivities ``d log(prediction) / d log(parameter)``, the inactive
        parameters with the bound that keeps them inactive, and the null directions;
      message: a one-paragraph summary.
    """

    params: Params
    predictions: dict
    targets: Targets
    converged: bool
    iterations: int
    wall_s: float
    history: list
    branches: dict
    identifiability: dict
    message: str
    start: Params | None = None
    names: tuple = ()

    def relative_errors(self) -> dict:
        return {k: self.predictions[_PRED_KEY[k]] / v - 1.0 for k, v in self.targets.items()}

    def to_json(self) -> dict:
        return {
            "converged": self.converged, "iterations": self.iterations, "wall_s": self.wall_s,
            "parameters": list(self.names),
            "start": None if self.start is None else {k: self.start.to_dict()[k] for k in _PARAM_FIELDS},
            "fitted": {k: self.params.to_dict()[k] for k in _PARAM_FIELDS},
            "targets": dict(self.targets.items()), "predictions": self.predictions,
            "relative_errors": self.relative_errors(), "branches": self.branches,
            "identifiability": self.identifiability, "message": self.message,
        }


_PARAM_FIELDS = ("E_b", "beam_radius_ratio", "mu", "sigma_Nt", "sigma_Nc", "c_min", "c_max", "thickness")
