"""The REST routes: thin, one job each; the store and the dispatcher do the work."""
from __future__ import annotations

import json
import shutil
from typing import Annotated, Optional

from fastapi import APIRouter, Depends, HTTPException, Path, Query, Response, status
from fastapi.responses import JSONResponse

from solver import jsonio

from .deps import DispatcherDep, SettingsDep, StoreDep, require_writer
from .fields import SchemaOut, experiment_schema
from .limits import cap_errors, estimated_output_bytes, expand_study, study_cap_errors, study_grid_room
from .presets import presets
from .rundir import RunDir, StudyDir, delete_run, delete_study, study_size
from .schemas import (CurvesOut, ExperimentConfig, FitOut, Health, ModelOut, ModelsOut, ProvenanceOut, Readiness, Run,
                      RunPage, RunRequest,
                      RunStatus, SnapshotList, SnapshotOut, Study, StudyPage, StudyRequest, ValidationOut, run_out,
                      run_summary, study_out, study_summary)
from .snapshots import public_entry
from .states import Conflict
from .store import QueueFull

__all__ = ["router", "studies", "health"]

router = APIRouter(prefix="/api", tags=["runs"])
studies = APIRouter(prefix="/api", tags=["studies"])
health = APIRouter(tags=["health"])

_NOT_FOUND = {"description": "no run with this id"}
_NOT_DONE = {"description": "the run has not succeeded (queued, running, failed or cancelled)"}
_DAMAGED = {"description": "a stored result file differs from what was written (DamagedResult)"}
_WRITE = {400: {"description": "the Host header is not one this service answers to"},
          401: {"description": "a token is configured and the request lacks it"},
          403: {"description": "a cross-site request, or a write from another machine to a service without token"},
          429: {"description": "too many failed authentications from this address, or the queue is full"}}
_RESULT = {404: _NOT_FOUND, 409: _NOT_DONE, 500: _DAMAGED}


def _run_or_404(store, run_id: str) -> dict:
    row = store.get(run_id)
    if row is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, detail=f"no run with id {run_id!r}")
    return row


def _result_dir(settings, store, run_id: str, part: str) -> RunDir:
    row = _run_or_404(store, run_id)
    if row["status"] != RunStatus.succeeded:
        raise Conflict(row["status"], f"run {run_id} is {row['status']}: its {part} exist once it has succeeded")
    return RunDir(settings.runs_dir, run_id)


def _result_bytes(settings, store, run_id: str, part: str) -> bytes:
    return _result_dir(settings, store, run_id, part).read_part(part)


def _check_free_space(settings, output_bytes: int = 0) -> None:
    free = shutil.disk_usage(settings.data_dir).free
    if free < settings.min_free_bytes + output_bytes:
        raise HTTPException(status.HTTP_507_INSUFFICIENT_STORAGE,
                            detail=f"only {free / 1e6:.1f} MB free under the data directory: this submission may "
                                   f"write about {output_bytes / 1e6:.1f} MB and this service keeps "
                                   f"{settings.min_free_bytes / 1e6:.0f} MB free (BIAXDEM_MIN_FREE_BYTES); delete "
                                   "finished runs or studies (DELETE /api/runs/{id}, /api/studies/{id}) or free space")


#: the answers of a submission beyond 202 (runs and studies alike)
_SUBMIT = {**_WRITE, 400: {"description": "the body is not decodable JSON, or the Host is not trusted"},
           413: {"description": "request body larger than the service accepts"},
           507: {"description": "free disk space is below this service's threshold"}}


def _admit(errors: list, settings, submit, output_bytes: int = 0):
    """A submission's admission: 422 naming the caps exceeded, 507 when free
    disk space is short of its estimated output plus the margin, 429 when the
    queue is full; else ``submit()``'s row."""
    if errors:
        return JSONResponse(status_code=422, content={"detail": errors})
    _check_free_space(settings, output_bytes)
    try:
        return submit()
    except QueueFull as exc:
        raise HTTPException(status.HTTP_429_TOO_MANY_REQUESTS, detail=str(exc),
                            headers={"Retry-After": "30"}) from None


def _with_run_id(run_id: str, data: bytes) -> Response:
    # a stored part is a non-empty JSON object written by the worker (checked
    # against its manifest): splice the run id in rather than parse and
    # re-encode a 100-realization result
    head = jsonio.encode({"run_id": run_id})[:-1]
    rest = data.strip()[1:].lstrip()
    body = head + (b"}" if rest == b"}" else b"," + rest)
    return Response(content=body, media_type="application/json")


@router.post("/runs", status_code=status.HTTP_202_ACCEPTED, response_model=Run,
             dependencies=[Depends(require_writer)],
             responses=_SUBMIT)
def submit_run(body: RunRequest, response: Response, settings: SettingsDep,
               store: StoreDep) -> Run:
    """Queue an experiment; 202 with the run and its Location."""
    row = _admit(cap_errors(body.config, settings), settings,
                 lambda: store.submit(body.config.kind, body.config.model_dump(mode="json"), body.name,
                                      max_queued=settings.max_queued_runs),
                 estimated_output_bytes(body.config))
    if isinstance(row, Response):
        return row
    run = run_out(row)
    response.headers["Location"] = run.links["self"]
    return run


@router.get("/runs", response_model=RunPage)
def list_runs(store: StoreDep,
              offset: Annotated[int, Query(ge=0, le=10**9)] = 0,
              limit: Annotated[int, Query(ge=1, le=100)] = 20,
              status_: Annotated[Optional[RunStatus], Query(alias="status")] = None,
              study: Annotated[Optional[str], Query(max_length=64, pattern="^[0-9a-f]+$",
                                                    description="only the point runs of this study")] = None
              ) -> RunPage:
    """Runs, newest first, one page at a time: summaries (no config) with a link to each run."""
    rows, total = store.page(offset, limit, status_, with_config=False, study_id=study)
    nxt = None
    if offset + len(rows) < total:
        nxt = (f"/api/runs?offset={offset + limit}&limit={limit}" + (f"&status={status_}" if status_ else "")
               + (f"&study={study}" if study else ""))
    return RunPage(items=[run_summary(r) for r in rows], total=total, offset=offset, limit=limit, next=nxt)


@router.get("/runs/{run_id}", response_model=Run, responses={404: _NOT_FOUND})
def get_run(run_id: str, settings: SettingsDep, store: StoreDep) -> Run:
    """A run's status, progress (with its stage and time left while running), timestamps and error."""
    row = _run_or_404(store, run_id)
    stage = None
    if row["status"] == RunStatus.running:
        stage = RunDir(settings.runs_dir, run_id).read_stage()
    return run_out(row, stage=stage)


@router.post("/runs/{run_id}/cancel", response_model=Run, dependencies=[Depends(require_writer)],
             responses={**_WRITE, 202: {"model": Run, "description": "running: it stops at its next check"},
                        404: _NOT_FOUND, 409: {"description": "the run has already succeeded or failed"}})
def cancel_run(run_id: str, store: StoreDep) -> Response:
    """Cancel a queued run now, or ask a running one to stop (202)."""
    row = store.request_cancel(run_id)
    if row is None:
        _run_or_404(store, run_id)
    code = status.HTTP_202_ACCEPTED if row["status"] == RunStatus.running else status.HTTP_200_OK
    return JSONResponse(status_code=code, content=run_out(row).model_dump(mode="json"))


@router.delete("/runs/{run_id}", status_code=status.HTTP_204_NO_CONTENT, dependencies=[Depends(require_writer)],
               responses={**_WRITE, 404: _NOT_FOUND, 409: {"description": "the run is running: cancel it first"}})
def delete_run_route(run_id: str, settings: SettingsDep, store: StoreDep) -> Response:
    """Delete a run that is not running, with its files."""
    if delete_run(store, settings.runs_dir, run_id) is None:
        _run_or_404(store, run_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.get("/runs/{run_id}/curves", response_model=CurvesOut, responses=_RESULT)
def get_curves(run_id: str, settings: SettingsDep, store: StoreDep) -> Response:
    """Ensemble curves per test: one realization, mean and standard deviation."""
    return _with_run_id(run_id, _result_bytes(settings, store, run_id, "curves"))


@router.get("/runs/{run_id}/fit", response_model=FitOut, responses=_RESULT)
def get_fit(run_id: str, settings: SettingsDep, store: StoreDep) -> Response:
    """Identified model parameters with uncertainties."""
    return _with_run_id(run_id, _result_bytes(settings, store, run_id, "fit"))


@router.get("/runs/{run_id}/model", response_model=ModelOut, responses=_RESULT)
def get_model(run_id: str, settings: SettingsDep, store: StoreDep) -> Response:
    """The model prediction on each test's strain grid."""
    return _with_run_id(run_id, _result_bytes(settings, store, run_id, "model"))


def _part_or_empty(settings, store, run_id: str, part: str, empty) -> Response:
    """A finished run's result ``part``, or the ``empty`` schema's document for
    a run stored before the part existed."""
    run_dir = _result_dir(settings, store, run_id, part)
    if not run_dir.stored(part):
        return JSONResponse(empty(run_id=run_id).model_dump(mode="json"))
    return _with_run_id(run_id, run_dir.read_part(part))


@router.get("/runs/{run_id}/validation", response_model=ValidationOut, responses=_RESULT)
def get_validation(run_id: str, settings: SettingsDep, store: StoreDep) -> Response:
    """The validation paths: simulated ensembles, the model under the same control, error figures."""
    return _part_or_empty(settings, store, run_id, "validation", ValidationOut)


@router.get("/runs/{run_id}/provenance", response_model=ProvenanceOut, responses=_RESULT)
def get_provenance(run_id: str, settings: SettingsDep, store: StoreDep) -> ProvenanceOut:
    """Version, seeds, executor, reused realizations, and each realization's seed, time and packing."""
    summary = json.loads(_result_bytes(settings, store, run_id, "summary"))
    return ProvenanceOut(run_id=run_id, provenance=summary.get("provenance"))


@router.get("/runs/{run_id}/models", response_model=ModelsOut, responses=_RESULT)
def get_models(run_id: str, settings: SettingsDep, store: StoreDep) -> Response:
    """Every model variant: parameters, predictions on each curve set, the ranking's error figures."""
    return _part_or_empty(settings, store, run_id, "models", ModelsOut)


@router.get("/runs/{run_id}/snapshots", response_model=SnapshotList, responses=_RESULT)
def list_snapshots(run_id: str, settings: SettingsDep, store: StoreDep) -> SnapshotList:
    """Packing snapshots of realization 0: test, record, strain, counts and stress of each."""
    entries = _result_dir(settings, store, run_id, "snapshots").snapshot_index() or []
    return SnapshotList(run_id=run_id, snapshots=[public_entry(entry) for entry in entries])


@router.get("/runs/{run_id}/snapshots/{k}", response_model=SnapshotOut,
            responses={**_RESULT, 404: {"description": "no run with this id, or no snapshot k"}})
def get_snapshot(run_id: str, k: Annotated[int, Path(ge=0, le=10_000)], settings: SettingsDep,
                 store: StoreDep) -> Response:
    """Snapshot k: box, stress, particles (positions, radii, rattlers) and contacts (branch, force)."""
    run_dir = _result_dir(settings, store, run_id, "snapshots")
    entries = run_dir.snapshot_index() or []
    if k >= len(entries):
        have = f"k = 0..{len(entries) - 1}" if entries else "it has none"
        raise HTTPException(status.HTTP_404_NOT_FOUND, detail=f"run {run_id} has no snapshot {k} ({have})")
    return _with_run_id(run_id, run_dir.snapshot(entries[k]))


_NO_STUDY = {"description": "no study with this id"}


def _study_or_404(store, study_id: str) -> dict:
    row = store.studies.get(study_id)
    if row is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, detail=f"no study with id {study_id!r}")
    return row


def _study_view(settings, store, row: dict) -> Study:
    result = None
    if row["status"] == RunStatus.succeeded:
        result = StudyDir(settings.studies_dir, row["id"]).read_study()
    return study_out(row, store.studies.runs(row["id"]), result)


@studies.post("/studies", status_code=status.HTTP_202_ACCEPTED, response_model=Study,
              dependencies=[Depends(require_writer), Depends(study_grid_room)],
              responses=_SUBMIT)
def submit_study(body: StudyRequest, response: Response, settings: SettingsDep,
                 store: StoreDep) -> Study:
    """Queue a parameter study (one job, one pool of work) and its point runs; 202 with its Location."""
    # the grid's size and the queue's room were checked before the body was parsed (study_grid_room)
    config = expand_study(body.config)
    grid = config.points()
    label = body.name or "study"
    points = [(point.kind, point.model_dump(mode="json"),
               f"{label}: " + ", ".join(f"{k} = {v:g}" for k, v in values.items()))
              for values, point in grid]
    row = _admit(study_cap_errors(config, settings, grid), settings,
                 lambda: store.studies.submit(config.model_dump(mode="json"), points, body.name,
                                              max_queued=settings.max_queued_runs),
                 sum(estimated_output_bytes(point) for _, point in grid))
    if isinstance(row, Response):
        return row
    study = _study_view(settings, store, row)
    response.headers["Location"] = study.links["self"]
    return study


@studies.get("/studies", response_model=StudyPage)
def list_studies(store: StoreDep, settings: SettingsDep,
                 offset: Annotated[int, Query(ge=0, le=10**9)] = 0,
                 limit: Annotated[int, Query(ge=1, le=100)] = 20,
                 status_: Annotated[Optional[RunStatus], Query(alias="status")] = None) -> StudyPage:
    """Studies, newest first: summaries (varied fields, status, progress) with a link to each."""
    rows, total = store.studies.page(offset, limit, status_)
    nxt = None
    if offset + len(rows) < total:
        nxt = f"/api/studies?offset={offset + limit}&limit={limit}" + (f"&status={status_}" if status_ else "")
    items = [study_summary(r, size_bytes=study_size(settings.studies_dir, settings.runs_dir, r["id"],
                                                    [p["id"] for p in store.studies.runs(r["id"])]))
             for r in rows]
    return StudyPage(items=items, total=total, offset=offset, limit=limit, next=nxt)


@studies.get("/studies/{study_id}", response_model=Study, responses={404: _NO_STUDY, 500: _DAMAGED})
def get_study(study_id: str, settings: SettingsDep, store: StoreDep) -> Study:
    """A study's status and progress, its points with their runs, and (once succeeded) the fits."""
    return _study_view(settings, store, _study_or_404(store, study_id))


@studies.post("/studies/{study_id}/cancel", response_model=Study, dependencies=[Depends(require_writer)],
              responses={**_WRITE, 202: {"model": Study, "description": "running: it stops at its next check"},
                         404: _NO_STUDY, 409: {"description": "the study has already succeeded or failed"}})
def cancel_study(study_id: str, settings: SettingsDep, store: StoreDep) -> Response:
    """Cancel a queued study and its runs now, or ask a running one to stop (202)."""
    row = store.studies.request_cancel(study_id)
    if row is None:
        _study_or_404(store, study_id)
    code = status.HTTP_202_ACCEPTED if row["status"] == RunStatus.running else status.HTTP_200_OK
    return JSONResponse(status_code=code, content=_study_view(settings, store, row).model_dump(mode="json"))


@studies.delete("/studies/{study_id}", status_code=status.HTTP_204_NO_CONTENT,
                dependencies=[Depends(require_writer)],
                responses={**_WRITE, 404: _NO_STUDY, 409: {"description": "the study is running: cancel it first"}})
def delete_study_route(study_id: str, settings: SettingsDep, store: StoreDep) -> Response:
    """Delete a study that is not running, with its point runs and all their files."""
    if delete_study(store, settings.studies_dir, settings.runs_dir, study_id) is None:
        _study_or_404(store, study_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.get("/defaults", tags=["experiment"])
def get_defaults() -> dict:
    """The default experiment (ExperimentConfig with every field at its default)."""
    return ExperimentConfig().model_dump(mode="json")


@router.get("/schema", response_model=SchemaOut, response_model_exclude_none=True, tags=["experiment"])
def get_schema() -> SchemaOut:
    """Unit, description and range of every experiment field, and the units of curves, parameters, snapshots."""
    return experiment_schema()


@router.get("/presets", tags=["experiment"])
def get_presets(settings: SettingsDep) -> dict:
    """Experiments to start from (quick, standard, paper) with their estimated work and wall time here."""
    return presets(settings)


@router.get("/limits", tags=["experiment"])
def get_limits(settings: SettingsDep) -> dict:
    """This service's caps on a run, and whether writes need a token."""
    return {
        "max_particles": settings.max_particles,
        "max_realizations": settings.max_realizations,
        "max_stage_steps": settings.max_stage_steps,
        "max_particle_steps": settings.max_particle_steps,
        "max_records": settings.max_records,
        "max_snapshot_particles": settings.max_snapshot_particles,
        "max_bootstrap": settings.max_bootstrap,
        "max_run_seconds": settings.max_run_seconds,
        "max_queued_runs": settings.max_queued_runs,
        "max_body_bytes": settings.max_body_bytes,
        "min_free_bytes": settings.min_free_bytes,
        "keep_runs": settings.keep_runs,
        "keep_bytes": settings.keep_bytes,
        "writes_need_token": settings.writes_need_token,
        "reads_need_token": settings.token_for_reads,
    }


@health.get("/livez", response_model=Health)
def livez() -> Health:
    """The process answers."""
    return Health()


@health.get("/readyz", response_model=Readiness, responses={503: {"model": Readiness}})
def readyz(store: StoreDep, dispatcher: DispatcherDep) -> Response:
    """The store answers and the dispatcher runs (503 otherwise)."""
    problem = None
    try:
        counts = store.counts()
    except Exception as exc:  # noqa: BLE001 - readiness reports, it does not raise
        counts, problem = {}, f"store: {exc}"
    if dispatcher is None:
        state = "disabled"
    else:
        state = "running" if dispatcher.alive else "stopped"
        if state == "stopped":
            problem = problem or "the dispatcher is not running"
        elif dispatcher.error is not None:
            problem = problem or f"dispatcher: {type(dispatcher.error).__name__}: {dispatcher.error}"
    ready = problem is None
    body = Readiness(status="ready" if ready else "not ready", dispatcher=state, runs=counts,
                     active=dispatcher.active_runs if dispatcher is not None else [], problem=problem)
    return JSONResponse(status_code=200 if ready else 503, content=body.model_dump(mode="json"))
