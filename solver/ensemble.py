"""Ensembles of realizations with independent seeds on a pluggable executor,
and the identification experiment built on them (METHOD.md section 7).

One job: run M independent realizations of the element tests in parallel,
bring their curves back on the common strain grid as single realization, mean
and standard deviation, and (``kind="identification"``) hand them to the
fitter and compare the identified model with the simulated mean.

Seeds
-----
``numpy.random.SeedSequence(config.seed).spawn(R)`` with R = max(iso, shear);
realization r prepares its own packing with
``PrepareConfig(seed=int(child_r.generate_state(1, uint64)[0] >> 1))`` (63 bits,
the range of ``PrepareConfig.seed``).  A child depends only on the root seed and
on r, so realization r is the same packing whatever R is.  Isotropic
realization r and pure-shear realization r share packing r: the preparation
is paid max(iso, shear) times, not iso + shear times, and the two ensembles are
correlated realization by realization (their means are each unbiased).

Executors
---------
An executor runs ``run_realization(task, hooks)`` calls and returns futures
(``done()``, ``result()``, ``cancel()``):

* ``ProcessExecutor(workers)``: local worker processes
  (``concurrent.futures.ProcessPoolExecutor``, spawn start method, so it is
  safe from a threaded parent); the cancel flag and intra-realization progress
  travel through a multiprocessing Event and Queue handed to each worker.
* ``DaskExecutor(address)``: an existing Dask distributed scheduler
  (``distributed.Client(address)``, imported lazily); cancel goes through a
  ``distributed.Event`` polled by the tasks at most once a second, and progress
  is counted per finished realization.
* ``SerialExecutor()``: in this process, one after the other (debugging).

Every realization is reported: one that raises becomes a ``Failure`` (index,
seed, test, stage, error type, message) and the statistics use the others; if
every realization of a test fails, ``run_experiment`` raises.

Snapshots
---------
Only realization 0 records packing snapshots (``TestConfig.snapshots`` of
each test; ``make_tasks`` sets it to 0 for the other realizations, which then
do not pay for them either), so a result holds at most
``isotropic.snapshots + pure_shear.snapshots`` of them whatever the number of
realizations.  As JSON (full float precision, what the service stores) a
snapshot costs about 90 bytes per particle plus 95 per contact, about 0.3 MB
for 1000 disks at p0 = 100 N/m (2.2 contacts per disk); the default 5 + 11 = 16
snapshots are about 5 MB per 1000-disk run (gzip on the wire: about 45%).  If
realization 0 fails a test, that test has no snapshots.
"""
from __future__ import annotations

import math
import multiprocessing
import os
import queue as _queue
import time
import uuid
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Callable, Literal, Optional, Sequence

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from . import __version__
from .config import Material, Numerics, PrepareConfig, TestConfig
from .errors import BiaxdemError, Cancelled, ConfigError, SimulationError
from .fit import FitOptions

__all__ = [
    "ExperimentConfig",
    "RealizationTask",
    "RealizationResult",
    "Failure",
    "EnsembleCurves",
    "ExperimentResult",
    "ProcessExecutor",
    "DaskExecutor",
    "SerialExecutor",
    "realization_seeds",
    "make_tasks",
    "run_realization",
    "run_ensemble",
    "ensemble_curves",
    "run_experiment",
    "TEST_NAMES",
    "STRAIN_NAMES",
]

TEST_NAMES = ("isotropic", "pure_shear")
#: The strain each test is plotted and fitted against (METHOD.md section 5).
STRAIN_NAMES = {"isotropic": "eps_v", "pure_shear": "gamma"}

#: Snapshots of realization 0 in the default experiment (module docstring:
#: about 0.3 MB each for 1000 disks, 5 MB for the 16).
DEFAULT_SNAPSHOTS = {"isotropic": 5, "pure_shear": 11}

#: Cost of a preparation in seconds of simulated test time, for the progress
#: fraction only (measured: 1000 disks prepare in about the wall time of 0.5 s
#: of a strain-controlled test).
_PREPARE_COST = 0.5


class ExperimentConfig(BaseModel):
    """An ensemble experiment: packings, element tests and (optionally) the
    identification of the constitutive model (METHOD.md sections 3, 7).

    Realization r prepares packing r (seed derived from ``seed``, see the
    module docstring) and runs the isotropic test on it if
    r < ``iso_realizations`` and the pure shear if r < ``shear_realizations``.
    ``kind`` selects which tests run: one of them, or both followed by the
    identification and the model prediction.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    kind: Literal["isotropic", "pure_shear", "identification"] = Field(
        "identification",
        description="'isotropic' or 'pure_shear': that ensemble only; 'identification': both ensembles, "
                    "then the parameter identification and the model prediction",
    )
    n_particles: int = Field(1000, ge=2, le=20_000, description="number of disks N per realization")
    iso_realizations: int = Field(
        10, ge=1, le=1000,
        description="realizations of the isotropic compression (the paper: 10); ignored for kind='pure_shear'",
    )
    shear_realizations: int = Field(
        100, ge=1, le=1000,
        description="realizations of the pure shear (the paper: 100); ignored for kind='isotropic'",
    )
    seed: int = Field(
        0, ge=0, le=2**63 - 1,
        description="root seed; realization r uses a seed spawned from it (numpy SeedSequence)",
    )
    p0: float = Field(100.0, gt=0, le=1e9, description="preparation pressure p0 [N/m]")
    material: Material = Field(default_factory=Material, description="particles and contact law (Table 1)")
    numerics: Numerics = Field(default_factory=Numerics, description="time step and neighbour search")
    prepare_mu: Optional[float] = Field(
        None, ge=0, le=10.0,
        description="friction coefficient of the preparation only [-]; default material.mu. 0 prepares "
                    "frictionless (denser) packings that the tests then shear with material.mu",
    )
    isotropic: TestConfig = Field(
        default_factory=lambda: TestConfig(test="isotropic", snapshots=DEFAULT_SNAPSHOTS["isotropic"]),
        description="the isotropic compression test (test must be 'isotropic'); default eps_v to 0.01 in 1 s, "
                    "5 snapshots of realization 0",
    )
    pure_shear: TestConfig = Field(
        default_factory=lambda: TestConfig(test="pure_shear", snapshots=DEFAULT_SNAPSHOTS["pure_shear"]),
        description="the pure shear test (test must be 'pure_shear'); default gamma to 0.1 in 5 s, "
                    "11 snapshots of realization 0",
    )
    fit: FitOptions = Field(default_factory=FitOptions, description="identification windows and choices")

    @model_validator(mode="after")
    def _consistent(self):
        for name in TEST_NAMES:
            test = getattr(self, name)
            if test.test != name:
                raise ValueError(f"{name}.test must be {name!r}, got {test.test!r}")
        try:
            self.numerics.check(self.material)
        except ConfigError as exc:
            raise ValueError(str(exc)) from None
        return self

    @property
    def tests(self) -> tuple[str, ...]:
        """Names of the tests this experiment runs."""
        return TEST_NAMES if self.kind == "identification" else (self.kind,)

    def realizations(self, test: str) -> int:
        """Number of realizations of ``test``."""
        return self.iso_realizations if test == "isotropic" else self.shear_realizations

    @property
    def n_realizations(self) -> int:
        """Number of packings prepared: max over the tests run."""
        return max(self.realizations(name) for name in self.tests)

    @property
    def prepare_material(self) -> Material:
        """The material of the preparation: ``material`` with ``prepare_mu``."""
        if self.prepare_mu is None or self.prepare_mu == self.material.mu:
            return self.material
        return Material(**{**self.material.model_dump(), "mu": self.prepare_mu})

    def prepare_config(self, seed: int) -> PrepareConfig:
        """The preparation of one realization."""
        return PrepareConfig(n_particles=self.n_particles, seed=seed, p0=self.p0,
                             material=self.prepare_material, numerics=self.numerics)


# ----------------------------------------------------------------------------- tasks

def realization_seeds(seed: int, n: int) -> list[int]:
    """Seeds of realizations 0..n-1: SeedSequence(seed).spawn(n), 63 bits each.

    Realization r's seed depends only on ``seed`` and r (not on n).
    """
    children = np.random.SeedSequence(seed).spawn(n)
    return [int(child.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1)) for child in children]


@dataclass(frozen=True)
class RealizationTask:
    """One realization: a preparation and the tests run on that packing.

    Attributes
    ----------
    index : int
        realization number r.
    prepare : PrepareConfig
        with the realization's seed.
    tests : tuple of (name, TestConfig)
    """

    index: int
    prepare: PrepareConfig
    tests: tuple[tuple[str, TestConfig], ...]
    material: Optional[Material] = None  # of the tests, if not that of the preparation

    @property
    def seed(self) -> int:
        return self.prepare.seed

    @property
    def cost(self) -> float:
        """Estimated cost in seconds of simulated test time (progress only)."""
        return _PREPARE_COST + sum(_test_duration(test) for _, test in self.tests)


def _without_snapshots(test: TestConfig) -> TestConfig:
    return test if not test.snapshots else test.model_copy(update={"snapshots": 0})


def _test_duration(test: TestConfig) -> float:
    return float(sum(leg.duration for leg in test.resolved_legs()))


def make_tasks(config: ExperimentConfig) -> list[RealizationTask]:
    """The realizations of an experiment, in order (module docstring: seeds;
    only realization 0 keeps the tests' snapshots)."""
    seeds = realization_seeds(config.seed, config.n_realizations)
    tasks = []
    for r, seed in enumerate(seeds):
        tests = tuple((name, _without_snapshots(getattr(config, name)) if r else getattr(config, name))
                      for name in config.tests if r < config.realizations(name))
        prep = config.prepare_config(seed)
        tasks.append(RealizationTask(index=r, prepare=prep, tests=tests,
                                     material=None if prep.material == config.material else config.material))
    return tasks


@dataclass(frozen=True)
class Failure:
    """A realization (or one test of it) that raised instead of finishing."""

    index: int
    seed: int
    test: str
    stage: str  # "prepare" or the test name
    error_type: str
    message: str

    def to_json(self) -> dict:
        return {"index": self.index, "seed": self.seed, "test": self.test, "stage": self.stage,
                "error_type": self.error_type, "message": self.message}


@dataclass
class RealizationResult:
    """What one realization returns: curves of the tests that finished,
    their snapshots (realization 0 only, ``solver.measure.measure_with_snapshot``
    dicts), failures of those that did not, and the packing's diagnostics."""

    index: int
    seed: int
    curves: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    snapshots: dict[str, list[dict]] = field(default_factory=dict)
    failures: list[Failure] = field(default_factory=list)
    packing: Optional[dict] = None
    wall_seconds: float = 0.0


class _Hooks:
    """Cancel flag and progress channel seen by a running realization."""

    def cancelled(self) -> bool:
        return False

    def report(self, index: int, fraction: float) -> None:
        pass


def run_realization(task: RealizationTask, hooks: Optional[_Hooks] = None) -> RealizationResult:
    """Prepare packing r and run its tests; exceptions become ``Failure`` s.

    ``Cancelled`` propagates (the whole ensemble is being cancelled).  The
    progress reported is the fraction of ``task.cost`` done.
    """
    from .protocols import prepare, run_test

    hooks = hooks if hooks is not None else _Hooks()
    wall = time.perf_counter()
    result = RealizationResult(index=task.index, seed=task.seed)

    def fail(stage: str, tests: Sequence[str], exc: BaseException) -> None:
        for name in tests:
            result.failures.append(Failure(task.index, task.seed, name, stage, type(exc).__name__, str(exc)))

    try:
        packing = prepare(task.prepare, cancel=hooks.cancelled)
    except Cancelled:
        raise
    except Exception as exc:  # a failed realization is data, not a crash of the ensemble
        fail("prepare", [name for name, _ in task.tests], exc)
        result.wall_seconds = time.perf_counter() - wall
        return result
    result.packing = dict(packing.provenance.get("diagnostics", {}))
    if task.material is not None:
        packing.material = task.material
    done = _PREPARE_COST
    hooks.report(task.index, done / task.cost)
    for name, test in task.tests:
        duration = _test_duration(test)
        base = done

        def progress(fraction: float, base=base, duration=duration) -> None:
            hooks.report(task.index, (base + fraction * duration) / task.cost)

        try:
            curves, snapshots = run_test(packing, test, progress=progress, cancel=hooks.cancelled,
                                         return_snapshots=True)
            result.curves[name] = curves
            if snapshots:
                result.snapshots[name] = snapshots
        except Cancelled:
            raise
        except Exception as exc:
            fail(name, [name], exc)
        done += duration
        hooks.report(task.index, done / task.cost)
    result.wall_seconds = time.perf_counter() - wall
    return result


# ----------------------------------------------------------------------------- executors

# set in each local worker process by _init_worker
_WORKER_CHANNEL: dict[str, Any] = {}


def _init_worker(cancel_event, progress_queue) -> None:
    _WORKER_CHANNEL["cancel"] = cancel_event
    _WORKER_CHANNEL["progress"] = progress_queue


class _ProcessHooks(_Hooks):
    """Hooks of a local worker process: the Event and Queue its initializer got."""

    def __init__(self, interval: float = 0.5):
        self.interval = interval
        self._last = 0.0

    def cancelled(self) -> bool:
        event = _WORKER_CHANNEL.get("cancel")
        return event is not None and event.is_set()

    def report(self, index: int, fraction: float) -> None:
        now = time.monotonic()
        channel = _WORKER_CHANNEL.get("progress")
        if channel is not None and (now - self._last >= self.interval or fraction >= 1.0):
            self._last = now
            try:
                channel.put_nowait((index, fraction))
            except Exception:  # progress is best effort
                pass


class _DaskHooks(_Hooks):
    """Hooks of a Dask task: a named ``distributed.Event``, polled at most once
    per ``interval`` seconds (each poll is a round trip to the scheduler)."""

    def __init__(self, event_name: str, interval: float = 1.0):
        self.event_name = event_name
        self.interval = interval
        self._last = 0.0
        self._event = None

    def __getstate__(self):
        return {"event_name": self.event_name, "interval": self.interval}

    def __setstate__(self, state):
        self.__init__(state["event_name"], state["interval"])

    def cancelled(self) -> bool:
        now = time.monotonic()
        if now - self._last < self.interval:
            return False
        self._last = now
        try:
            if self._event is None:
                from distributed import Event

                self._event = Event(self.event_name)
            return bool(self._event.is_set())
        except Exception:  # no scheduler connection: keep running rather than die
            return False


class _CallbackHooks(_Hooks):
    """Hooks of the serial executor: the caller's callables, in process."""

    def __init__(self):
        self.cancel: Optional[Callable[[], bool]] = None
        self.listener: Optional[Callable[[int, float], None]] = None

    def cancelled(self) -> bool:
        return bool(self.cancel is not None and self.cancel())

    def report(self, index: int, fraction: float) -> None:
        if self.listener is not None:
            self.listener(index, fraction)


class SerialExecutor:
    """Runs realizations one by one in this process when their result is asked
    for (progress and cancel are the caller's, polled inside the run)."""

    def __init__(self):
        self._hooks = _CallbackHooks()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def describe(self) -> dict:
        return {"kind": "serial", "workers": 1}

    def bind(self, cancel, listener) -> None:
        self._hooks.cancel = cancel
        self._hooks.listener = listener

    def submit(self, task: RealizationTask) -> "_LazyFuture":
        return _LazyFuture(task, self._hooks)

    def poll_progress(self) -> dict[int, float]:
        return {}

    def stop(self) -> None:
        pass

    def close(self) -> None:
        pass


class _LazyFuture:
    """A future that runs its task on the first ``done()`` (serial executor)."""

    def __init__(self, task, hooks):
        self._task, self._hooks = task, hooks
        self._future: Future = Future()

    def done(self) -> bool:
        if not self._future.done():
            try:
                self._future.set_result(run_realization(self._task, self._hooks))
            except BaseException as exc:  # Cancelled included: the driver re-raises it
                self._future.set_exception(exc)
        return True

    def result(self):
        self.done()
        return self._future.result()

    def cancel(self) -> bool:
        return False


class ProcessExecutor:
    """Local worker processes (``ProcessPoolExecutor``, spawn start method).

    Parameters
    ----------
    workers : int, optional
        number of processes; default ``os.cpu_count()``.
    """

    def __init__(self, workers: Optional[int] = None):
        workers = (os.cpu_count() or 1) if workers is None else int(workers)
        if workers < 1:
            raise ConfigError(f"workers must be >= 1, got {workers}")
        if multiprocessing.current_process().daemon:
            raise ConfigError(
                "this is a daemonic process, which cannot start worker processes: start the process that "
                "runs the experiment with daemon=False, or pass workers=0 (serial) or a dask_address")
        self.workers = workers
        ctx = multiprocessing.get_context("spawn")
        self._cancel = ctx.Event()
        self._progress = ctx.Queue()
        self._pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                                         initargs=(self._cancel, self._progress))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def describe(self) -> dict:
        return {"kind": "processes", "workers": self.workers}

    def bind(self, cancel, listener) -> None:
        """In-process hooks: only the serial executor uses them."""

    def submit(self, task: RealizationTask) -> Future:
        return self._pool.submit(run_realization, task, _ProcessHooks())

    def poll_progress(self) -> dict[int, float]:
        fractions = {}
        while True:
            try:
                index, fraction = self._progress.get_nowait()
            except (_queue.Empty, OSError, EOFError, ValueError):
                return fractions
            fractions[index] = max(fraction, fractions.get(index, 0.0))

    def stop(self) -> None:
        """Ask running realizations to stop (at their next chunk) and drop pending ones."""
        self._cancel.set()

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)
        self.poll_progress()
        self._progress.close()
        self._progress.join_thread()


class DaskExecutor:
    """An existing Dask distributed cluster, reached at its scheduler address.

    The workers must import the same ``solver`` (same version and build) as
    this process.  ``distributed`` is imported only here.

    Parameters
    ----------
    address : str
        scheduler address, e.g. ``tcp://127.0.0.1:8786``.
    """

    def __init__(self, address: str, timeout: float = 30.0):
        try:
            from distributed import Client, Event
        except ImportError as exc:  # optional dependency: the 'dask' extra
            raise ConfigError("dask_address needs the 'distributed' package (pip install biaxdem[dask])") from exc
        self.address = address
        try:
            self._client = Client(address, timeout=timeout, set_as_default=False)
        except Exception as exc:
            raise ConfigError(f"cannot connect to the Dask scheduler at {address!r}: {exc}") from None
        self._event_name = f"biaxdem-cancel-{uuid.uuid4().hex}"
        self._event = Event(self._event_name, client=self._client)
        self._futures: list = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def describe(self) -> dict:
        try:
            n = len(self._client.scheduler_info().get("workers", {}))
        except Exception:
            n = None
        return {"kind": "dask", "address": self.address, "workers": n}

    def bind(self, cancel, listener) -> None:
        """In-process hooks: only the serial executor uses them."""

    def submit(self, task: RealizationTask):
        future = self._client.submit(run_realization, task, _DaskHooks(self._event_name),
                                     pure=False, key=f"biaxdem-realization-{task.index}-{uuid.uuid4().hex}")
        self._futures.append(future)
        return future

    def poll_progress(self) -> dict[int, float]:
        return {}

    def stop(self) -> None:
        self._event.set()
        self._client.cancel(self._futures)

    def close(self) -> None:
        # the event is left set: a task still running sees it at its next poll
        self._client.close()


# ----------------------------------------------------------------------------- the ensemble

def run_ensemble(tasks: Sequence[RealizationTask], executor=None,
                 progress: Optional[Callable[[float], None]] = None,
                 cancel: Optional[Callable[[], bool]] = None,
                 poll_interval: float = 0.1) -> list[RealizationResult]:
    """Run realizations on ``executor`` and return their results in task order.

    Parameters
    ----------
    tasks : sequence of RealizationTask
    executor : ProcessExecutor, DaskExecutor or SerialExecutor, optional
        default ``SerialExecutor()``.  Not closed here.
    progress : callable(fraction) or None
        overall fraction in [0, 1] (weighted by the simulated time of each
        realization), at most every 0.25 s and once at 1.
    cancel : callable() -> bool or None
        polled every ``poll_interval`` seconds (and inside realizations); True
        stops the running realizations, drops the pending ones and raises
        ``Cancelled``.

    Returns
    -------
    list of RealizationResult
        one per task; a future that raised (worker died, ...) becomes a
        result whose failures carry the exception.
    """
    executor = executor if executor is not None else SerialExecutor()
    costs = [task.cost for task in tasks]
    total = sum(costs) or 1.0
    partial = [0.0] * len(tasks)
    last_report = [-math.inf]
    by_index = {task.index: k for k, task in enumerate(tasks)}
    pending = set(range(len(tasks)))

    def report(force: bool = False) -> None:
        if progress is None:
            return
        now = time.monotonic()
        if force or now - last_report[0] >= 0.25:
            last_report[0] = now
            progress(min(1.0, sum(partial) / total))

    def listen(index: int, fraction: float) -> None:
        k = by_index.get(index)
        if k is not None and k in pending:
            partial[k] = max(partial[k], min(fraction, 1.0) * costs[k])
            report()

    executor.bind(cancel, listen)
    futures = [executor.submit(task) for task in tasks]
    results: list[Optional[RealizationResult]] = [None] * len(tasks)
    try:
        while pending:
            if cancel is not None and cancel():
                raise Cancelled(f"ensemble cancelled with {len(pending)} of {len(tasks)} realizations unfinished")
            progressed = False
            for k in sorted(pending):
                if futures[k].done():
                    pending.discard(k)
                    results[k] = _collect(tasks[k], futures[k])
                    partial[k] = costs[k]
                    progressed = True
                    report()
            for index, fraction in executor.poll_progress().items():
                listen(index, fraction)
            if pending and not progressed:
                time.sleep(poll_interval)
    except BaseException:
        executor.stop()
        for future in futures:
            future.cancel()
        raise
    report(force=True)
    return results


def _collect(task: RealizationTask, future) -> RealizationResult:
    try:
        return future.result()
    except Cancelled:
        raise
    except Exception as exc:  # the worker itself failed (killed, unpicklable result, ...)
        result = RealizationResult(index=task.index, seed=task.seed)
        for name, _ in task.tests:
            result.failures.append(Failure(task.index, task.seed, name, "worker", type(exc).__name__, str(exc)))
        return result


@dataclass
class EnsembleCurves:
    """One test's ensemble on the common strain grid.

    Attributes
    ----------
    test : str
        "isotropic" or "pure_shear".
    strain_name : str
        "eps_v" or "gamma": the abscissa.
    realizations : dict of ndarray, shape (R_ok, m)
        every curve of ``CURVE_NAMES`` for each successful realization, rows in
        realization order.
    indices, seeds : list of int, length R_ok
        realization number and seed of each row.
    """

    test: str
    strain_name: str
    realizations: dict[str, np.ndarray]
    indices: list[int]
    seeds: list[int]

    @property
    def n_ok(self) -> int:
        """Number of successful realizations R_ok."""
        return len(self.indices)

    @property
    def strain(self) -> np.ndarray:
        """The common strain grid, shape (m,): the mean over realizations
        (they agree to round-off: strain is prescribed in time)."""
        return self.mean[self.strain_name]

    @property
    def single(self) -> dict[str, np.ndarray]:
        """Curves of the first successful realization."""
        return {name: values[0] for name, values in self.realizations.items()}

    @property
    def mean(self) -> dict[str, np.ndarray]:
        """Mean over realizations of each curve, shape (m,)."""
        return {name: values.mean(axis=0) for name, values in self.realizations.items()}

    @property
    def std(self) -> dict[str, np.ndarray]:
        """Standard deviation over realizations (ddof=1; 0 with one realization)."""
        if self.n_ok < 2:
            return {name: np.zeros(values.shape[1]) for name, values in self.realizations.items()}
        return {name: values.std(axis=0, ddof=1) for name, values in self.realizations.items()}

    def to_json(self, include_realizations: bool = False) -> dict:
        out = {
            "strain_name": self.strain_name,
            "strain": _json_list(self.strain),
            "single": {name: _json_list(v) for name, v in self.single.items()},
            "mean": {name: _json_list(v) for name, v in self.mean.items()},
            "std": {name: _json_list(v) for name, v in self.std.items()},
            "n_ok": self.n_ok,
            "single_index": self.indices[0],
            "indices": list(self.indices),
            "seeds": list(self.seeds),
        }
        if include_realizations:
            out["realizations"] = {name: [_json_list(row) for row in v] for name, v in self.realizations.items()}
        return out


# a strain grid that differs by more than this between realizations is a bug
_GRID_ATOL = 1e-9


def ensemble_curves(test: str, results: Sequence[RealizationResult]) -> Optional[EnsembleCurves]:
    """Stack the successful realizations of ``test``; None if there are none.

    Raises
    ------
    SimulationError
        realizations disagree on the strain grid (different record counts or
        strains), which a common TestConfig cannot produce.
    """
    rows = [r for r in results if test in r.curves]
    if not rows:
        return None
    names = list(rows[0].curves[test])
    stacked = {}
    for name in names:
        arrays = [np.asarray(r.curves[test][name], dtype=np.float64) for r in rows]
        if len({a.shape for a in arrays}) != 1:
            raise SimulationError(f"{test}: realizations recorded different numbers of points "
                                  f"({sorted({a.size for a in arrays})}); they must share one TestConfig")
        stacked[name] = np.vstack(arrays)
    strain_name = STRAIN_NAMES[test]
    for name in ("time", strain_name):
        spread = float(np.max(np.ptp(stacked[name], axis=0))) if len(rows) > 1 else 0.0
        if spread > _GRID_ATOL:
            raise SimulationError(f"{test}: realizations disagree on {name} by {spread:.3g}; the strain grid "
                                  "must be common (same TestConfig and material)")
    return EnsembleCurves(test=test, strain_name=strain_name, realizations=stacked,
                          indices=[r.index for r in rows], seeds=[r.seed for r in rows])


# ----------------------------------------------------------------------------- the experiment

@dataclass
class ExperimentResult:
    """Everything an experiment produced (``to_json`` for storage)."""

    config: ExperimentConfig
    curves: dict[str, EnsembleCurves]
    failures: list[Failure]
    fit: Any = None  # solver.fit.FitResult
    fit_error: Optional[dict] = None
    model: Optional[dict[str, dict[str, np.ndarray]]] = None
    prediction_error: Optional[dict[str, dict]] = None
    provenance: dict = field(default_factory=dict)
    #: per test, the snapshots of realization 0 (module docstring: snapshots)
    snapshots: dict[str, list[dict]] = field(default_factory=dict)

    def to_json(self, include_realizations: bool = False) -> dict:
        """Plain JSON-safe dict (lists, not arrays; non-finite numbers as None).

        Keys: config, curves (per test: strain_name, strain, single, mean,
        std, n_ok, ...; tests not run are None), failures, fit
        (``FitResult.to_dict()`` or None), fit_error, model (per test: the
        strain path and sigma_v, sigma_dev, A, S of the identified model, and
        for pure shear the eq. 21 fit A_over_2B_fit; or None),
        prediction_error, provenance, snapshots (per test: the list of
        realization 0's snapshots, each the ``measure_with_snapshot`` dict as
        lists plus ``realization`` and ``record``, the index into that
        realization's curves; None for a test not run or without snapshots).
        ``include_realizations`` adds every realization's curves (large:
        R x 28 x (n_records + 1) numbers).
        """
        return {
            "config": self.config.model_dump(mode="json"),
            "curves": {name: (self.curves[name].to_json(include_realizations) if name in self.curves else None)
                       for name in TEST_NAMES},
            "failures": [f.to_json() for f in self.failures],
            "fit": self.fit.to_dict() if self.fit is not None else None,
            "fit_error": self.fit_error,
            "model": None if self.model is None else {
                name: {key: _json_list(v) for key, v in curves.items()} for name, curves in self.model.items()},
            "prediction_error": _json_clean(self.prediction_error),
            "provenance": _json_clean(self.provenance),
            "snapshots": {name: (_json_clean(self.snapshots[name]) if self.snapshots.get(name) else None)
                          for name in TEST_NAMES},
        }


def _json_list(values) -> list:
    return [float(x) if math.isfinite(x) else None for x in np.asarray(values, dtype=float).tolist()]


def _json_clean(obj):
    if isinstance(obj, dict):
        return {str(k): _json_clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _json_clean(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def make_executor(workers: Optional[int] = None, dask_address: Optional[str] = None):
    """The executor ``run_experiment`` uses: Dask when an address is given,
    else ``workers`` local processes (default os.cpu_count()); 0 means serial,
    in this process."""
    if dask_address:
        return DaskExecutor(dask_address)
    if workers is not None and int(workers) == 0:
        return SerialExecutor()
    return ProcessExecutor(workers)


def run_experiment(config: ExperimentConfig, workers: Optional[int] = None, dask_address: Optional[str] = None,
                   progress: Optional[Callable[[float], None]] = None,
                   cancel: Optional[Callable[[], bool]] = None) -> ExperimentResult:
    """Run an ensemble experiment (and, for ``kind="identification"``, the
    identification and the model prediction of METHOD.md section 7).

    Parameters
    ----------
    config : ExperimentConfig
    workers : int, optional
        local worker processes (default ``os.cpu_count()``, capped at the
        number of realizations; 0: serial, in this process).  Ignored with
        ``dask_address``.
    dask_address : str, optional
        scheduler address of an existing Dask distributed cluster.
    progress : callable(fraction) or None
        overall fraction in [0, 1]: the ensemble up to 0.95, then the fit.
    cancel : callable() -> bool or None
        polled while running; True raises ``Cancelled``.

    Returns
    -------
    ExperimentResult
        ``fit`` is None and ``fit_error`` says why when the identification
        fails (the curves are kept).

    Raises
    ------
    SimulationError
        every realization of a test failed (the message quotes the first error).
    Cancelled
    """
    if not isinstance(config, ExperimentConfig):
        raise ConfigError(f"config must be an ExperimentConfig, got {type(config).__name__}")
    wall = time.perf_counter()
    tasks = make_tasks(config)
    identification = config.kind == "identification"
    share = 0.95 if identification else 1.0

    def ensemble_progress(fraction: float) -> None:
        if progress is not None:
            progress(share * fraction)

    if workers is not None and not dask_address and int(workers) > 0:
        workers = min(int(workers), len(tasks))
    elif workers is None and not dask_address:
        workers = min(os.cpu_count() or 1, len(tasks))
    with make_executor(workers, dask_address) as executor:
        described = executor.describe()
        results = run_ensemble(tasks, executor, progress=ensemble_progress, cancel=cancel)

    failures = [f for r in results for f in r.failures]
    curves = {}
    for name in config.tests:
        ens = ensemble_curves(name, results)
        if ens is None:
            first = next(f for f in failures if f.test == name)
            raise SimulationError(
                f"all {config.realizations(name)} {name} realizations failed; the first (realization "
                f"{first.index}, seed {first.seed}, in {first.stage}): {first.error_type}: {first.message}")
        curves[name] = ens

    snapshots = {name: [dict(snap, realization=r.index) for snap in r.snapshots[name]]
                 for r in results if r.index == 0 for name in r.snapshots}
    result = ExperimentResult(config=config, curves=curves, failures=failures, snapshots=snapshots)
    if identification:
        if cancel is not None and cancel():
            raise Cancelled("cancelled before the identification")
        _identify(result)
    result.provenance = {
        "biaxdem_version": __version__,
        "seeds": {"root": config.seed, "realizations": [task.seed for task in tasks]},
        "wall_seconds": time.perf_counter() - wall,
        "executor": described,
        "realizations": [{"index": r.index, "seed": r.seed, "wall_seconds": r.wall_seconds,
                          "packing": r.packing, "tests": sorted(r.curves)} for r in results],
    }
    if progress is not None:
        progress(1.0)
    return result


def _identify(result: ExperimentResult) -> None:
    """Fit the model to the ensembles, then integrate it along the simulated
    mean strain paths from the simulated initial mean stresses."""
    from .fit import IsotropicData, PureShearData, identify, predict, prediction_error
    from .model import anisotropy_closed_form

    iso, shear = result.curves["isotropic"], result.curves["pure_shear"]
    iso_data = IsotropicData(eps_v=iso.strain, sigma_v=iso.realizations["sigma_v"],
                             sigma_dev=iso.realizations["sigma_dev"])
    shear_data = PureShearData(gamma=shear.strain, sigma_v=shear.realizations["sigma_v"],
                               sigma_dev=shear.realizations["sigma_dev"],
                               A_over_2B=shear.realizations["A_over_2B"], B_c=shear.realizations["B_c"])
    try:
        fit = identify(iso_data, shear_data, result.config.fit)
    except BiaxdemError as exc:
        result.fit_error = {"error_type": type(exc).__name__, "message": str(exc)}
        return
    result.fit = fit
    model, errors = {}, {}
    for name, ens in (("isotropic", iso), ("pure_shear", shear)):
        strain = ens.strain
        zeros = np.zeros_like(strain)
        eps_v, gamma = (strain, zeros) if name == "isotropic" else (zeros, strain)
        mean = ens.mean
        try:
            pred = predict(fit, gamma=gamma, eps_v=eps_v, sigma_v0=float(mean["sigma_v"][0]),
                           sigma_dev0=float(mean["sigma_dev"][0]))
        except (BiaxdemError, ValueError) as exc:
            errors[name] = {"error_type": type(exc).__name__, "message": str(exc)}
            continue
        curves = {ens.strain_name: strain, **{key: pred[key] for key in ("sigma_v", "sigma_dev", "A", "S")}}
        if name == "pure_shear":
            curves["A_over_2B_fit"] = anisotropy_closed_form(strain - strain[0], fit.a_max,
                                                             fit.beta_a.value, fit.a0)
        model[name] = curves
        errors[name] = prediction_error(pred, mean["sigma_v"], mean["sigma_dev"])
    result.model = model
    result.prediction_error = errors
