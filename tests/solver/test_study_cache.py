"""The study's caches hold data only as written: a cached point or a kept
realization that was edited, truncated or emptied is computed again (and
logged), never served; an interrupted study resumes per realization."""
from __future__ import annotations

import logging

import numpy as np
import pytest

from solver.ensemble import make_tasks
from solver.point_cache import PointCache
from solver.resume import RealizationStore
from solver.study import StudyConfig, point_cache, run_study
from test_study import base


@pytest.fixture(scope="module")
def one_point(tmp_path_factory):
    out = tmp_path_factory.mktemp("cached")
    config = StudyConfig(base=base(), vary=[{"field": "p0", "values": [100.0]}])
    store = out / "realizations"
    return out, config, store, run_study(config, out_dir=out, workers=0, realization_store=store)


def _parameters(result):
    return [p["parameters"] for p in result.points]


def test_point_cache_round_trip_and_damage(tmp_path, caplog):
    cache = PointCache(tmp_path)
    doc = {"fit": {"parameters": {"B": {"value": 4801.25, "stderr": 3.5}}}, "nan": None}
    cache.save("k1", doc)
    assert cache.load("k1") == doc and cache.load("absent") is None
    path = cache.path("k1")
    path.write_bytes(path.read_bytes().replace(b"4801.25", b"9999.25"))  # one value edited, same size
    with caplog.at_level(logging.WARNING, logger="biaxdem.study"):
        assert cache.load("k1") is None
    assert "damaged" in caplog.text and not path.exists()  # removed: computed again next time
    for damage in (b"", b"{}", b'{"format": 1}\n{}', b"not json at all"):
        cache.save("k2", doc)
        cache.path("k2").write_bytes(damage)
        assert cache.load("k2") is None, damage
    cache.save("k3", doc)
    cache.path("k3").rename(cache.path("k4"))  # another key's file
    assert cache.load("k4") is None


def test_edited_cached_point_is_recomputed_not_served(one_point, caplog):
    # the reviewer's forgery: B edited in the cached point, then a study that reuses it
    out, config, _, first = one_point
    path = point_cache(out).path(first.points[0]["key"])
    value = first.points[0]["parameters"]["B"]["value"]
    data = path.read_bytes()
    assert repr(value).encode() in data
    path.write_bytes(data.replace(repr(value).encode(), b"9999.15"))
    with caplog.at_level(logging.WARNING, logger="biaxdem.study"):
        again = run_study(config, out_dir=out, workers=0)
    assert again.provenance["reused_points"] == 0 and "damaged" in caplog.text
    assert _parameters(again) == _parameters(first)
    # an emptied file: the same, not a JSONDecodeError forever
    path.write_bytes(b"")
    assert _parameters(run_study(config, out_dir=out, workers=0)) == _parameters(first)
    assert run_study(config, out_dir=out, workers=0).provenance["reused_points"] == 1


def test_study_resumes_per_realization(one_point, tmp_path):
    out, config, store, first = one_point
    files = sorted(store.glob("*.npz"))
    n = first.provenance["realizations_run"]
    assert len(files) == n >= 2
    files[0].unlink()  # as if the study had been killed before this realization finished
    again = run_study(config, out_dir=tmp_path, workers=0, realization_store=store)  # no cached point there
    assert again.provenance["resumed_realizations"] == n - 1 and again.provenance["realizations_run"] == 1
    assert _parameters(again) == _parameters(first)


def test_edited_realization_file_is_recomputed(one_point):
    out, config, store, _ = one_point
    (_, point), = config.points()
    tasks = make_tasks(point)
    realizations = RealizationStore(store)
    loaded = realizations.load(tasks[-1])
    assert loaded is not None and loaded.resumed
    path = realizations.path(tasks[-1])
    with np.load(path, allow_pickle=False) as npz:
        arrays = {name: npz[name] for name in npz.files}
    name = next(n for n in arrays if n.startswith("c/"))
    arrays[name] = arrays[name].copy()
    arrays[name].flat[-1] += 1.0  # one value edited, the file otherwise intact
    np.savez(path, **arrays)
    assert realizations.load(tasks[-1]) is None
