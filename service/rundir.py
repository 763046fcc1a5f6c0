"""The directory of one run, ``runs/<id>/``: the one place that knows its layout.

* the result parts, in write order: ``curves.json``, ``fit.json``,
  ``model.json``, ``validation.json`` (the validation paths: simulated
  ensembles, the model under the same control, error figures; absent from
  runs stored before it existed), ``snapshots.ndjson`` (realization 0's packing snapshots,
  an index line then one line per snapshot, see ``service.snapshots``) and
  ``summary.json``;
* ``manifest.json``, written last: the size and SHA-256 of every part as
  written.  Its presence marks a complete result, and every part is checked
  against it when served, so a damaged or truncated file is reported
  (``DamagedResult``) instead of being answered as if it were valid;
* ``error.json``: the type and message of a failed or cancelled attempt;
* ``stage.json``: what the running attempt is doing, in words, and when it
  said so (written by the worker at most once a second, without fsync: it
  is a hint for the page, not a result);
* ``realizations/``: the finished realizations of the attempts so far
  (``solver.resume.RealizationStore``), kept across a crash or a restart so
  that the next attempt computes only the rest; removed once the result is
  written;
* temporaries of ``solver.jsonio``'s atomic writes (``.<name>.<pid>.tmp``).

A study's directory, ``studies/<id>/`` (``StudyDir``), holds ``study.json``
(``solver.study.StudyResult.to_json``), ``study.csv``, ``study.html``, then
the manifest of ``study.json`` (written last, checked when served) or
``error.json``; its points' results are their runs' directories.

Every file goes through ``solver.jsonio.write_bytes_atomic`` (temporary file,
fsync, rename, fsync of the directory), so a reader sees the old file or the
whole new one.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
from pathlib import Path
from typing import Optional

from solver import jsonio

from . import snapshots

__all__ = ["RunDir", "StudyDir", "PARTS", "DamagedResult", "MissingResult", "split_result", "delete_run",
           "delete_study", "study_size"]

#: Result parts, in write order; the manifest follows them.
PARTS = ("curves", "fit", "model", "validation", "snapshots", "summary", "models")


class DamagedResult(Exception):
    """A stored result file does not match what was written (size, hash or format)."""


class MissingResult(Exception):
    """A stored result file is gone from the data directory."""


def split_result(doc: dict) -> dict[str, dict]:
    """The result document of ``ExperimentResult.to_json`` as the stored parts,
    each a JSON object (the API answers with it plus the run id)."""
    parts = {
        "curves": ("curves", "failures"),
        "fit": ("fit", "fit_error", "prediction_error", "presentation"),
        "model": ("model",),
        "validation": ("validation",),
        "snapshots": ("snapshots",),
        "summary": ("config", "failures", "prediction_error", "provenance"),
        "models": ("models",),
    }
    return {part: {key: doc.get(key) for key in keys} for part, keys in parts.items()}


def _digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


class RunDir:
    """``<runs_dir>/<run_id>/`` and the files in it."""

    MANIFEST = "manifest.json"
    ERROR = "error.json"
    SNAPSHOTS = "snapshots.ndjson"
    REALIZATIONS = "realizations"
    STAGE = "stage.json"

    def __init__(self, runs_dir, run_id: str):
        self.run_id = run_id
        self.path = Path(runs_dir) / run_id

    @classmethod
    def part_file(cls, part: str) -> str:
        """The file name of a result part: ``<part>.json``, the snapshots apart."""
        if part not in PARTS:
            raise ValueError(f"no result part {part!r}; parts are {PARTS}")
        return cls.SNAPSHOTS if part == "snapshots" else f"{part}.json"

    def part_path(self, part: str) -> Path:
        return self.path / self.part_file(part)

    @property
    def realizations_path(self) -> Path:
        """The realization store of the run's attempts (kept by ``prepare``)."""
        return self.path / self.REALIZATIONS

    def drop_realizations(self) -> None:
        """Remove the realization store (the written result supersedes it)."""
        shutil.rmtree(self.realizations_path, ignore_errors=True)

    # -- the worker's side ------------------------------------------------------------
    def prepare(self) -> "RunDir":
        """Create the directory and remove the files of an earlier attempt
        (results, manifest, error, temporaries), keeping its finished
        realizations (``realizations_path``)."""
        self.path.mkdir(parents=True, exist_ok=True)
        outcome = {self.ERROR, self.MANIFEST, self.STAGE} | {self.part_file(part) for part in PARTS}
        for path in self.path.iterdir():
            if path.name in outcome or path.name.endswith(".tmp"):
                path.unlink(missing_ok=True)
        return self

    @staticmethod
    def encode_part(part: str, value: dict) -> bytes:
        """The stored bytes of a part of ``split_result`` (already JSON-clean)."""
        if part == "snapshots":
            return snapshots.encode_snapshots(value.get("snapshots"))
        return jsonio.encode(value)

    def write_result(self, doc: dict) -> dict:
        """Write the parts of the result document ``doc``, then the manifest;
        returns the manifest."""
        parts = split_result(jsonio.clean(doc))
        files = {}
        for part in PARTS:
            data = self.encode_part(part, parts[part])
            jsonio.write_bytes_atomic(self.part_path(part), data)
            files[part] = {"file": self.part_file(part), "size": len(data), "sha256": _digest(data)}
            if part == "snapshots":  # read on every listing: checked apart from the (large) rest
                files[part]["index_sha256"] = _digest(data.split(b"\n", 1)[0])
        manifest = {"run_id": self.run_id, "parts": files}
        jsonio.write_json_atomic(self.path / self.MANIFEST, manifest)
        return manifest

    def write_stage(self, text: str) -> None:
        """Record what the running attempt is doing (a rename, no fsync); a
        failed write (a full disk) leaves no temporary behind."""
        tmp = self.path / f".{self.STAGE}.{os.getpid()}.tmp"
        try:
            tmp.write_text(json.dumps({"stage": text, "at": time.time()}))
            os.replace(tmp, self.path / self.STAGE)
        except OSError:
            tmp.unlink(missing_ok=True)  # a failed write leaves nothing behind
            raise

    def read_stage(self) -> Optional[dict]:
        """``{"stage", "at"}`` of the running attempt, or None."""
        try:
            found = json.loads((self.path / self.STAGE).read_bytes())
        except (OSError, ValueError):
            return None
        return found if isinstance(found, dict) else None

    def write_error(self, error_type: str, message: str, traceback: str = "") -> None:
        """Record why the attempt failed or was cancelled."""
        jsonio.write_json_atomic(self.path / self.ERROR,
                                 {"type": error_type, "message": message, "traceback": traceback})

    # -- the dispatcher's side ----------------------------------------------------------
    @property
    def complete(self) -> bool:
        """The result was written to the end (its manifest exists)."""
        return (self.path / self.MANIFEST).is_file()

    def identification_error(self) -> Optional[tuple[str, str]]:
        """``(type, message)`` of a complete result whose identification
        failed (its fit part's ``fit_error``), else None."""
        try:
            error = json.loads(self.part_path("fit").read_bytes()).get("fit_error")
        except (OSError, ValueError, AttributeError):
            return None
        if not isinstance(error, dict):
            return None
        return str(error.get("error_type", "FitError")), str(error.get("message", ""))

    def read_error(self) -> Optional[tuple[str, str]]:
        """``(type, message)`` of the recorded error; None when there is none."""
        path = self.path / self.ERROR
        if not path.exists():
            return None
        try:
            error = json.loads(path.read_bytes())
            return str(error.get("type", "Error")), str(error.get("message", ""))
        except (OSError, ValueError, AttributeError) as exc:
            return "ResultFileError", f"unreadable error record: {exc}"

    def size_bytes(self) -> int:
        """Bytes on disk of the run's files."""
        if not self.path.is_dir():
            return 0
        return sum(p.stat().st_size for p in self.path.rglob("*") if p.is_file())

    def remove(self) -> None:
        shutil.rmtree(self.path, ignore_errors=True)

    # -- the API's side -----------------------------------------------------------------
    def manifest(self) -> dict:
        """The manifest; ``MissingResult`` or ``DamagedResult`` when it cannot be used."""
        path = self.path / self.MANIFEST
        try:
            manifest = json.loads(path.read_bytes())
        except FileNotFoundError:
            raise MissingResult(f"the result of run {self.run_id} is missing from the data directory "
                                f"({self.MANIFEST})") from None
        except (OSError, ValueError) as exc:
            raise DamagedResult(f"the result manifest of run {self.run_id} is damaged ({exc}); "
                                "resubmit the run") from None
        if not isinstance(manifest, dict) or not isinstance(manifest.get("parts"), dict):
            raise DamagedResult(f"the result manifest of run {self.run_id} is damaged; resubmit the run")
        return manifest

    def stored(self, part: str) -> bool:
        """The manifest lists ``part`` (False for a part added to the layout
        after the run was stored)."""
        return part in self.manifest()["parts"]

    def _expected(self, part: str) -> dict:
        entry = self.manifest()["parts"].get(part)
        if not isinstance(entry, dict) or not {"size", "sha256"} <= set(entry):
            raise DamagedResult(f"the result manifest of run {self.run_id} has no valid entry for its {part}")
        return entry

    def _missing(self, part: str) -> MissingResult:
        return MissingResult(f"the {part} of run {self.run_id} are missing from the data directory")

    def read_part(self, part: str) -> bytes:
        """The stored bytes of ``part``, checked against the manifest."""
        expected = self._expected(part)
        try:
            data = self.part_path(part).read_bytes()
        except FileNotFoundError:
            raise self._missing(part) from None
        if len(data) != expected["size"] or _digest(data) != expected["sha256"]:
            raise DamagedResult(
                f"the stored {part} of run {self.run_id} are damaged ({len(data)} bytes, "
                f"{expected['size']} written, or a different hash); resubmit the run")
        return data

    def snapshot_index(self) -> Optional[list[dict]]:
        """The snapshots' index entries, checked (size of the file, hash of the
        index line); None for a run stored before the snapshots part existed
        (its manifest does not list it).  A listed part whose file is gone is
        ``MissingResult``, as for every other part."""
        if not self.stored("snapshots"):
            return None
        path = self.part_path("snapshots")
        expected = self._expected("snapshots")
        try:
            size = path.stat().st_size
            entries = snapshots.read_index(path, expected.get("index_sha256"))
        except FileNotFoundError:
            raise self._missing("snapshots") from None
        except (OSError, ValueError) as exc:
            raise DamagedResult(f"the snapshot index of run {self.run_id} is damaged ({exc}); "
                                "resubmit the run") from None
        if size != expected["size"]:
            raise DamagedResult(f"the stored snapshots of run {self.run_id} are damaged ({size} bytes, "
                                f"{expected['size']} written); resubmit the run")
        return entries

    def snapshot(self, entry: dict) -> bytes:
        """The stored JSON object of one snapshot, checked against its index entry."""
        try:
            return snapshots.read_snapshot(self.part_path("snapshots"), entry)
        except FileNotFoundError:
            raise self._missing("snapshots") from None
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise DamagedResult(f"snapshot {entry.get('index')} of run {self.run_id} is damaged ({exc}); "
                                "resubmit the run") from None


class StudyDir(RunDir):
    """``<studies_dir>/<study_id>/``: the study's result files and its error."""

    STUDY = "study.json"

    def write_study(self, result) -> dict:
        """``solver.study.write_study`` into the directory, then the manifest
        of ``study.json``; returns the manifest."""
        from solver.study import write_study

        write_study(result, self.path)
        data = (self.path / self.STUDY).read_bytes()
        manifest = {"study_id": self.run_id,
                    "parts": {"study": {"file": self.STUDY, "size": len(data), "sha256": _digest(data)}}}
        jsonio.write_json_atomic(self.path / self.MANIFEST, manifest)
        return manifest

    def read_study(self) -> dict:
        """``study.json``, checked against the manifest."""
        expected = self._expected("study")
        try:
            data = (self.path / self.STUDY).read_bytes()
        except FileNotFoundError:
            raise MissingResult(f"the result of study {self.run_id} is missing from the data directory") from None
        if len(data) != expected["size"] or _digest(data) != expected["sha256"]:
            raise DamagedResult(f"the stored result of study {self.run_id} is damaged; resubmit the study")
        return json.loads(data)


def study_size(studies_dir, runs_dir, study_id: str, point_ids) -> int:
    """Bytes on disk of a study's directory and of its point runs' directories."""
    return StudyDir(studies_dir, study_id).size_bytes() + sum(RunDir(runs_dir, run_id).size_bytes()
                                                             for run_id in point_ids)


def delete_study(store, studies_dir, runs_dir, study_id: str) -> Optional[dict]:
    """Remove a study that is not running with its point runs: the store rows,
    then the directories.  Returns the removed study row, None for an unknown
    id; ``store.studies.delete`` raises ``Conflict`` while it runs."""
    removed = store.studies.delete(study_id)
    if removed is None:
        return None
    row, point_ids = removed
    for run_id in point_ids:
        RunDir(runs_dir, run_id).remove()
    StudyDir(studies_dir, study_id).remove()
    return row


def delete_run(store, runs_dir, run_id: str) -> Optional[dict]:
    """Remove a run that is not running: its store row, then its directory.
    Returns the removed row, None for an unknown id; ``store.delete`` raises
    ``service.states.Conflict`` for a running run."""
    row = store.delete(run_id)
    if row is not None:
        RunDir(runs_dir, run_id).remove()
    return row
