"""The run loop: a strain path drives the box through the compiled kernel in
chunks; measurements are recorded on a fixed step schedule.

``Simulation.run`` is, in pseudocode::

    if nothing recorded yet: kernel.ready(); record()       # the record at step 0
    while leg_index < len(legs):
        control = _control(leg_index)       # one BoxControl per leg, per axis: strain
                                            # (docs/physics.md eq. (8b)), stress
                                            # (eqs. (7)-(8)) or fixed
        while steps_done < leg_ends[leg_index]:
            chunk = min(chunk_steps, next_record - steps_done,
                        leg_ends[leg_index] - steps_done)
            kernel.advance(chunk, control)  # GIL released for the whole chunk
            if steps_done == next_record:
                record()                    # measure_with_snapshot(state, ...)
            progress(steps_done / total_steps)
            if cancel(): raise Cancelled
            if stop_after_step reached at a record: return curves()
        leg_index += 1
    return curves()

Records fall on global step indices fixed by the path alone, and the kernel's
result does not depend on how the steps are chunked, so a run stopped at any
record and resumed from its checkpoint is bit-identical to an uninterrupted
one.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from .config import StrainLeg, TestConfig, default_box_mass, leg_steps
from .errors import Cancelled, PackingFileError
from .kernels import BoxControl, Kernel
from .measure import CURVE_NAMES, measure_with_snapshot
from .state import B_LXDOT, B_LYDOT, Packing, State, load_packing

__all__ = ["Simulation", "Curves"]

Curves = dict  # name -> ndarray, keys CURVE_NAMES


class Simulation:
    """A strain-path run from a packing.

    Parameters
    ----------
    packing : Packing
        copied; the caller's packing is not modified.
    test : TestConfig
    progress : callable(fraction) or None
    cancel : callable() -> bool or None
        polled after every chunk; True raises ``Cancelled``.
    """

    def __init__(self, packing: Packing, test: TestConfig,
                 progress: Optional[Callable[[float], None]] = None,
                 cancel: Optional[Callable[[], bool]] = None):
        self._setup(packing.copy(), test, progress, cancel)
        self.start_step = self.state.step
        self.L0 = (self.state.Lx, self.state.Ly)
        self.leg_index = 0
        self.leg_eps0 = None  # strains at the start of the current leg
        self.records: list[dict] = []
        self.snapshots: list[dict] = []
        self.state.box[B_LXDOT] = 0.0
        self.state.box[B_LYDOT] = 0.0

    def _setup(self, packing: Packing, test: TestConfig, progress, cancel) -> None:
        """What a new run and a resumed one share: state, kernel, schedule."""
        self.packing = packing
        self.test = test
        self.legs: list[StrainLeg] = test.resolved_legs()
        self.state: State = packing.state
        self.kernel = Kernel(self.state, packing.material, packing.numerics)
        self.dt = self.kernel.dt
        self.progress = progress
        self.cancel = cancel
        self._schedule()

    # -- schedule ------------------------------------------------------------
    def _schedule(self) -> None:
        """Leg ends and record points, in steps from the test start."""
        self.leg_ends = np.cumsum(leg_steps(self.legs, self.dt)).tolist()
        total = self.leg_ends[-1]
        n = min(self.test.n_records, total)
        self.record_steps = sorted(set(int(round(i * total / n)) for i in range(n + 1)))
        k = self.test.snapshots
        last = len(self.record_steps) - 1
        # k snapshots evenly spaced over the records, first and last included (k = 1: the last)
        self.snapshot_records = sorted(set(int(round(i * last / (k - 1))) for i in range(k))) if k > 1 else [last] * k

    @property
    def total_steps(self) -> int:
        return self.leg_ends[-1]

    @property
    def steps_done(self) -> int:
        return self.state.step - self.start_step

    @property
    def finished(self) -> bool:
        return self.steps_done >= self.total_steps and len(self.records) == len(self.record_steps)

    def _control(self, leg_index: int) -> BoxControl:
        leg = self.legs[leg_index]
        start = self.start_step + (self.leg_ends[leg_index - 1] if leg_index else 0)
        if self.leg_eps0 is None:
            self.leg_eps0 = [-math.log(self.state.Lx / self.L0[0]), -math.log(self.state.Ly / self.L0[1])]
        control = BoxControl()
        for axis, name in enumerate(("xx", "yy")):
            deps = getattr(leg, f"d_eps_{name}")
            target = getattr(leg, f"sigma_{name}")
            if deps is not None:
                # the leg lasts a whole number of steps: its profile ends exactly at its last step
                duration = (self.leg_ends[leg_index] - (self.leg_ends[leg_index - 1] if leg_index else 0)) * self.dt
                control.strain(axis, self.L0[axis], self.leg_eps0[axis], deps, start * self.dt,
                               duration, leg.profile)
            elif target is not None:
                box_mass = self.test.box_mass
                if box_mass is None:
                    box_mass = default_box_mass(float(self.state.mass.sum()), self.state.n)
                control.stress(axis, target, box_mass, self.test.gamma_L)
            else:
                control.fixed(axis)
        return control

    # -- the loop --------------------------------------------------------------
    def run(self, stop_after_step: Optional[int] = None) -> Curves:
        """Run to the end of the path (or until ``stop_after_step`` steps of the
        test are done, at a record point) and return the curves so far."""
        chunk_steps = self.packing.numerics.chunk_steps
        if not self.records and self.steps_done == 0:
            self.kernel.ready()
            self._record()
        while self.leg_index < len(self.legs):
            control = self._control(self.leg_index)
            leg_end = self.leg_ends[self.leg_index]
            while self.steps_done < leg_end:
                nxt = next(r for r in self.record_steps if r > self.steps_done)
                chunk = min(chunk_steps, nxt - self.steps_done, leg_end - self.steps_done)
                self.kernel.advance(chunk, control)
                if self.steps_done == nxt:
                    self._record()
                if self.progress is not None:
                    self.progress(self.steps_done / self.total_steps)
                if self.cancel is not None and self.cancel():
                    raise Cancelled(f"cancelled at step {self.steps_done} of {self.total_steps}")
                if stop_after_step is not None and self.steps_done >= stop_after_step \
                        and self.steps_done == self.record_steps[len(self.records) - 1]:
                    return self.curves()
            self.leg_index += 1
            self.leg_eps0 = None
        return self.curves()

    def _record(self) -> None:
        t = self.steps_done * self.dt
        take = len(self.records) in self.snapshot_records
        values, snap = measure_with_snapshot(self.state, self.packing.material, self.L0, t, snapshot=take)
        self.records.append(values)
        if take:
            snap["record"] = len(self.records) - 1
            self.snapshots.append(snap)

    def curves(self) -> Curves:
        """Recorded curves as float64 arrays keyed by ``CURVE_NAMES``."""
        # records of a checkpoint from before friction lack the frictional curves (zero there)
        return {name: np.array([r.get(name, 0.0) for r in self.records], dtype=np.float64) for name in CURVE_NAMES}

    # -- checkpoint ------------------------------------------------------------
    def save(self, path) -> Path:
        """Checkpoint: state, schedule position and records, in one .npz."""
        path = Path(path)
        self.packing.provenance = dict(self.packing.provenance)
        self.packing.provenance["checkpoint"] = {
            "test": self.test.model_dump(mode="json"),
            "start_step": self.start_step,
            "L0": list(self.L0),
            "leg_index": self.leg_index,
            "leg_eps0": self.leg_eps0,
            "records": self.records,
            "snapshots": [{k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in snap.items()}
                          for snap in self.snapshots],
        }
        return self.packing.save(path)

    @classmethod
    def load(cls, path, progress=None, cancel=None) -> "Simulation":
        """Resume a checkpoint written by ``save``."""
        packing = load_packing(path)
        ck = packing.provenance.get("checkpoint")
        if ck is None:
            raise PackingFileError(f"{str(path)!r} is a packing, not a run checkpoint")
        sim = cls.__new__(cls)
        sim._setup(packing, TestConfig(**ck["test"]), progress, cancel)
        sim.start_step = int(ck["start_step"])
        sim.L0 = tuple(ck["L0"])
        sim.leg_index = int(ck["leg_index"])
        sim.leg_eps0 = ck["leg_eps0"]
        sim.records = list(ck["records"])
        sim.snapshots = [{k: (np.asarray(v) if isinstance(v, list) else v) for k, v in snap.items()}
                         for snap in ck.get("snapshots", [])]
        return sim
