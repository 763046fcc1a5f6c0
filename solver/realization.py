"""One realization's task and result: the unit that ensembles
(``solver.ensemble``), the realization store (``solver.resume``) and the
executors (``solver.executors``) share.

One job: say what one realization is (``RealizationTask``: a preparation and
the tests run on that packing), what it gives back (``RealizationResult``:
curves, snapshots, the packing's diagnostics) and how a part of it that
raised is reported (``Failure``), with no dependency on how or where it runs.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from .config import Material, PrepareConfig, TestConfig

__all__ = ["RealizationTask", "RealizationResult", "Failure", "PREPARE_COST", "simulated_duration"]

#: Cost of a preparation in seconds of simulated test time, for the progress
#: fraction only (measured: 1000 disks prepare in about the wall time of 0.5 s
#: of a strain-controlled test).
PREPARE_COST = 0.5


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
        return PREPARE_COST + sum(simulated_duration(test) for _, test in self.tests)


def simulated_duration(test: TestConfig) -> float:
    """Simulated time of ``test`` [s]: the sum of its legs' durations."""
    return float(sum(leg.duration for leg in test.resolved_legs()))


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
    #: loaded from a ``solver.resume.RealizationStore`` instead of computed
    resumed: bool = False
