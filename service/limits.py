"""What one request may ask of this machine, and 422 answers that name the field.

The solver's models say what is physically valid; the caps here (from
``Settings``) say what this deployment accepts.  Step counts are the
solver's own (``ExperimentConfig.stage_steps``: durations rounded to whole
steps, as the simulation schedules them).  Validation paths count like the
tests (their realizations are ``validation_realizations``, their fields are
at ``validation.<i>``) and their work is part of the particle-step cap.
Both answer in FastAPI's validation-error shape, ``{"detail": [{"loc",
"msg", "type", ...}]}``, so the page maps every 422 to the offending input
the same way.
"""
from __future__ import annotations

import math
import re
from typing import Any, Optional

from fastapi import HTTPException, Request
from fastapi.exceptions import RequestValidationError
from pydantic import BaseModel, ValidationError
from starlette.concurrency import run_in_threadpool

from .deps import SettingsDep, StoreDep
from .schemas import ExperimentConfig, StudyConfig
from .settings import Settings
from .store import QueueFull

__all__ = ["cap_errors", "study_cap_errors", "particle_steps", "refine_validation_errors", "non_finite_errors",
           "estimated_output_bytes"]

#: Disk bytes at the peak of a run's result write (the realization files and the
#: result parts exist together for a moment), measured on a 60-disk run
#: (tests/service/svc_helpers.TINY with 4 snapshots): 361 B per particle-snapshot
#: in snapshots.ndjson plus 264 B in the realization file, rounded up; ~1.0 kB per
#: realization-record in curves.json plus ~0.64 kB in the realization files; the
#: rest (fit, model, summary, manifest) under 16 kB.
BYTES_PER_PARTICLE_SNAPSHOT = 640
BYTES_PER_REALIZATION_RECORD = 1_700
BYTES_PER_RUN = 64_000

_BODY = ("body", "config")
#: the ExperimentConfig field that counts the realizations of each test
#: (every validation path: validation_realizations)
_REALIZATION_FIELDS = {"isotropic": "iso_realizations", "pure_shear": "shear_realizations"}
_VALIDATION_REALIZATIONS = "validation_realizations"


def _cap(loc: tuple, value: Any, limit: Any, msg: str) -> dict:
    return {"type": "cap_exceeded", "loc": list(_BODY + loc), "msg": msg, "input": value, "ctx": {"limit": limit}}


def _where(config: ExperimentConfig, name: str) -> tuple:
    """The body location of test or validation path ``name``: ("pure_shear",)
    or ("validation", i)."""
    if name in _REALIZATION_FIELDS:
        return (name,)
    return ("validation", next(i for i, path in enumerate(config.validation) if path.name == name))


def _length_field(config: ExperimentConfig, name: str) -> tuple[str, Any]:
    """The field that sets how long ``name`` runs and its value: its legs
    (their count) or its duration (a built-in path's as resolved)."""
    tc = config.test_config(name)
    if name in _REALIZATION_FIELDS:
        return ("legs", len(tc.legs)) if tc.legs is not None else ("duration", tc.duration)
    path = config.validation[_where(config, name)[1]]
    if path.legs is not None:
        return "legs", len(path.legs)
    return "duration", sum(leg.duration for leg in tc.resolved_legs())


def _stage_steps(config: ExperimentConfig) -> dict:
    try:
        return config.stage_steps()
    except (OverflowError, ValueError):  # a time step so small that the step counts are not finite
        return dict.fromkeys(("prepare", *config.tests), math.inf)


def preparation_steps(config: ExperimentConfig) -> float:
    """Expected time steps of one realization's preparation
    (``PrepareConfig.estimated_time`` / dt, at most max_time / dt)."""
    try:
        return math.ceil(config.prepare_config(0).estimated_time() / config.numerics.time_step(config.material))
    except (OverflowError, ValueError, ZeroDivisionError):
        return math.inf


def particle_steps(config: ExperimentConfig, stage_steps: Optional[dict] = None) -> float:
    """The work of ``config``: particles x realizations x steps, summed over
    its tests and validation paths, plus the preparation of every realization
    (each prepares one packing: as many as the test with the most)."""
    stage_steps = _stage_steps(config) if stage_steps is None else stage_steps
    prepared = max(config.realizations(test) for test in config.tests)
    return float(config.n_particles * prepared * preparation_steps(config)
                 + sum(config.n_particles * config.realizations(test) * stage_steps[test] for test in config.tests))


def estimated_output_bytes(config: ExperimentConfig) -> int:
    """Disk bytes a run of ``config`` may need at its peak (the constants above)."""
    snapshots = sum(config.test_config(test).snapshots for test in config.tests)
    records = sum(config.realizations(test) * (config.test_config(test).n_records + 1) for test in config.tests)
    return (BYTES_PER_RUN + BYTES_PER_PARTICLE_SNAPSHOT * config.n_particles * snapshots
            + BYTES_PER_REALIZATION_RECORD * records)


def cap_errors(config: ExperimentConfig, settings: Settings) -> list[dict]:
    """The caps of ``settings`` that ``config`` exceeds (empty when it fits)."""
    errors = []
    if config.n_particles > settings.max_particles:
        errors.append(_cap(("n_particles",), config.n_particles, settings.max_particles,
                           f"n_particles = {config.n_particles} is above this service's cap of "
                           f"{settings.max_particles} particles"))
    for field in dict.fromkeys(_REALIZATION_FIELDS.get(test, _VALIDATION_REALIZATIONS) for test in config.tests):
        value = getattr(config, field)
        if value > settings.max_realizations:
            errors.append(_cap((field,), value, settings.max_realizations,
                               f"{field} = {value} is above this service's cap of {settings.max_realizations}"))
    if config.kind == "identification" and config.fit.n_bootstrap > settings.max_bootstrap:
        errors.append(_cap(("fit", "n_bootstrap"), config.fit.n_bootstrap, settings.max_bootstrap,
                           f"fit.n_bootstrap = {config.fit.n_bootstrap} is above this service's cap of "
                           f"{settings.max_bootstrap} bootstrap resamples"))
    dt = config.numerics.time_step(config.material)
    dt_field = ("numerics", "dt") if config.numerics.dt is not None else ("numerics", "dt_divisor")
    max_time = config.prepare_config(0).max_time
    stage_steps = _stage_steps(config)
    prepare_steps = stage_steps["prepare"]
    if prepare_steps > settings.max_stage_steps:
        errors.append(_cap(dt_field, getattr(config.numerics, dt_field[1]), settings.max_stage_steps,
                           f"time step {dt:.3g} s: the preparation may take up to {prepare_steps:.3g} steps "
                           f"(max_time {max_time} s / dt), above this service's cap of "
                           f"{settings.max_stage_steps} steps per stage; use a larger time step"))
    work = particle_steps(config, stage_steps)
    for test in config.tests:
        tc = config.test_config(test)
        where = _where(config, test)
        label = ".".join(map(str, where))
        duration = sum(leg.duration for leg in tc.resolved_legs())
        steps = stage_steps[test]
        if steps > settings.max_stage_steps:
            field, value = _length_field(config, test)
            what, shorten = (label, "the duration") if test in _REALIZATION_FIELDS else (
                f"{label} ({test})", "the path (its duration or legs; validation_time_scale for built-in paths)")
            errors.append(_cap(where + (field,), value, settings.max_stage_steps,
                               f"{what}: {duration:.4g} s at dt = {dt:.3g} s is {steps:.3g} steps, above this "
                               f"service's cap of {settings.max_stage_steps} steps per test; shorten {shorten} "
                               "or use a larger time step"))
        if tc.n_records > settings.max_records:
            errors.append(_cap(where + ("n_records",), tc.n_records, settings.max_records,
                               f"{label}.n_records = {tc.n_records} is above this service's cap of "
                               f"{settings.max_records}"))
    snapshot_tests = [test for test in config.tests if config.test_config(test).snapshots]
    snapshots = sum(config.test_config(test).snapshots for test in snapshot_tests)
    if config.n_particles * snapshots > settings.max_snapshot_particles:
        test = max(snapshot_tests, key=lambda name: config.test_config(name).snapshots)
        errors.append(_cap(_where(config, test) + ("snapshots",), config.test_config(test).snapshots,
                           settings.max_snapshot_particles,
                           f"{config.n_particles} particles x {snapshots} snapshots is above this service's cap "
                           f"of {settings.max_snapshot_particles} stored particle snapshots; record fewer "
                           "snapshots"))
    if not errors and work > settings.max_particle_steps:
        errors.append(_cap(("n_particles",), config.n_particles, settings.max_particle_steps,
                           f"the run needs {work:.3g} particle-steps (particles x realizations x steps, summed "
                           f"over its preparation, tests and validation paths), above this service's cap of "
                           f"{settings.max_particle_steps:.3g}; use fewer particles, realizations or a shorter "
                           "test"))
    return errors


def study_cap_errors(study, settings: Settings, points: Optional[list] = None) -> list[dict]:
    """The caps that the study ``study`` (a ``solver.study.StudyConfig``)
    exceeds, counted over the whole study: each point's own caps
    (``cap_errors``, reported once per field, at ``vary.<i>.values.<j>`` when
    the field is varied, else at ``base.<field>``), then the particle-steps
    summed over all points (``points``: ``study.points()`` when already made)."""
    varied = {axis.field: i for i, axis in enumerate(study.vary)}
    errors, seen, work = [], set(), 0.0
    points = study.points() if points is None else points
    for values, point in points:
        work += particle_steps(point)
        for err in cap_errors(point, settings):
            rest = err["loc"][len(_BODY):]
            dotted = ".".join(map(str, rest))
            if dotted in varied:
                i = varied[dotted]
                loc = list(_BODY) + ["vary", i, "values", study.vary[i].values.index(values[dotted])]
            else:
                loc = list(_BODY) + ["base", *rest]
            key = tuple(loc)
            if key in seen:
                continue
            seen.add(key)
            where = ", ".join(f"{k} = {v:g}" for k, v in values.items())
            errors.append({**err, "loc": loc, "msg": f"study point {where}: {err['msg']}"})
    if not errors and work > settings.max_particle_steps:
        field = "n_particles"
        loc = list(_BODY) + (["vary", varied[field], "values"] if field in varied else ["base", field])
        errors.append({"type": "cap_exceeded", "loc": loc, "input": work if math.isfinite(work) else str(work), "ctx": {"limit": settings.max_particle_steps},
                       "msg": f"the study needs {work:.3g} particle-steps over its {len(points)} points (particles "
                              f"x realizations x steps, summed over every point's tests and validation paths), "
                              f"above this service's cap of {settings.max_particle_steps:.3g}; use fewer points, "
                              "particles, realizations or shorter tests"})
    return errors


async def study_grid_room(request: Request, settings: SettingsDep, store: StoreDep) -> None:
    """The cheap checks of a study submission, before its body is parsed and
    its grid expanded: the number of points (the product of the lengths of
    the ``vary`` value lists, read from the raw body) must fit the queue at
    all (422 at ``vary``) and its room now (429).  A body of another shape is
    left to the validation that follows."""
    try:
        vary = (await request.json())["config"]["vary"]
        lists = [axis["values"] for axis in vary] if isinstance(vary, list) else []
    except (ValueError, KeyError, TypeError, RecursionError):
        return
    if not lists or not all(isinstance(values, list) for values in lists):
        return
    n_points = math.prod(len(values) for values in lists)
    if n_points > settings.max_queued_runs:
        lengths = " x ".join(str(len(axis["values"])) for axis in vary)
        raise RequestValidationError([{
            "type": "cap_exceeded", "loc": ["body", "config", "vary"], "input": n_points,
            "ctx": {"limit": settings.max_queued_runs},
            "msg": f"the study has {lengths} = {n_points} points, above this service's queue of "
                   f"{settings.max_queued_runs} runs (one per point); vary fewer values"}])
    try:
        await run_in_threadpool(store.studies.queue_room, n_points, settings.max_queued_runs)
    except QueueFull as exc:
        raise HTTPException(429, detail=str(exc), headers={"Retry-After": "30"}) from None


def expand_study(grid: BaseModel):
    """The ``StudyConfig`` of a parsed study body (``schemas.StudyGrid``): its
    grid expanded and every point validated; a ValidationError becomes the
    usual 422 at ``body.config``."""
    try:
        return StudyConfig.model_validate(grid.model_dump(mode="json"))
    except ValidationError as exc:
        raise RequestValidationError([{**err, "loc": ("body", "config", *err["loc"])}
                                      for err in exc.errors()]) from None


def non_finite_errors(doc: Any, limit: int = 20) -> list[dict]:
    """422 errors for every non-finite number in the decoded JSON body
    ``doc`` (``Infinity``, ``NaN``, or a literal such as ``1e999`` that
    overflows to infinity), at its location; at most ``limit``.  No field of
    an experiment or a study takes one, and a model that converted it to an
    integer would fail with an OverflowError instead of naming the field.
    The walk is iterative: a deeply nested body is no recursion risk."""
    errors, todo = [], [((), doc)]
    while todo and len(errors) < limit:
        loc, value = todo.pop()
        if isinstance(value, float) and not math.isfinite(value):
            where = ".".join(map(str, loc)) or "the body"
            errors.append({"type": "finite_number", "loc": ["body", *loc], "input": str(value),
                           "msg": f"{where} must be a finite number (got {value}: JSON's Infinity, NaN or a "
                                  "number beyond the float range)"})
        elif isinstance(value, dict):
            todo.extend(((*loc, _text(str(k))), v) for k, v in reversed(value.items()))
        elif isinstance(value, list):
            todo.extend(((*loc, i), v) for i, v in reversed(list(enumerate(value))))
    return errors


# "Value error, numerics.dt = 1 s is above ..." / "isotropic.test must be ..." -> ("numerics", "dt")
_LEADING_PATH = re.compile(r"^(?:Value error, )?([A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*)*)\b")


def _model_at(model: type[BaseModel], path: list) -> Optional[type[BaseModel]]:
    """The pydantic model class found by following ``path`` from ``model``."""
    for part in path:
        field = model.model_fields.get(str(part)) if isinstance(part, str) else None
        if field is None or not (isinstance(field.annotation, type) and issubclass(field.annotation, BaseModel)):
            return None
        model = field.annotation
    return model


def _extend(model: type[BaseModel], dotted: str) -> Optional[list[str]]:
    """``dotted`` as field names under ``model`` (dropping a leading model-name part)."""
    parts = dotted.split(".")
    for start in range(min(2, len(parts))):
        names, current = parts[start:], model
        ok = bool(names)
        for k, name in enumerate(names):
            field = current.model_fields.get(name)
            if field is None:
                ok = False
                break
            annotation = field.annotation
            if k < len(names) - 1:
                if not (isinstance(annotation, type) and issubclass(annotation, BaseModel)):
                    ok = False
                    break
                current = annotation
        if ok:
            return names
    return None


def refine_validation_errors(errors: list[dict], body_model: type[BaseModel]) -> list[dict]:
    """JSON-safe validation errors whose ``loc`` points at the field itself.

    A model validator reports at the model (``loc`` ends at ``config``) and
    names the field in its message ("numerics.dt = ..."); when that name is a
    field of the model at ``loc``, it is appended to ``loc``.
    """
    out = []
    for err in errors:
        err = {k: v for k, v in err.items() if k != "url"}
        loc = list(err.get("loc", ()))
        if err.get("type") == "value_error" and loc[:1] == ["body"]:
            model = _model_at(body_model, loc[1:])
            match = _LEADING_PATH.match(str(err.get("msg", "")))
            if model is not None and match:
                names = _extend(model, match.group(1))
                if names:
                    loc = loc + names
        err["loc"] = [_text(part) if isinstance(part, str) else part for part in loc]
        err["msg"] = _text(str(err.get("msg", "")))
        if "ctx" in err:
            err["ctx"] = {_text(str(k)): (v if isinstance(v, (int, float, bool, type(None))) and
                                         not (isinstance(v, float) and not math.isfinite(v)) else _text(str(v)))
                          for k, v in err["ctx"].items()}
        if "input" in err:
            err["input"] = _json_input(err["input"])
        out.append(err)
    return out


def _text(value: str) -> str:
    """``value`` as encodable text: lone surrogates shown as ``\\udXXX`` escapes."""
    return value.encode("utf-8", "backslashreplace").decode("utf-8")


def _json_input(value: Any, depth: int = 0) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, str):
        return _text(value)
    if isinstance(value, (int, float, bool, type(None))):
        return value
    if depth > 6:
        return str(value)
    if isinstance(value, dict):
        return {_text(str(k)): _json_input(v, depth + 1) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_input(v, depth + 1) for v in value]
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    return _text(str(value))
