"""Ensembles of realizations with independent seeds (docs/physics.md section 9).

One job: turn an ``ExperimentConfig`` into realization tasks (seeds, the
packing each prepares, the tests it runs), run them on an executor
(``solver.executors``), and bring their curves back on the common strain grid
as single realization, mean and standard deviation (``EnsembleCurves``).
The identification built on the ensembles is ``solver.experiment``.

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

Failures
--------
Every realization is reported: one that raises becomes a ``Failure``
(``solver.realization``: index, seed, test, stage, error type, message) and
the statistics use the others.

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

Resume
------
``run_ensemble(..., store=)`` keeps each finished realization in a
``solver.resume.RealizationStore`` and loads those already there instead of
running them again; realizations being deterministic for their task, the
ensemble is the same whether it ran at once or was interrupted and resumed.
"""
from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass
from typing import Callable, Optional, Sequence

import numpy as np

from .config import STRAIN_NAMES, ExperimentConfig, TestConfig
from .errors import Cancelled, SimulationError
from .executors import Hooks, SerialExecutor
from .jsonio import clean
from .protocols import prepare, run_test
from .realization import PREPARE_COST, Failure, RealizationResult, RealizationTask, simulated_duration
from .resume import as_store

__all__ = [
    "EnsembleCurves",
    "realization_seeds",
    "make_tasks",
    "run_realization",
    "run_ensemble",
    "ensemble_curves",
]

def realization_seeds(seed: int, n: int) -> list[int]:
    """Seeds of realizations 0..n-1: SeedSequence(seed).spawn(n), 63 bits each.

    Realization r's seed depends only on ``seed`` and r (not on n).
    """
    children = np.random.SeedSequence(seed).spawn(n)
    return [int(child.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1)) for child in children]


def _without_snapshots(test: TestConfig) -> TestConfig:
    return test if not test.snapshots else test.model_copy(update={"snapshots": 0})


def make_tasks(config: ExperimentConfig) -> list[RealizationTask]:
    """The realizations of an experiment, in order (module docstring: seeds;
    only realization 0 keeps the tests' snapshots)."""
    seeds = realization_seeds(config.seed, config.n_realizations)
    tasks = []
    for r, seed in enumerate(seeds):
        tests = tuple((name, _without_snapshots(config.test_config(name)) if r else config.test_config(name))
                      for name in config.tests if r < config.realizations(name))
        prep = config.prepare_config(seed)
        tasks.append(RealizationTask(index=r, prepare=prep, tests=tests,
                                     material=None if prep.material == config.material else config.material))
    return tasks


def run_realization(task: RealizationTask, hooks: Optional[Hooks] = None) -> RealizationResult:
    """Prepare packing r and run its tests; exceptions become ``Failure`` s.

    ``Cancelled`` propagates (the whole ensemble is being cancelled).  The
    progress reported is the fraction of ``task.cost`` done.
    """
    hooks = hooks if hooks is not None else Hooks()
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
    done = PREPARE_COST
    hooks.report(task.index, done / task.cost)
    for name, test in task.tests:
        duration = simulated_duration(test)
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


def run_ensemble(tasks: Sequence[RealizationTask], executor=None,
                 progress: Optional[Callable[[float], None]] = None,
                 cancel: Optional[Callable[[], bool]] = None,
                 poll_interval: float = 0.1, store=None,
                 stage: Optional[Callable[[str], None]] = None) -> list[RealizationResult]:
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
    store : solver.resume.RealizationStore, directory path or None
        finished realizations: those already in it are loaded instead of
        submitted (``resumed`` is True on their results), and each one that
        finishes here is saved in it as soon as it is collected, so that an
        interrupted ensemble resumes with only the rest (``solver.resume``).
    stage : callable(text) or None
        with each progress report, what is running in words
        (``describe_stage``: realizations done, and what each running one
        is doing: preparing, a test or a validation path).

    Returns
    -------
    list of RealizationResult
        one per task; a future that raised (worker died, ...) becomes a
        result whose failures carry the exception (never stored).
    """
    executor = executor if executor is not None else SerialExecutor()
    store = as_store(store)
    costs = [task.cost for task in tasks]
    total = sum(costs) or 1.0
    partial = [0.0] * len(tasks)
    last_report = [-math.inf]
    by_index = {task.index: k for k, task in enumerate(tasks)}
    pending = set(range(len(tasks)))

    def report(force: bool = False) -> None:
        if progress is None and stage is None:
            return
        now = time.monotonic()
        if force or now - last_report[0] >= 0.25:
            last_report[0] = now
            if progress is not None:
                progress(min(1.0, sum(partial) / total))
            if stage is not None:
                stage(describe_stage(tasks, partial, costs, pending))

    def listen(index: int, fraction: float) -> None:
        k = by_index.get(index)
        if k is not None and k in pending:
            partial[k] = max(partial[k], min(fraction, 1.0) * costs[k])
            report()

    executor.bind(cancel, listen)
    results: list[Optional[RealizationResult]] = [None] * len(tasks)
    futures: list = [None] * len(tasks)
    for k, task in enumerate(tasks):
        results[k] = store.load(task) if store is not None else None
        if results[k] is not None:
            pending.discard(k)
            partial[k] = costs[k]
    for k in sorted(pending):
        futures[k] = executor.submit(run_realization, tasks[k])
    try:
        while pending:
            if cancel is not None and cancel():
                raise Cancelled(f"ensemble cancelled with {len(pending)} of {len(tasks)} realizations unfinished")
            progressed = False
            for k in sorted(pending):
                if futures[k].done():
                    pending.discard(k)
                    results[k] = _collect(tasks[k], futures[k])
                    if store is not None and not any(f.stage == "worker" for f in results[k].failures):
                        try:
                            store.save(tasks[k], results[k])
                        except OSError:  # the store only saves work: without it the run goes on
                            pass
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
            if future is not None:
                future.cancel()
        raise
    report(force=True)
    return results


_STAGE_WORDS = {"isotropic": "isotropic compression", "pure_shear": "pure shear"}


def describe_stage(tasks: Sequence[RealizationTask], partial: Sequence[float], costs: Sequence[float],
                   pending) -> str:
    """What an ensemble is doing, in words: "3 of 10 realizations done;
    running: realization 3 (pure shear), realization 4 (preparing)".  A
    running realization's step is read from its progress (the fraction of
    its cost: the preparation, then each test in order)."""
    running = []
    for k in sorted(pending):
        done = partial[k]
        if done <= 0.0:
            continue
        edge, step = PREPARE_COST, "preparing"
        if done >= edge:
            for name, test in tasks[k].tests:
                step = _STAGE_WORDS.get(name, f"validation path {name}")
                edge += simulated_duration(test)
                if done < edge:
                    break
        running.append(f"realization {tasks[k].index} ({step})")
    finished = len(tasks) - len(pending)
    text = f"{finished} of {len(tasks)} realizations done"
    return text + (f"; running: {', '.join(running[:4])}" + (" ..." if len(running) > 4 else "") if running else "")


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
        (they agree to round-off: strain is prescribed in time); ``mean`` of
        that one curve, without reducing the others (a fit asks for it at every
        evaluation)."""
        return _skipping_nan(np.mean, np.nanmean, self.realizations[self.strain_name], self.strain_name)

    @property
    def single(self) -> dict[str, np.ndarray]:
        """Curves of the first successful realization."""
        return {name: values[0] for name, values in self.realizations.items()}

    @property
    def mean(self) -> dict[str, np.ndarray]:
        """Mean over realizations of each curve, shape (m,).  A NaN (a
        quantity a realization does not have at that point, such as the
        coordination of an empty non-rattler backbone) is skipped, not
        averaged as 0; a point where no realization has a value is NaN."""
        return {name: _skipping_nan(np.mean, np.nanmean, values, name) for name, values in self.realizations.items()}

    @property
    def std(self) -> dict[str, np.ndarray]:
        """Standard deviation over realizations (ddof=1; 0 with one
        realization), NaNs skipped as in ``mean`` (NaN with fewer than two values)."""
        if self.n_ok < 2:
            return {name: np.zeros(values.shape[1]) for name, values in self.realizations.items()}
        return {name: _skipping_nan(lambda v, axis: v.std(axis=axis, ddof=1),
                                    lambda v, axis: np.nanstd(v, axis=axis, ddof=1), values, name)
                for name, values in self.realizations.items()}

    def to_json(self, include_realizations: bool = False) -> dict:
        out = {
            "strain_name": self.strain_name,
            "strain": clean(self.strain),
            "single": clean(self.single),
            "mean": clean(self.mean),
            "std": clean(self.std),
            "n_ok": self.n_ok,
            "single_index": self.indices[0],
            "indices": list(self.indices),
            "seeds": list(self.seeds),
        }
        if include_realizations:
            out["realizations"] = clean(self.realizations)
        return out


#: curves whose NaN means "no value here" (an empty non-rattler backbone has no
#: coordination), skipped by ensemble means; a NaN anywhere else is a fault
#: and stays visible
ABSENT_AS_NAN = frozenset({"coordination_nonrattler"})


def _skipping_nan(plain, skipping, values: np.ndarray, name: str) -> np.ndarray:
    """``plain(values, axis=0)``, or for a curve of ``ABSENT_AS_NAN`` with
    NaNs ``skipping`` (numpy's nan-function), without its all-NaN warning:
    curves without NaNs are reduced exactly as before."""
    if name not in ABSENT_AS_NAN or not np.isnan(values).any():
        return plain(values, axis=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return skipping(values, axis=0)


# a strain grid that differs by more than this between realizations is a bug
_GRID_ATOL = 1e-9


def ensemble_curves(test: str, results: Sequence[RealizationResult],
                    strain_name: Optional[str] = None) -> Optional[EnsembleCurves]:
    """Stack the successful realizations of ``test``; None if there are none.

    ``strain_name`` is the abscissa (default ``STRAIN_NAMES[test]``); for
    ``"path_strain"`` the arc length sum sqrt(d eps_v^2 + d gamma^2) of each
    realization's path is added to its curves.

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
    strain_name = strain_name or STRAIN_NAMES[test]
    if strain_name == "path_strain":
        step = np.hypot(np.diff(stacked["eps_v"], axis=1), np.diff(stacked["gamma"], axis=1))
        stacked["path_strain"] = np.concatenate((np.zeros((len(rows), 1)), np.cumsum(step, axis=1)), axis=1)
    for name in ("time", strain_name):
        spread = float(np.max(np.ptp(stacked[name], axis=0))) if len(rows) > 1 else 0.0
        if spread > _GRID_ATOL:
            raise SimulationError(f"{test}: realizations disagree on {name} by {spread:.3g}; the strain grid "
                                  "must be common (same TestConfig and material)")
    return EnsembleCurves(test=test, strain_name=strain_name, realizations=stacked,
                          indices=[r.index for r in rows], seeds=[r.seed for r in rows])
