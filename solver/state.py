"""Particle arrays and box: the simulation state, and its save/load.

Arrays are float64 (int32/int64 for indices), C-contiguous.  Particles are
reordered by cell at every neighbour-list build (for memory locality);
``ids`` carries each particle's original index, so ``state.by_id(arr)``
returns per-particle data in the original order.

A ``Packing`` is a state together with the material, numerics and the
provenance (preparation config, seed, version, diagnostics) that produced it;
it saves to a single ``.npz`` file.
"""
from __future__ import annotations

import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .config import Material, Numerics
from .errors import PackingFileError
from .jsonio import write_bytes_atomic

__all__ = ["State", "Packing", "load_packing", "FORMAT_VERSION"]

#: Version 2 (frictional disks) adds ``omega``, ``alpha``, ``pair_xi``,
#: ``pair_slip`` and the counter I_STASHED; version-1 files still load, as
#: frictionless states without rotation or spring history.
FORMAT_VERSION = 2
READABLE_VERSIONS = (1, 2)

# the box-vector and counter layouts: the kernel's own definition (solver/_core.pxd)
from ._core import (B_LX, B_LXDOT, B_LY, B_LY_BUILD, B_LX_BUILD, B_LYDOT, B_NSIZE, B_SXX,  # noqa: F401
                    B_SYY, I_FAIL_INDEX, I_FAIL_STEP, I_FORCES_READY, I_NPAIRS, I_NSIZE, I_PENDING,
                    I_REBUILDS, I_STASHED, I_STEP)

_ARRAYS = ("pos", "vel", "acc", "ref", "radius", "invm", "ids",
           "pair_i", "pair_j", "pair_shift", "pair_start", "box", "count",
           "omega", "alpha", "pair_xi", "pair_slip")
#: per-pair arrays, parallel to the half list (capacity long, npairs valid)
_PAIR_ARRAYS = ("pair_i", "pair_j", "pair_shift", "pair_xi", "pair_slip")
#: arrays added by format version 2, absent from version-1 files
_V2_ARRAYS = ("omega", "alpha", "pair_xi", "pair_slip")


@dataclass
class State:
    """The dynamical state.

    Attributes
    ----------
    pos : ndarray, shape (n, 2), float64 [m]
        positions (unwrapped between neighbour-list builds).
    vel : ndarray, shape (n, 2), float64 [m/s]
        velocities relative to the affine flow of the box.
    acc : ndarray, shape (n, 2), float64 [m/s^2]
        accelerations of the last force evaluation (for velocity Verlet).
    ref : ndarray, shape (n, 2), float64 [m]
        positions at the last list build, advected affinely (displacement test).
    radius, invm : ndarray, shape (n,), float64 [m], [1/kg]
    ids : ndarray, shape (n,), int64
        original particle index.
    pair_i, pair_j : ndarray, shape (capacity,), int32
        half neighbour list; the first ``npairs`` entries are valid.
    pair_shift : ndarray, shape (capacity, 2), int8
        periodic image of each pair: l = x_i - x_j + shift * L.
    pair_start : ndarray, shape (n + 1,), int32
        the list grouped by i (CSR): pairs of i are pair_start[i]:pair_start[i+1].
    box : ndarray, shape (8,), float64
        Lx, Ly [m], Lxdot, Lydot [m/s], lengths at the last build, last
        contact stress sigma_xx, sigma_yy [N/m].
    count : ndarray, shape (8,), int64
        step, npairs, pending-step flag, rebuilds, failure step and pair,
        forces-ready flag, spring-history-stashed flag.
    omega : ndarray, shape (n,), float64 [rad/s]
        angular velocities (counter-clockwise positive; integrated only with
        friction, moment of inertia m r^2/2).
    alpha : ndarray, shape (n,), float64 [rad/s^2]
        angular accelerations of the last force evaluation.
    pair_xi : ndarray, shape (capacity,), float64 [m]
        tangential spring of each listed pair (Cundall-Strack, along
        t = (-n_y, n_x)); zero out of contact; carried over rebuilds by ids.
    pair_slip : ndarray, shape (capacity,), int8
        1 if the pair was at the Coulomb limit at the last force evaluation.
    """

    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    ref: np.ndarray
    radius: np.ndarray
    invm: np.ndarray
    ids: np.ndarray
    pair_i: np.ndarray
    pair_j: np.ndarray
    pair_shift: np.ndarray
    pair_start: np.ndarray
    box: np.ndarray
    count: np.ndarray
    omega: np.ndarray
    alpha: np.ndarray
    pair_xi: np.ndarray
    pair_slip: np.ndarray

    @classmethod
    def new(cls, positions, radius, mass, Lx: float, Ly: float, velocities=None,
            capacity: int | None = None) -> "State":
        """A state with positions in [0, L) (wrapped), zero acceleration and
        an empty neighbour list (the first advance builds it)."""
        positions = np.ascontiguousarray(positions, dtype=np.float64)
        n = positions.shape[0]
        radius = np.ascontiguousarray(radius, dtype=np.float64)
        mass = np.ascontiguousarray(mass, dtype=np.float64)
        if positions.shape != (n, 2) or radius.shape != (n,) or mass.shape != (n,):
            raise ValueError("positions must have shape (n, 2), radius and mass shape (n,)")
        if n < 1:
            raise ValueError("n_particles must be >= 1")
        if not (np.all(radius > 0) and np.all(mass > 0)):
            raise ValueError("radius and mass must be > 0")
        pos = positions.copy()
        pos[:, 0] %= Lx
        pos[:, 1] %= Ly
        vel = np.zeros((n, 2)) if velocities is None else np.array(velocities, dtype=np.float64, order="C")
        capacity = capacity or 8 * n + 16
        box = np.zeros(B_NSIZE)
        box[[B_LX, B_LY, B_LX_BUILD, B_LY_BUILD]] = [Lx, Ly, Lx, Ly]
        return cls(
            pos=pos, vel=vel, acc=np.zeros((n, 2)), ref=pos.copy(),
            radius=radius.copy(), invm=1.0 / mass, ids=np.arange(n, dtype=np.int64),
            pair_i=np.zeros(capacity, np.int32), pair_j=np.zeros(capacity, np.int32),
            pair_shift=np.zeros((capacity, 2), np.int8), pair_start=np.zeros(n + 1, np.int32), box=box,
            count=np.zeros(I_NSIZE, np.int64), omega=np.zeros(n), alpha=np.zeros(n),
            pair_xi=np.zeros(capacity), pair_slip=np.zeros(capacity, np.int8),
        )

    # -- derived quantities -------------------------------------------------
    @property
    def n(self) -> int:
        return self.pos.shape[0]

    @property
    def Lx(self) -> float:
        return float(self.box[B_LX])

    @property
    def Ly(self) -> float:
        return float(self.box[B_LY])

    @property
    def step(self) -> int:
        return int(self.count[I_STEP])

    @property
    def npairs(self) -> int:
        return int(self.count[I_NPAIRS])

    @property
    def mass(self) -> np.ndarray:
        return 1.0 / self.invm

    def by_id(self, arr: np.ndarray) -> np.ndarray:
        """Per-particle ``arr`` reordered to the original particle order."""
        out = np.empty_like(arr)
        out[self.ids] = arr
        return out

    def wrapped_positions(self) -> np.ndarray:
        """Positions wrapped into [0, Lx) x [0, Ly) [m]."""
        out = self.pos.copy()
        out[:, 0] %= self.Lx
        out[:, 1] %= self.Ly
        return out

    def copy(self) -> "State":
        return State(**{name: getattr(self, name).copy() for name in _ARRAYS})

    def grow_pairs(self, capacity: int) -> None:
        """Enlarge the neighbour-list buffers, keeping the valid pairs."""
        for name in _PAIR_ARRAYS:
            old = getattr(self, name)
            new = np.zeros((capacity,) + old.shape[1:], old.dtype)
            new[: old.shape[0]] = old
            setattr(self, name, new)

    def arrays(self) -> dict:
        npairs = self.npairs
        out = {name: getattr(self, name) for name in _ARRAYS}
        for name in _PAIR_ARRAYS:
            out[name] = out[name][:npairs]
        out["pair_capacity"] = np.array(self.pair_i.shape[0])
        return out

    @classmethod
    def from_arrays(cls, data, version: int = FORMAT_VERSION) -> "State":
        """The state of saved ``arrays()``; ``version`` 1 files (before
        friction) get zero rotation and spring history and the counters of
        version 2."""
        required = _ARRAYS if version >= 2 else tuple(a for a in _ARRAYS if a not in _V2_ARRAYS)
        missing = [name for name in required + ("pair_capacity",) if name not in data]
        if missing:
            raise PackingFileError(f"packing file lacks the arrays {missing}")
        fields = {name: np.ascontiguousarray(data[name]) for name in required}
        capacity = int(data["pair_capacity"])
        n = fields["pos"].shape[0]
        if version < 2:
            npairs_v1 = fields["pair_i"].shape[0]
            fields["omega"] = np.zeros(n)
            fields["alpha"] = np.zeros(n)
            fields["pair_xi"] = np.zeros(npairs_v1)
            fields["pair_slip"] = np.zeros(npairs_v1, np.int8)
            count = np.zeros(I_NSIZE, np.int64)
            old = np.asarray(fields["count"], dtype=np.int64)
            count[: min(old.size, I_STASHED)] = old[:I_STASHED]
            fields["count"] = count
        expect = {
            "pos": ((n, 2), np.float64), "vel": ((n, 2), np.float64), "acc": ((n, 2), np.float64),
            "ref": ((n, 2), np.float64), "radius": ((n,), np.float64), "invm": ((n,), np.float64),
            "ids": ((n,), np.int64), "box": ((B_NSIZE,), np.float64), "count": ((I_NSIZE,), np.int64),
            "pair_start": ((n + 1,), np.int32), "omega": ((n,), np.float64), "alpha": ((n,), np.float64),
        }
        for name, (shape, dtype) in expect.items():
            arr = fields[name]
            if arr.shape != shape or arr.dtype != dtype:
                raise PackingFileError(
                    f"packing array {name!r} has shape {arr.shape} and dtype {arr.dtype}, "
                    f"expected {shape} {np.dtype(dtype)}")
            if arr.dtype == np.float64 and not np.all(np.isfinite(arr)):
                raise PackingFileError(f"packing array {name!r} holds non-finite values")
        npairs = int(fields["count"][I_NPAIRS])
        for name, dtype in (("pair_i", np.int32), ("pair_j", np.int32), ("pair_shift", np.int8),
                            ("pair_xi", np.float64), ("pair_slip", np.int8)):
            if fields[name].shape[0] != npairs or fields[name].dtype != dtype:
                raise PackingFileError(f"packing array {name!r} does not match npairs = {npairs}")
        if npairs and (fields["pair_i"].min() < 0 or max(fields["pair_i"].max(), fields["pair_j"].max()) >= n):
            raise PackingFileError("packing neighbour list refers to particles that do not exist")
        start = fields["pair_start"]
        if npairs and (start[0] != 0 or start[-1] != npairs or np.any(np.diff(start) < 0)):
            raise PackingFileError("packing neighbour list offsets (pair_start) are inconsistent")
        if not np.all(np.isfinite(fields["pair_xi"])):
            raise PackingFileError("packing array 'pair_xi' holds non-finite values")
        if fields["count"][I_STASHED]:
            raise PackingFileError("packing was saved in the middle of a neighbour-list build")
        if n < 1 or not (np.all(fields["radius"] > 0) and np.all(fields["invm"] > 0)):
            raise PackingFileError("packing radii and masses must be > 0")
        if not (fields["box"][B_LX] > 0 and fields["box"][B_LY] > 0):
            raise PackingFileError("packing box lengths must be > 0")
        state = cls(**fields)
        state.grow_pairs(max(capacity, npairs, 1))
        return state


@dataclass
class Packing:
    """A prepared (or any saved) state with what made it."""

    state: State
    material: Material
    numerics: Numerics = field(default_factory=Numerics)
    provenance: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return self.state.n

    @property
    def packing_fraction(self) -> float:
        return float(math.pi * np.sum(self.state.radius**2) / (self.state.Lx * self.state.Ly))

    def copy(self) -> "Packing":
        return Packing(self.state.copy(), self.material, self.numerics, json.loads(json.dumps(self.provenance)))

    def save(self, path) -> Path:
        """Write the packing to ``path`` (.npz) atomically."""
        path = Path(path)
        meta = {
            "format_version": FORMAT_VERSION,
            "material": self.material.model_dump(),
            "numerics": self.numerics.model_dump(),
            "provenance": self.provenance,
        }
        buffer = io.BytesIO()
        np.savez(buffer, meta=np.array(json.dumps(meta)), **self.state.arrays())
        return write_bytes_atomic(path, buffer.getvalue())


def load_packing(path) -> Packing:
    """Read a packing written by ``Packing.save``; malformed files raise
    PackingFileError naming what is wrong."""
    path = Path(path)
    if not path.is_file():
        raise PackingFileError(f"packing file {str(path)!r} does not exist")
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            version = meta.get("format_version")
            if version not in READABLE_VERSIONS:
                raise PackingFileError(
                    f"packing file {str(path)!r} has format version {version}, "
                    f"this biaxdem reads versions {list(READABLE_VERSIONS)}")
            state = State.from_arrays(data, version)
    except PackingFileError:
        raise
    except Exception as exc:  # zip, npy or json corruption
        raise PackingFileError(f"packing file {str(path)!r} is not a biaxdem packing: {exc}") from None
    try:
        material = Material(**meta["material"])
        numerics = Numerics(**meta["numerics"])
    except Exception as exc:
        raise PackingFileError(f"packing file {str(path)!r} has invalid parameters: {exc}") from None
    return Packing(state, material, numerics, meta.get("provenance", {}))
