"""The parameter study: a base experiment and one or two varied fields.

One job: say which points a study has.  ``StudyAxis`` names a numeric field
of ``ExperimentConfig`` by its dotted path (``p0``, ``n_particles``,
``material.r_max``, ``material.mu`` ...) with a list of values;
``StudyConfig`` is the base experiment with one or two axes, and its
``points()`` the grid of experiments, each validated.  Running a study is
``solver.study``.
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

    def points(self) -> list[tuple[dict, ExperimentConfig]]:
        """The grid: (values by field, the point's ExperimentConfig), the
        last varied field fastest."""
        out = []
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
            try:
                out.append((values, ExperimentConfig.model_validate(data)))
            except ValueError as exc:
                raise ConfigError(f"study point {values}: {exc}") from None
        return out
