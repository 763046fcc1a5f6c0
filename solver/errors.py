"""A small exception hierarchy, and the one place where kernel status bits
become exceptions with an actionable message."""
from __future__ import annotations

__all__ = [
    "BiaxdemError",
    "ConfigError",
    "SimulationError",
    "PackingFileError",
    "Cancelled",
    "FitError",
    "ModelError",
    "raise_for_status",
]


class BiaxdemError(Exception):
    """Base of every biaxdem error."""


class ConfigError(BiaxdemError, ValueError):
    """A parameter is out of its allowed range; the message names the field."""

    @classmethod
    def from_validation(cls, exc, model_name: str) -> "ConfigError":
        parts = []
        for err in exc.errors():
            loc = ".".join(str(p) for p in err.get("loc", ())) or model_name
            parts.append(f"{loc}: {err.get('msg')} (got {err.get('input')!r})")
        return cls("; ".join(parts))


class SimulationError(BiaxdemError, RuntimeError):
    """The simulation blew up or cannot go on; the message says what to change."""

    def __init__(self, message: str, step: int | None = None, status: int | None = None):
        super().__init__(message)
        self.step = step
        self.status = status


class PackingFileError(BiaxdemError, ValueError):
    """A packing or checkpoint file is missing, malformed or incompatible."""


class Cancelled(BiaxdemError):
    """The run was cancelled through its cancel hook."""


class FitError(BiaxdemError, ValueError):
    """The curves cannot be fitted; the message says what to change."""


class ModelError(BiaxdemError, ValueError):
    """The model cannot be integrated along the given path (e.g. sigma_v <= 0)."""


def raise_for_status(status: int, step: int, dt: float, detail: str = "") -> None:
    """Turn kernel status bits into a SimulationError (no-op for STATUS_OK).

    The bits are the kernel's own (``solver._core.STATUS_*``), imported here
    rather than at module level so that the parameter models, which raise
    ``ConfigError``, import without the compiled kernel.
    """
    # deferred: the parameter models raise ConfigError and must import without the compiled kernel
    from ._core import STATUS_BOX_TOO_SMALL, STATUS_NONFINITE, STATUS_OK, STATUS_OVERLAP

    if status == STATUS_OK:
        return
    when = f"at step {step} (t = {step * dt:.6g} s)"
    if status & STATUS_NONFINITE:
        msg = (f"non-finite positions or stress {when}: the integration diverged; "
               "reduce numerics.dt (raise numerics.dt_divisor) or the strain rate")
    elif status & STATUS_OVERLAP:
        msg = (f"overlap beyond numerics.max_overlap of the mean pair radius {when}{detail}: "
               "the contacts are too soft for this loading; raise material.k, lower the "
               "strain rate (longer duration) or the pressure, or reduce numerics.dt")
    elif status & STATUS_BOX_TOO_SMALL:
        msg = (f"the box became smaller than two neighbour cutoffs (2 (2 r_max + skin)) {when}: "
               "use more particles or a smaller strain")
    else:
        msg = f"kernel status {status} {when}"
    raise SimulationError(msg, step=step, status=status)
