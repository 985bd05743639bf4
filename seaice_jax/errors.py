"""Exceptions raised by seaice_jax.  Every message names the field and the value at fault."""

from __future__ import annotations


class SeaIceError(Exception):
    """Base class of every seaice_jax error."""


class ConfigError(SeaIceError, ValueError):
    """A malformed or non-physical input: unknown key, bad value, missing file."""


class SceneError(SeaIceError, ValueError):
    """Invalid scene geometry (non-convex polygon, bad bond, empty ice mask, ...)."""


class TimestepError(SeaIceError, ValueError):
    """A requested timestep above the stable-timestep estimate (pass ``force=True`` to run anyway)."""

    def __init__(self, message: str, dt: float, dt_estimate: float):
        super().__init__(message)
        self.dt = dt
        self.dt_estimate = dt_estimate


class CapacityError(SeaIceError, RuntimeError):
    """A fixed-capacity buffer overflowed and could not be grown."""


class DivergenceError(SeaIceError, RuntimeError):
    """The run produced a non-finite or runaway state.

    Attributes:
      step: first step (global index) at which the state was bad.
      time: simulated time of that step [s].
      particle: index of the particle that first went bad.
      trajectory: the frames written before the divergence (``seaice_jax.Trajectory``; of the
        diverged member for an ensemble).
      member: the ensemble member that diverged first (None for a single run).
    """

    def __init__(self, message: str, *, step: int, time: float, particle: int, trajectory=None, member=None):
        super().__init__(message)
        self.step = step
        self.time = time
        self.particle = particle
        self.trajectory = trajectory
        self.member = member


class RunInterrupted(SeaIceError, KeyboardInterrupt):
    """Ctrl-C or SIGTERM stopped a run after finishing, writing and checkpointing the chunk in
    flight.  The message says where the frames are and how to continue.

    Attributes:
      outcome: the driver's record of the run so far (``driver.Outcome``); ``trajectory`` (single
        run) or ``trajectories`` (ensemble) with the frames so far.
    """

    def __init__(self, message: str, *, outcome=None):
        super().__init__(message)
        self.outcome = outcome
        self.trajectory = None
        self.trajectories = None


def read_toml(path, what: str = "configuration file") -> dict:
    """Parse a TOML file; a missing file or malformed TOML raises :class:`ConfigError` naming it."""
    import tomllib
    from pathlib import Path

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{what} {str(path)!r} does not exist")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: malformed TOML: {e}") from None
