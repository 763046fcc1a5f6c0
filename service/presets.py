"""Presets of the run form with their expected cost on this server.

One job: three experiments a newcomer can start from (``quick``: the
``biaxdem reproduce --quick`` experiment, about half a minute on 2 cores;
``standard``: 1000 disks, 4 + 20 realizations, a few minutes; ``paper``: the
defaults, the paper's full experiment) and, for each, the estimated work
and wall time:

* work: particle-steps of the tests and validation paths
  (``service.limits.particle_steps``) plus the preparations, counted as
  ``solver.ensemble``'s progress does (each worth 0.5 s of test time);
* rate: particle-steps per second of this machine's kernel, measured once
  per server process by a short pure-shear benchmark (``solver.bench``,
  500 disks, about a second with its preparation) on first request;
* wall time: work / (rate x the workers a run uses here: ``workers_per_run``
  or one per core, at most the number of realizations), an estimate that
  leaves out the fit's bootstrap and Python's share (both small beside the
  kernel for these sizes).

Whether a preset fits this service's caps is stated (``fits``, with the
errors), so the page does not offer what would be refused.
"""
from __future__ import annotations

import os
import platform
import threading
from typing import Optional

from solver.config import DEFAULT_SNAPSHOTS, QUICK, ExperimentConfig, experiment_config
from solver.present import duration, number

from .limits import cap_errors, particle_steps
from .settings import Settings

__all__ = ["PRESETS", "measured_rate", "estimate", "presets"]

#: name -> (description, the experiment: solver.config.experiment_config's arguments)
PRESETS = {
    "quick": (f"quick look: {QUICK['n_particles']} disks, {QUICK['iso_realizations']} + "
              f"{QUICK['shear_realizations']} realizations, tests at twice the rate (biaxdem reproduce --quick)",
              {"quick": True}),
    "standard": ("standard: 1000 disks, 4 + 20 realizations, the paper's tests",
                 {"n_particles": 1000, "iso_realizations": 4, "shear_realizations": 20}),
    "paper": ("the paper's full experiment: 1000 disks, 10 + 100 realizations", {}),
}
#: preparation cost in seconds of simulated test time (as solver.ensemble counts progress)
_PREPARE_SECONDS = 0.5
_BENCH = {"particles": 500, "steps": 4000}

_rate_lock = threading.Lock()
_rate: Optional[dict] = None


def _cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as info:
            for line in info:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def measured_rate() -> dict:
    """This machine's kernel rate (particle-steps per second of one core),
    measured once per process (module docstring)."""
    global _rate
    with _rate_lock:
        if _rate is None:
            from solver.bench import run_bench

            bench = run_bench(particles=_BENCH["particles"], steps=_BENCH["steps"])
            _rate = {"particle_steps_per_second": bench["particle_steps_per_s"], "cpu": _cpu_name(),
                     "cores": os.cpu_count() or 1,
                     "how": f"pure shear of {bench['particles']} disks for {bench['steps']} steps, measured at the "
                            "first request to this server"}
        return dict(_rate)


def estimate(config: ExperimentConfig, settings: Settings, rate: dict) -> dict:
    """Work and expected wall time of ``config`` on this server."""
    dt = config.numerics.time_step(config.material)
    preparations = config.n_particles * config.n_realizations * _PREPARE_SECONDS / dt
    work = particle_steps(config) + preparations
    cores = rate["cores"]
    workers = settings.workers_per_run if settings.workers_per_run is not None else cores
    parallel = max(1, min(max(workers, 1), cores, config.n_realizations))
    seconds = work / (rate["particle_steps_per_second"] * parallel)
    return {"particle_steps": work, "workers": parallel, "seconds": seconds,
            "text": f"about {duration(seconds)} on {parallel} worker{'s' if parallel > 1 else ''} "
                    f"({number(work, 2)} particle-steps)"}


def presets(settings: Settings) -> dict:
    """The presets with their configs, costs and whether they fit the caps."""
    rate = measured_rate()
    out = {}
    for name, (description, fields) in PRESETS.items():
        config = experiment_config(**fields)
        # the page's packing view wants the default snapshots, which the quick experiment leaves out
        config = config.model_copy(update={test: getattr(config, test).model_copy(
            update={"snapshots": DEFAULT_SNAPSHOTS[test]}) for test in DEFAULT_SNAPSHOTS})
        errors = cap_errors(config, settings)
        out[name] = {"description": description, "config": config.model_dump(mode="json"),
                     "estimate": estimate(config, settings, rate), "fits": not errors,
                     "cap_errors": [e.get("msg", "") for e in errors]}
    return {"presets": out, "rate": rate}
