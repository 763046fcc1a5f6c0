"""Where realizations run: in this process, in local worker processes, or
on a Dask scheduler.

One job: run ``fn(task, hooks)`` calls and hand back futures (``done()``,
``result()``, ``cancel()``), with a cancel flag and a progress channel that
reach the running task through its ``Hooks``.  Executors know nothing of what a
task is (``solver.ensemble`` submits realizations; a study submits the
realizations of many experiments to one executor).

Executors
---------
* ``ProcessExecutor(workers)``: local worker processes
  (``concurrent.futures.ProcessPoolExecutor``, spawn start method, so it is
  safe from a threaded parent); the cancel flag and intra-realization progress
  travel through a multiprocessing Event and Queue handed to each worker.
* ``DaskExecutor(address)``: an existing Dask distributed scheduler
  (``distributed.Client(address)``, imported lazily); cancel goes through a
  ``distributed.Event`` polled by the tasks at most once a second, and progress
  is counted per finished realization.
* ``SerialExecutor()``: in this process, one after the other (debugging).
"""
from __future__ import annotations

import multiprocessing
import os
import queue as _queue
import time
import uuid
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any, Callable, Optional

from .errors import ConfigError

__all__ = ["Hooks", "SerialExecutor", "ProcessExecutor", "DaskExecutor", "make_executor"]


class Hooks:
    """Cancel flag and progress channel seen by a running task (the base:
    never cancelled, progress dropped)."""

    def cancelled(self) -> bool:
        return False

    def report(self, index: int, fraction: float) -> None:
        pass


# set in each local worker process by _init_worker
_WORKER_CHANNEL: dict[str, Any] = {}


def _init_worker(cancel_event, progress_queue) -> None:
    _WORKER_CHANNEL["cancel"] = cancel_event
    _WORKER_CHANNEL["progress"] = progress_queue


class _ProcessHooks(Hooks):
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


class _DaskHooks(Hooks):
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
                from distributed import Event  # deferred: the optional 'dask' extra, 1-4 s to import

                self._event = Event(self.event_name)
            return bool(self._event.is_set())
        except Exception:  # no scheduler connection: keep running rather than die
            return False


class _CallbackHooks(Hooks):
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

    def submit(self, fn: Callable, task) -> "_LazyFuture":
        return _LazyFuture(fn, task, self._hooks)

    def poll_progress(self) -> dict[int, float]:
        return {}

    def stop(self) -> None:
        pass

    def close(self) -> None:
        pass


class _LazyFuture:
    """A future that runs its task on the first ``done()`` (serial executor)."""

    def __init__(self, fn, task, hooks):
        self._fn, self._task, self._hooks = fn, task, hooks
        self._future: Future = Future()

    def done(self) -> bool:
        if not self._future.done():
            try:
                self._future.set_result(self._fn(self._task, self._hooks))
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

    def submit(self, fn: Callable, task) -> Future:
        return self._pool.submit(fn, task, _ProcessHooks())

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
            from distributed import Client, Event  # deferred: the optional 'dask' extra, 1-4 s to import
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

    def submit(self, fn: Callable, task):
        future = self._client.submit(fn, task, _DaskHooks(self._event_name), pure=False,
                                     key=f"biaxdem-{getattr(task, 'index', 'task')}-{uuid.uuid4().hex}")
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


def make_executor(workers: Optional[int] = None, dask_address: Optional[str] = None):
    """The executor ``run_experiment`` uses: Dask when an address is given,
    else ``workers`` local processes (default os.cpu_count()); 0 means serial,
    in this process."""
    if dask_address:
        return DaskExecutor(dask_address)
    if workers is not None and int(workers) == 0:
        return SerialExecutor()
    return ProcessExecutor(workers)
