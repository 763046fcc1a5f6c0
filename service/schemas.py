"""REST schemas.  The experiment itself is ``solver.config.ExperimentConfig``
(the one source of truth for the API, the CLI and the page), as are the test
and strain names; this module only wraps it with what the service adds: a
run's name, status (``service.states.RunStatus``) and links.  A study is
``solver.study.StudyConfig`` likewise, wrapped with its name, status, points
(each an ordinary run) and fits.
"""
from __future__ import annotations

import time
from datetime import datetime, timezone
from typing import Any, Literal, Optional, Union

from pydantic import BaseModel, ConfigDict, Field, create_model, model_validator

from solver.config import ExperimentConfig, StrainName, StudyConfig, TestName
from solver.present import duration

from .states import RunOutcome, RunStatus, run_outcome

__all__ = ["ExperimentConfig", "RunRequest", "Run", "RunSummary", "RunError", "RunPage", "CurvesOut", "FitOut",
           "ModelOut", "ProvenanceOut", "ValidationPathOut", "ValidationOut",
           "VariantOut", "ModelsDoc", "ModelsOut", "SnapshotInfo", "SnapshotList", "SnapshotOut", "Health",
           "Readiness", "RunStatus", "run_out", "run_summary", "invalid_text", "StudyConfig", "StudyRequest",
           "StudySummary", "Study", "StudyPoint", "StudyPage", "study_out", "study_summary"]


def _is_text(value: str) -> bool:
    try:
        value.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


def invalid_text(value: Any, path: str = "") -> Optional[str]:
    """Where the first string (value or key) in ``value`` that is not valid
    Unicode text (a lone surrogate) is, or None."""
    if isinstance(value, str):
        return None if _is_text(value) else (path or "the body")
    if isinstance(value, dict):
        for key, item in value.items():
            if isinstance(key, str) and not _is_text(key):
                return f"a key of {path or 'the body'}"
            found = invalid_text(item, f"{path}.{key}" if path else str(key))
            if found is not None:
                return found
    elif isinstance(value, (list, tuple)):
        for k, item in enumerate(value):
            found = invalid_text(item, f"{path}[{k}]")
            if found is not None:
                return found
    return None


class _TextRequest(BaseModel):
    """A request body whose every string (values, keys, the name) must be
    valid Unicode text: a lone surrogate is a 422, not a 500."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    @model_validator(mode="before")
    @classmethod
    def _valid_text(cls, data):
        where = invalid_text(data)
        if where is not None:
            raise ValueError(f"{where} is not valid Unicode text (a lone surrogate, say)")
        return data


class RunRequest(_TextRequest):
    """A run to queue: the experiment and a label for the list of runs."""

    name: str = Field("", max_length=200, description="free label shown in the list of runs")
    config: ExperimentConfig = Field(
        default_factory=ExperimentConfig, description="the experiment")


#: ``StudyConfig``'s fields without its grid check: a request body is parsed on the event loop, and
#: expanding a grid there (every point validated as an experiment) would stall every other request;
#: the route expands it (``StudyConfig.model_validate``) in the thread pool, after the cheap checks
StudyGrid = create_model("StudyGrid", __config__=StudyConfig.model_config, __doc__=StudyConfig.__doc__,
                         **{name: (field.annotation, field) for name, field in StudyConfig.model_fields.items()})


class StudyRequest(_TextRequest):
    """A study to queue: the parameter study and a label for the lists."""

    name: str = Field("", max_length=200, description="free label shown in the list of studies (and of its runs)")
    config: StudyGrid = Field(..., description="the base experiment and the one or two varied fields "
                                               "(StudyConfig)")


class RunError(BaseModel):
    """Why a run failed or was cancelled (a failed simulation is data, not a server error)."""

    type: str = Field(..., description="exception type, e.g. SimulationError, ConfigError, WorkerCrashed, Cancelled")
    message: str = Field(..., description="what happened and, where known, what to change")


class RunSummary(BaseModel):
    """A run in the list of runs: status, progress, timestamps (UTC), error and
    links; its config is at ``links.self``."""

    id: str
    name: str
    kind: str = Field(..., description="the experiment's kind: isotropic, pure_shear or identification")
    status: RunStatus = Field(..., description="whether the job finished: succeeded means its results are served")
    outcome: RunOutcome = Field(
        ..., description="what the run found: its status, or identification_failed for a run whose simulations "
                         "succeeded (curves, validation ensembles and snapshots are served) but whose model could "
                         "not be identified (identification_error says why and what to change)")
    progress: float = Field(..., ge=0, le=1, description="fraction done, 0..1")
    attempts: int = Field(..., ge=0, description="times the run was started (restarts after an interruption count)")
    cancel_requested: bool
    created_at: datetime
    started_at: Optional[datetime] = None
    finished_at: Optional[datetime] = None
    updated_at: datetime
    error: Optional[RunError] = Field(None, description="why a run failed or was cancelled")
    identification_error: Optional[RunError] = Field(
        None, description="outcome identification_failed: why the identification failed, and what to change")
    study_id: Optional[str] = Field(None, description="the study this run is a point of (links.study), if any")
    study_point: Optional[int] = Field(None, ge=0, description="its index in the study's grid")
    links: dict[str, str]


class Run(RunSummary):
    """A run's record: status, progress, timestamps (UTC), its config and links to its results."""

    config: dict[str, Any] = Field(..., description="the ExperimentConfig, as submitted and validated")
    stage: Optional[str] = Field(None, description="while running: what it is doing, in words (realizations done "
                                                   "and what each running one does, or the identification)")
    seconds_left: Optional[float] = Field(
        None, description="while running: estimated seconds left, from the time since it started and its progress")
    progress_text: Optional[str] = Field(None, description="progress, stage and time left as the page shows them")


class RunPage(BaseModel):
    """One page of runs, newest first."""

    items: list[RunSummary]
    total: int
    offset: int
    limit: int
    next: Optional[str] = Field(None, description="URL of the next page, if any")


class StudySummary(BaseModel):
    """A study in the list of studies: status, progress (of its one pool of
    work), the varied fields, timestamps (UTC), error and links."""

    id: str
    name: str
    status: RunStatus
    progress: float = Field(..., ge=0, le=1)
    attempts: int = Field(..., ge=0)
    cancel_requested: bool
    vary: list[dict[str, Any]] = Field(..., description="the varied fields: field (dotted path) and values")
    n_points: int = Field(..., ge=0)
    created_at: datetime
    started_at: Optional[datetime] = None
    finished_at: Optional[datetime] = None
    updated_at: datetime
    error: Optional[RunError] = None
    size_bytes: Optional[int] = Field(None, ge=0, description="bytes on disk of the study's files and of its "
                                                               "point runs' files [B]")
    links: dict[str, str]


class StudyPoint(BaseModel):
    """One grid point: its values, its run (status and links), and once the
    study has succeeded its summary (``solver.study``: parameters with
    standard errors, prepared state, model errors, wall time, reuse)."""

    model_config = ConfigDict(extra="allow")

    index: int = Field(..., ge=0)
    values: dict[str, Union[int, float]] = Field(..., description="the varied fields' values at this point")
    run_id: Optional[str] = Field(None, description="the point's run (None if it was deleted)")
    run_status: Optional[RunStatus] = None
    run_outcome: Optional[RunOutcome] = Field(None, description="the point run's outcome (identification_failed: "
                                                                "see fit_error)")
    links: dict[str, str] = Field(default_factory=dict)
    key: Optional[str] = Field(None, description="identity of the computed point (config, seeds, version)")
    parameters: Optional[dict[str, Any]] = None
    state: Optional[dict[str, Any]] = None
    errors: Optional[dict[str, Any]] = None
    fit_error: Optional[dict[str, Any]] = None
    wall_seconds: Optional[float] = None
    reused: Optional[bool] = Field(None, description="read back from an earlier computation of the same point")
    failures: Optional[int] = None


class Study(StudySummary):
    """A study's record: its config, its points with their runs, and (once it
    has succeeded) the fits per quantity along the first varied field."""

    config: dict[str, Any] = Field(..., description="the StudyConfig, as submitted and validated")
    points: list[StudyPoint]
    fits: Optional[dict[str, Any]] = Field(
        None, description="per quantity: against, log_axes, series of {fixed, x, y, yerr, power_law}")
    provenance: Optional[dict[str, Any]] = None


class StudyPage(BaseModel):
    """One page of studies, newest first."""

    items: list[StudySummary]
    total: int
    offset: int
    limit: int
    next: Optional[str] = None


class CurvesOut(BaseModel):
    """Ensemble curves per test (None for a test the run did not include):
    strain_name, strain, single, mean, std (each a dict of solver.measure.CURVE_NAMES
    to lists), n_ok, indices, seeds."""

    run_id: str
    curves: dict[str, Optional[dict[str, Any]]]
    failures: list[dict[str, Any]] = Field(
        default_factory=list,
        description="realizations (or tests of them) that failed: index, seed, test, stage, error_type, message; "
                    "the statistics use the others")


class FitOut(BaseModel):
    """Identified parameters (value, stderr, quality per B, G, s_max, A_max, beta_a, A0),
    or None with fit_error saying why; None also for a kind without identification."""

    run_id: str
    fit: Optional[dict[str, Any]] = None
    fit_error: Optional[dict[str, Any]] = Field(
        None, description="why the identification failed: error_type, message and advice (what to change)")
    prediction_error: Optional[dict[str, Any]] = None
    presentation: Optional[dict[str, Any]] = Field(
        None, description="solver.present: the parameter table, fit notes, identification failure, error table, "
                          "validation notes and sigma_v diagnosis as the page and the report show them "
                          "(formatted strings; absent for runs stored before it existed)")


class ProvenanceOut(BaseModel):
    """Who computed the run, how (``ExperimentResult.provenance``)."""

    run_id: str
    provenance: Optional[dict[str, Any]] = Field(
        None, description="biaxdem_version, seeds (root and per realization), wall_seconds, executor, "
                          "resumed_realizations (realizations reused from an interrupted attempt) and per "
                          "realization: index, seed, wall_seconds, packing (the prepared state), tests, resumed")


class ModelOut(BaseModel):
    """The identified model integrated along each test's strain grid (None without identification)."""

    run_id: str
    model: Optional[dict[str, Optional[dict[str, Any]]]] = None


class ValidationPathOut(BaseModel):
    """One validation path (``solver.validation``): the legs it ran, the
    simulated ensemble, the model under the same control on the same grid and
    the error figures; only error_type and message when no realization of it
    finished."""

    legs: Optional[list[dict[str, Any]]] = Field(None, description="the StrainLegs run (strain, stress or duration)")
    curves: Optional[dict[str, Any]] = Field(
        None, description="as in CurvesOut: strain_name (the abscissa: gamma, eps_v, eps_yy, eps_xx or path_strain), "
                          "strain, single, mean, std, n_ok, single_index, indices, seeds")
    model: Optional[dict[str, Any]] = Field(
        None, description="the model on the path's grid: eps_xx, eps_yy, eps_v, gamma, sigma_xx, sigma_yy, sigma_v, "
                          "sigma_dev, A, S (lists); None when it could not be integrated (model_error)")
    error: Optional[dict[str, Optional[float]]] = Field(
        None, description="RMS(model - mean) of sigma_v and sigma_dev relative to stress_scale [N/m], and with a "
                          "stress-controlled axis of eps_v relative to strain_scale")
    within_band: Optional[dict[str, Optional[float]]] = Field(
        None, description="fraction of the recorded points where the model lies inside mean +/- std, per quantity")
    model_error: Optional[dict[str, Any]] = Field(
        None, description="error_type and message of a failed model integration")
    error_type: Optional[str] = Field(None, description="set when every realization of the path failed")
    message: Optional[str] = None


class ValidationOut(BaseModel):
    """The validation paths of the run, by name ({} without any; None for a run
    stored before validation results were kept)."""

    run_id: str
    validation: Optional[dict[str, ValidationPathOut]] = None


class VariantOut(BaseModel):
    """One model variant (``solver.fit_variants``): its law, parameters,
    predictions on every curve set and error figures."""

    equations: Optional[str] = Field(None, description="the variant's law in plain text")
    parameters: Optional[dict[str, dict[str, Any]]] = Field(
        None, description="name -> value, stderr (NaN as null) and source ('identification' or 'calibrated')")
    calibration: Optional[dict[str, Any]] = Field(
        None, description="the least squares of the calibrated parameters: parameters, residual_rms, uncertainty "
                          "('bootstrap' or 'covariance'), n_resamples, failures; null when nothing is calibrated")
    calibrated_on: Optional[list[str]] = Field(None, description="curve sets of the calibration")
    A0: Optional[dict[str, Optional[float]]] = Field(None, description="A at the start of each curve set [N/m]")
    predictions: Optional[dict[str, dict[str, Any]]] = Field(
        None, description="curve set -> the variant's curves on its grid (sigma_v, sigma_dev, A, S, strains; lists)")
    errors: Optional[dict[str, dict[str, Any]]] = Field(
        None, description="curve set -> stress_scale, calibrated, and per sigma_v, sigma_dev (and eps_v of a "
                          "stress-controlled path) rms, within_band, max, max_at; eps_v also change_sim, end_sim, "
                          "end_model, sign_agrees; or error_type and message when the variant could not be integrated")
    summary: Optional[dict[str, Any]] = Field(
        None, description="mean rms of sigma_v and sigma_dev over the predicted and, apart, the calibrated curve sets")
    error: Optional[dict[str, Any]] = Field(None, description="error_type and message when the calibration failed")


class ModelsDoc(BaseModel):
    """Every model variant, identified on the same tests and ranked on every curve set."""

    selected: str = Field(..., description="the variant of /model and /validation (FitOptions.model)")
    calibrate_on: list[str] = Field(..., description="curve sets of the calibration (FitOptions.calibrate_on)")
    calibrate_parameters: list[str] = Field(default_factory=list)
    calibrate_curves: list[str] = Field(default_factory=list)
    curve_sets: list[str] = Field(..., description="every curve set, identification tests first")
    variants: dict[str, VariantOut]
    seconds: Optional[float] = Field(None, description="wall time of identifying and integrating all variants [s]")
    cpu_seconds: Optional[float] = Field(None, description="CPU time of the same step [s]")


class ModelsOut(BaseModel):
    """The model variants of the run (None without identification, or for a
    run stored before variants were kept)."""

    run_id: str
    models: Optional[ModelsDoc] = None


class SnapshotInfo(BaseModel):
    """One packing snapshot of realization 0, without its arrays."""

    index: int = Field(..., ge=0, description="k of /api/runs/{id}/snapshots/{k}: over the tests, then in record order")
    test: TestName
    realization: int = Field(..., ge=0, description="the realization it was taken from (0)")
    record: int = Field(..., ge=0, description="index into that realization's curves (the run's 'single' curves)")
    strain_name: StrainName = Field(..., description="the test's strain: eps_v (isotropic) or gamma (pure shear)")
    strain: Optional[float] = Field(..., description="the value of strain_name at the snapshot")
    time: float = Field(..., description="time since the start of the test [s]")
    n_particles: int = Field(..., ge=0)
    n_contacts: int = Field(..., ge=0)
    sigma_v: Optional[float] = Field(..., description="(sigma_xx + sigma_yy)/2 [N/m]")
    sigma_dev: Optional[float] = Field(..., description="(sigma_xx - sigma_yy)/2 [N/m]")


class SnapshotList(BaseModel):
    """The run's snapshots (empty for a run without any)."""

    run_id: str
    snapshots: list[SnapshotInfo]


class SnapshotOut(BaseModel):
    """One packing snapshot (``solver.measure.measure_with_snapshot``): the box,
    the stress, every particle and every contact.  Per-particle arrays have n
    entries in particle id order, per-contact arrays m entries; the contacts
    sum exactly to the recorded stress: sigma_ab = (1/(Lx Ly)) sum_c f_a
    branch_b with f = force n + force_t t, n = branch/|branch|, t = (-n_y, n_x)
    (sigma_xy is the symmetric part)."""

    run_id: str
    index: int = Field(..., ge=0)
    test: TestName
    realization: int = Field(0, ge=0)
    record: int = Field(..., ge=0)
    strain_name: StrainName
    strain: Optional[float] = None
    time: float = Field(..., description="[s]")
    Lx: float = Field(..., description="box width [m]")
    Ly: float = Field(..., description="box height [m]")
    eps_v: Optional[float] = None
    gamma: Optional[float] = None
    sigma_xx: Optional[float] = Field(None, description="[N/m]")
    sigma_yy: Optional[float] = Field(None, description="[N/m]")
    sigma_xy: Optional[float] = Field(None, description="[N/m]")
    pos: list[list[float]] = Field(..., description="(n, 2) positions wrapped into [0, Lx) x [0, Ly) [m]")
    radius: list[float] = Field(..., description="(n,) [m]")
    contacts_per_particle: list[int] = Field(..., description="(n,)")
    rattler: list[bool] = Field(..., description="(n,) not in the non-rattler backbone: fewer than "
                                                 "rattler_min_contacts contacts, removed iteratively")
    rattler_min_contacts: Optional[int] = Field(
        None, description="the rattler rule of the contact law: 3 (d + 1) frictionless, 2 frictional "
                          "(absent in runs stored before it)")
    pressure: list[Optional[float]] = Field(..., description="(n,) particle pressure [N/m]")
    contact_i: list[int] = Field(..., description="(m,) particle id i of each contact")
    contact_j: list[int] = Field(..., description="(m,) particle id j")
    branch: list[list[float]] = Field(
        ..., description="(m, 2) x_i - x_j across the periodic image in contact [m]: the segment from x_i to "
                         "x_i - branch, and its image from x_j to x_j + branch")
    overlap: list[float] = Field(..., description="(m,) [m]")
    force: list[float] = Field(..., description="(m,) normal force, positive repulsive [N]")
    force_t: Optional[list[float]] = Field(
        None, description="(m,) tangential force on i along t = (-n_y, n_x), n = branch/|branch| [N] "
                          "(0 without friction; absent in runs stored before friction)")
    force_total: Optional[list[float]] = Field(None, description="(m,) magnitude of the full contact force [N]")
    sliding: Optional[list[bool]] = Field(None, description="(m,) contact at the Coulomb limit |f_t| = mu f_n")
    omega: Optional[list[float]] = Field(None, description="(n,) angular velocity, counter-clockwise [rad/s]")


class Health(BaseModel):
    status: Literal["ok"] = "ok"


class Readiness(BaseModel):
    status: Literal["ready", "not ready"]
    dispatcher: Literal["running", "stopped", "disabled"]
    runs: dict[str, int] = Field(..., description="number of runs per status")
    active: list[str] = Field(default_factory=list, description="ids of the runs executing now")
    problem: Optional[str] = None


def _ts(value: Optional[float]) -> Optional[datetime]:
    return None if value is None else datetime.fromtimestamp(value, tz=timezone.utc)


def _fields(row: dict, base: str) -> dict:
    run_id = row["id"]
    error = None
    if row.get("error_type"):
        error = RunError(type=row["error_type"], message=row.get("error_message") or "")
    outcome = run_outcome(row["status"], row.get("error_type"))
    # a succeeded run's recorded error is its identification's (service.states)
    identification_error = error if outcome == RunOutcome.identification_failed else None
    if identification_error is not None:
        error = None
    url = f"{base}/{run_id}"
    return dict(
        id=run_id, name=row["name"], kind=row["kind"], status=row["status"], outcome=outcome,
        identification_error=identification_error, progress=row["progress"],
        attempts=row["attempts"], cancel_requested=row["cancel_requested"],
        created_at=_ts(row["created_at"]), started_at=_ts(row["started_at"]),
        finished_at=_ts(row["finished_at"]), updated_at=_ts(row["updated_at"]), error=error,
        links={"self": url, "cancel": f"{url}/cancel", "curves": f"{url}/curves", "fit": f"{url}/fit",
               "model": f"{url}/model", "validation": f"{url}/validation", "models": f"{url}/models",
               "snapshots": f"{url}/snapshots", "provenance": f"{url}/provenance",
               **({"study": f"/api/studies/{row['study_id']}"} if row.get("study_id") else {})},
        study_id=row.get("study_id"), study_point=row.get("study_point"),
    )


def run_links(run_id: str, base: str = "/api/runs") -> dict[str, str]:
    url = f"{base}/{run_id}"
    return {"run": url, "curves": f"{url}/curves", "fit": f"{url}/fit", "model": f"{url}/model",
            "validation": f"{url}/validation", "models": f"{url}/models"}


def _study_fields(row: dict, base: str) -> dict:
    error = None
    if row.get("error_type"):
        error = RunError(type=row["error_type"], message=row.get("error_message") or "")
    url = f"{base}/{row['id']}"
    vary = row["config"].get("vary", []) if isinstance(row.get("config"), dict) else []
    n_points = 1
    for axis in vary:
        n_points *= len(axis.get("values", []))
    return dict(
        id=row["id"], name=row["name"], status=row["status"], progress=row["progress"], attempts=row["attempts"],
        cancel_requested=row["cancel_requested"], vary=vary, n_points=n_points if vary else 0,
        created_at=_ts(row["created_at"]), started_at=_ts(row["started_at"]), finished_at=_ts(row["finished_at"]),
        updated_at=_ts(row["updated_at"]), error=error,
        links={"self": url, "cancel": f"{url}/cancel", "runs": f"/api/runs?study={row['id']}"},
    )


def study_summary(row: dict, base: str = "/api/studies", size_bytes: Optional[int] = None) -> StudySummary:
    """The list view of a study row (with its files' size when given)."""
    return StudySummary(**_study_fields(row, base), size_bytes=size_bytes)


def study_out(row: dict, runs: list[dict], result: Optional[dict], base: str = "/api/studies") -> Study:
    """The API view of a study row, its point runs (grid order) and its
    result (``StudyResult.to_json``, None until it has succeeded)."""
    config = StudyConfig.model_validate(row["config"])
    by_point = {run["study_point"]: run for run in runs}
    summaries = (result or {}).get("points") or []
    points = []
    for k, (values, _) in enumerate(config.points()):
        run = by_point.get(k)
        point = dict(summaries[k]) if k < len(summaries) else {}
        point.update(index=k, values=values, run_id=run["id"] if run else None,
                     run_status=run["status"] if run else None,
                     run_outcome=run_outcome(run["status"], run.get("error_type")) if run else None,
                     links=run_links(run["id"]) if run else {})
        points.append(StudyPoint(**point))
    return Study(**_study_fields(row, base), config=row["config"], points=points,
                 fits=(result or {}).get("fits"), provenance=(result or {}).get("provenance"))


def run_out(row: dict, base: str = "/api/runs", stage: Optional[dict] = None) -> Run:
    """The API view of a store row; ``stage`` (``RunDir.read_stage``) adds,
    while it runs, what it is doing and the time left."""
    extra = {}
    if row["status"] == RunStatus.running:
        progress = float(row["progress"] or 0.0)
        elapsed = time.time() - row["started_at"] if row.get("started_at") else None
        left = elapsed * (1.0 - progress) / progress if elapsed is not None and progress >= 0.02 else None
        text = (stage or {}).get("stage") if stage and stage.get("at", 0) >= (row.get("started_at") or 0) else None
        extra = {"stage": text, "seconds_left": left,
                 "progress_text": f"{round(100 * progress)} %" + (f" · {text}" if text else "")
                 + (f" · about {duration(left)} left" if left is not None else " · estimating the time left")}
    elif row["status"] == RunStatus.queued:
        extra = {"progress_text": "queued: waiting for a free slot"}
    return Run(**_fields(row, base), config=row["config"], **extra)


def run_summary(row: dict, base: str = "/api/runs") -> RunSummary:
    """The list view of a store row (its config, if read, is left out)."""
    return RunSummary(**_fields(row, base))
