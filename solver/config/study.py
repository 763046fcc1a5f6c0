"""The parameter study: a base experiment and one or two varied fields.

One job: say which points a study has.  ``StudyAxis`` names a numeric field
of ``ExperimentConfig`` by its dotted path (``p0``, ``n_particles``,
``material.r_max``, ``material.mu`` ...) with a list of values;
``StudyConfig`` is the base experiment with one or two axes, and its
``points()`` the grid of experiments, each validated.  Running a study is
``solver.study``.

Along a pressure-like field (``POWER_LAW_FIELDS``), when the base leaves
``isotropic.strain`` null (the solver's choice), each point's isotropic
strain is eps_v = ``ISO_STRAIN_PER_P_OVER_K`` p0/k, the default 0.01 at the
default p0/k = 1e-2, and its duration scales with it (the base's strain rate
is kept): every point raises its pressure by about the same fraction of p0.
Setting ``isotropic.strain`` in the base fixes it instead.
"""
from __future__ import annotations

import itertools

from pydantic import BaseModel, ConfigDict, Field, model_validator

from ..errors import ConfigError
from .experiment import ExperimentConfig
from .material import numeric_type

__all__ = ["StudyAxis", "StudyConfig"]


def _field_at(path: str):
    """The pydantic field of ``ExperimentConfig`` at dotted ``path``, or a
    ConfigError naming the path."""
    model, info = ExperimentConfig, None
    parts = path.split(".")
    for k, part in enumerate(parts):
        info = model.model_fields.get(part)
        if info is None:
            raise ConfigError(f"vary: {path!r} is not a field of the experiment config (no {part!r} in "
                              f"{model.__name__}: {', '.join(model.model_fields)})")
        if k < len(parts) - 1:
            model = info.annotation
            if not (isinstance(model, type) and issubclass(model, BaseModel)):
                raise ConfigError(f"vary: {'.'.join(parts[:k + 1])!r} has no sub-fields")
    if numeric_type(info.annotation) is None:
        raise ConfigError(f"vary: {path!r} is not a numeric field (it is {info.annotation})")
    return info


#: Fields along which a power law is meaningful (pressure-like: p/k).
POWER_LAW_FIELDS = ("p0", "material.k")
#: Isotropic strain per unit p0/k in pressure studies (module docstring):
#: the default eps_v = 0.01 at the default p0/k = 100/1e4.
ISO_STRAIN_PER_P_OVER_K = 1.0


class StudyAxis(BaseModel):
    """One varied field: its dotted path in ``ExperimentConfig`` and values."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    field: str = Field(..., min_length=1, max_length=100,
                       description="dotted path of a numeric ExperimentConfig field, e.g. p0, n_particles, "
                                   "material.r_max")
    values: list[float] = Field(..., min_length=1, max_length=50, description="values of the field, in order")

    @model_validator(mode="after")
    def _numeric_field(self):
        info = _field_at(self.field)
        if numeric_type(info.annotation) is int and any(float(v) != int(v) for v in self.values):
            raise ValueError(f"vary {self.field}: integer field, got {self.values}")
        if len(set(self.values)) != len(self.values):
            raise ValueError(f"vary {self.field}: values must be distinct, got {self.values}")
        return self


class StudyConfig(BaseModel):
    """A parameter study: a base experiment and one or two varied fields."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    base: ExperimentConfig = Field(default_factory=ExperimentConfig, description="the experiment at every point")
    vary: list[StudyAxis] = Field(..., min_length=1, max_length=2, description="one or two varied fields")

    @model_validator(mode="after")
    def _grid(self):
        if self.base.kind != "identification":
            raise ValueError("a study identifies the model at every point: base.kind must be 'identification'")
        if len({axis.field for axis in self.vary}) != len(self.vary):
            raise ValueError("the varied fields must differ")
        self.points()  # every point must be a valid experiment
        return self

    @property
    def scales_amplitudes(self) -> bool:
        """True when the isotropic strain follows p0/k (module docstring):
        a pressure-like field is varied and ``base.isotropic.strain`` is null."""
        return (any(axis.field in POWER_LAW_FIELDS for axis in self.vary) and self.base.isotropic.strain is None
                and self.base.isotropic.legs is None)

    def points(self) -> list[tuple[dict, ExperimentConfig]]:
        """The grid: (values by field, the point's ExperimentConfig), the
        last varied field fastest; in a pressure study the isotropic strain
        of each point is ``ISO_STRAIN_PER_P_OVER_K`` p0/k (``scales_amplitudes``)."""
        out = []
        scaled = self.scales_amplitudes
        base_leg = self.base.isotropic.resolved_legs()[0]
        for combo in itertools.product(*(axis.values for axis in self.vary)):
            data = self.base.model_dump(mode="json")
            values = {}
            for axis, value in zip(self.vary, combo):
                info = _field_at(axis.field)
                value = int(value) if numeric_type(info.annotation) is int else float(value)
                values[axis.field] = value
                target = data
                *head, last = axis.field.split(".")
                for part in head:
                    target = target[part]
                    if target is None:
                        raise ConfigError(f"vary {axis.field}: {part} is not set in the base config")
                target[last] = value
            if scaled:
                strain = ISO_STRAIN_PER_P_OVER_K * data["p0"] / data["material"]["k"]
                # the base's strain rate is kept: the duration scales with the strain
                data["isotropic"]["strain"] = strain
                data["isotropic"]["duration"] = base_leg.duration * strain / base_leg.d_eps_xx
            try:
                out.append((values, ExperimentConfig.model_validate(data)))
            except ValueError as exc:
                raise ConfigError(f"study point {values}: {exc}") from None
        return out
