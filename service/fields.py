"""The experiment's fields as a client sees them (``GET /api/schema``): unit,
description, type and range of every leaf field of ``ExperimentConfig``, and the
units of the curves, the identified parameters and the snapshot arrays, and
the catalogue of built-in validation paths (``solver.config.BUILTIN_PATHS``).

Everything here is derived from the solver's pydantic models (units are the
bracketed part of a field description, "[N/m]") and the solver's unit tables,
so the page hard-codes none of it.  Defaults are deliberately absent: they come
only from ``GET /api/defaults``.
"""
from __future__ import annotations

import re
import types
from functools import lru_cache
from typing import Literal, Optional, Union, get_args, get_origin

import annotated_types
from pydantic import BaseModel, Field

from solver.config import BUILTIN_PATHS, PARAMETER_UNITS, TestConfig
from solver.measure import CURVE_UNITS

from .schemas import ExperimentConfig, SnapshotInfo, SnapshotOut

__all__ = ["FieldSchema", "BuiltinPath", "SchemaOut", "experiment_schema"]

_UNIT = re.compile(r"\[([^\[\]]+)\]")
_BOUNDS = ((annotated_types.Ge, "ge", "minimum"), (annotated_types.Gt, "gt", "exclusive_minimum"),
           (annotated_types.Le, "le", "maximum"), (annotated_types.Lt, "lt", "exclusive_maximum"))


class FieldSchema(BaseModel):
    """One leaf field of the experiment (no default: see /api/defaults)."""

    type: Literal["integer", "number", "boolean", "string", "array"]
    nullable: bool = Field(..., description="null is allowed (it then means null_means, or the solver's choice)")
    unit: Optional[str] = Field(None, description="SI unit from the field description; None for a pure number")
    description: str = ""
    minimum: Optional[Union[int, float]] = None
    exclusive_minimum: Optional[Union[int, float]] = None
    maximum: Optional[Union[int, float]] = None
    exclusive_maximum: Optional[Union[int, float]] = None
    choices: Optional[list[str]] = Field(None, description="the allowed values of a string field")
    null_means: Optional[float] = Field(None, description="the value the solver uses when the field is null")


class BuiltinPath(BaseModel):
    """A built-in validation path: what ``ValidationPath(name=...)`` runs when
    its amplitude, secondary_amplitude and duration are null."""

    description: str
    abscissa: str = Field(..., description="the curve its results are plotted against")
    amplitude: float = Field(..., description="strain amplitude a [-]")
    secondary_amplitude: Optional[float] = Field(None, description="second amplitude b [-], if the path has one")
    duration: float = Field(..., description="total duration at validation_time_scale 1 [s]")


class SchemaOut(BaseModel):
    """Units, descriptions and ranges of the experiment's fields (keys: dotted paths
    into ExperimentConfig, e.g. "material.k"), and units of the results."""

    fields: dict[str, FieldSchema]
    curve_units: dict[str, str] = Field(..., description="solver.measure.CURVE_UNITS: unit of each recorded curve")
    parameter_units: dict[str, str] = Field(..., description="unit of each identified model parameter")
    snapshot_units: dict[str, str] = Field(..., description="unit of each snapshot quantity that has one")
    validation_paths: dict[str, BuiltinPath] = Field(
        ..., description="solver.config.BUILTIN_PATHS: the built-in validation paths, by name, in their order")


def _unit(description: Optional[str]) -> Optional[str]:
    found = _UNIT.search(description or "")
    return found.group(1) if found else None


def _submodel(annotation):
    return annotation if isinstance(annotation, type) and issubclass(annotation, BaseModel) else None


def _leaf(annotation, info) -> FieldSchema:
    nullable = False
    if get_origin(annotation) in (Union, types.UnionType):
        args = [a for a in get_args(annotation) if a is not type(None)]
        nullable = len(args) < len(get_args(annotation))
        annotation = args[0] if len(args) == 1 else annotation
    origin = get_origin(annotation) or annotation
    choices = None
    if origin is Literal:
        kind, choices = "string", [str(a) for a in get_args(annotation)]
    elif origin is bool:
        kind = "boolean"
    elif origin is int:
        kind = "integer"
    elif origin is float:
        kind = "number"
    elif origin in (list, tuple):
        kind = "array"
    else:
        kind = "string"
    bounds = {}
    for meta in info.metadata:
        for cls, attr, key in _BOUNDS:
            if isinstance(meta, cls):
                bounds[key] = getattr(meta, attr)
    return FieldSchema(type=kind, nullable=nullable, unit=_unit(info.description),
                       description=info.description or "", choices=choices, **bounds)


def _walk(model: type[BaseModel], prefix: str, out: dict) -> None:
    for name, info in model.model_fields.items():
        path = f"{prefix}{name}"
        sub = _submodel(info.annotation)
        if sub is not None:
            _walk(sub, f"{path}.", out)
        else:
            out[path] = _leaf(info.annotation, info)


@lru_cache(maxsize=1)
def experiment_schema() -> SchemaOut:
    """The schema of ``ExperimentConfig`` for clients (built once)."""
    fields: dict[str, FieldSchema] = {}
    _walk(ExperimentConfig, "", fields)
    default = ExperimentConfig()
    for test in ExperimentConfig.model_fields:
        config = getattr(default, test)
        if isinstance(config, TestConfig) and config.legs is None:
            # a null strain or duration is resolved into the test's single leg
            # (its x-axis increment is eps_v, isotropic, or gamma, pure shear)
            leg = config.resolved_legs()[0]
            for name, value in (("strain", leg.d_eps_xx), ("duration", leg.duration)):
                if getattr(config, name) is None:
                    fields[f"{test}.{name}"] = fields[f"{test}.{name}"].model_copy(update={"null_means": value})
    snapshot_units = {}
    for model in (SnapshotInfo, SnapshotOut):
        for name, info in model.model_fields.items():
            unit = _unit(info.description)
            if unit is not None:
                snapshot_units[name] = unit
    paths = {name: BuiltinPath(description=description, abscissa=abscissa, amplitude=amplitude,
                               secondary_amplitude=secondary, duration=duration)
             for name, (amplitude, secondary, duration, abscissa, description) in BUILTIN_PATHS.items()}
    return SchemaOut(fields=fields, curve_units=dict(CURVE_UNITS), parameter_units=dict(PARAMETER_UNITS),
                     snapshot_units=snapshot_units, validation_paths=paths)
