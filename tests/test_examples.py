"""The scripts of ``examples/`` run as a user runs them (a subprocess, from
any directory) at small N, and each ends in the table it promises, with the
numbers of the run itself: the study's and the validation's tables are
checked against the files the same run wrote, the quickstart's moduli
against the affine bound of the stiffness tensor.

``BIAXDEM_EXAMPLE_N`` sets the number of disks (default here 100: the
identification needs it to saturate with a few realizations)."""
from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
N = int(os.environ.get("BIAXDEM_EXAMPLE_N", 100))
#: bootstrap resamples: enough for a standard error, fewer than the default 200 so the
#: identification of every model variant stays a small part of each example's time
BOOTSTRAP = 20


def run_example(name: str, *args: str, cwd: Path) -> str:
    run = subprocess.run([sys.executable, str(EXAMPLES / name), "--particles", str(N), *args], cwd=cwd,
                         capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, f"{name} exited {run.returncode}\n{run.stdout}\n{run.stderr}"
    return run.stdout


def table(text: str, header_start: str) -> list[list[str]]:
    """The rows (split on runs of spaces) after the line starting with ``header_start``, up to a blank line."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.lstrip().startswith(header_start))
    rows = []
    for line in lines[start + 1:]:
        if not line.strip():
            break
        rows.append(line.split())
    return rows


def test_every_example_is_run_here():
    tested = {"quickstart.py", "validation_variants.py", "pressure_study.py"}
    assert {p.name for p in EXAMPLES.glob("*.py")} == tested


def test_quickstart_moduli_are_below_the_affine_bound(tmp_path):
    """The measured 2B and 2G lie below the prepared state's stiffness-tensor
    values: the tensor is the affine (Voigt) response of the contact network,
    an upper bound of the relaxed, non-affine one."""
    out = run_example("quickstart.py", cwd=tmp_path)
    assert f"prepared {N} disks" in out
    rows = {row[0]: row for row in table(out, "test ")}
    assert set(rows) == {"isotropic", "pure_shear"}
    for test, modulus in (("isotropic", "2B"), ("pure_shear", "2G")):
        row = rows[test]
        assert row[4] == modulus
        curve, tensor = float(row[5]), float(row[6])
        assert 0 < curve < tensor, (test, curve, tensor)


def test_validation_tables_are_the_run_s_own_errors(tmp_path):
    """The selected variant's table: one row per curve set, calibration tests
    then the validation paths, each number the run's results.json figure; the
    ranking: one row per model variant, each cell its results.json RMS."""
    paths = ["shear_reversal", "biaxial"]
    out = run_example("validation_variants.py", "--paths", ",".join(paths), "--bootstrap", str(BOOTSTRAP),
                      "--out", str(tmp_path / "out"), cwd=tmp_path)
    results = json.loads((tmp_path / "out" / "results.json").read_text())
    rows = table(out, "curve set")
    assert [row[0] for row in rows] == ["isotropic", "pure_shear"] + paths
    assert [row[1] for row in rows] == ["calibrated", "calibrated", "predicted", "predicted"]
    for row in rows:
        if row[0] in ("isotropic", "pure_shear"):
            err = results["prediction_error"][row[0]]
            band = err["within_band"]
        else:
            err = results["validation"][row[0]]["error"]
            band = results["validation"][row[0]]["within_band"]
        printed = dict(zip(("sigma_v", "sigma_dev", "eps_v", "band_v", "band_dev"), row[2:]))
        for key, value in (("sigma_v", err["sigma_v"]), ("sigma_dev", err["sigma_dev"]),
                           ("eps_v", err.get("eps_v")), ("band_v", band["sigma_v"]),
                           ("band_dev", band["sigma_dev"])):
            if value is None:
                assert printed[key] == "-", (row[0], key)
            else:
                assert float(printed[key]) == pytest.approx(100 * value, abs=0.006), (row[0], key)
    # the drained biaxial path is stress-controlled: its volume error is reported, the others have none
    assert rows[3][4] != "-" and rows[2][4] == "-"
    params = results["fit"]["parameters"]
    for name in ("B", "G", "s_max", "A_max", "beta_a"):
        line = next(line for line in out.splitlines() if line.strip().startswith(f"{name} "))
        value = float(re.search(r"=\s*(\S+)", line).group(1))
        assert value == pytest.approx(params[name]["value"], rel=1e-4)

    models = results["models"]
    ranking = {row[0]: row[1:] for row in table(out, "variant ")}
    assert list(ranking) == list(models["variants"]) and len(ranking) >= 2
    for variant, cells in ranking.items():
        errors = models["variants"][variant]["errors"]
        # cells: "sv / sdev" per curve set, then the predicted mean
        values = " ".join(cells).split()
        triples = [values[i:i + 3] for i in range(0, len(values), 3)]
        assert len(triples) == len(models["curve_sets"]) + 1, cells
        for name, (sv, slash, sdev) in zip(models["curve_sets"], triples):
            assert slash == "/"
            assert float(sv) == pytest.approx(100 * errors[name]["sigma_v"]["rms"], abs=0.006), (variant, name)
            assert float(sdev) == pytest.approx(100 * errors[name]["sigma_dev"]["rms"], abs=0.006), (variant, name)
        summary = models["variants"][variant]["summary"]["predicted"]
        sv, _, sdev = triples[-1]
        assert float(sv) == pytest.approx(100 * summary["sigma_v"], abs=0.006)
        assert float(sdev) == pytest.approx(100 * summary["sigma_dev"], abs=0.006)


def test_pressure_study_table_is_the_study_s_own(tmp_path):
    """One row per p0, in order, with the study.json parameters and state, and
    the printed exponents are study.json's fits."""
    pressures = [30.0, 100.0, 300.0]
    out = run_example("pressure_study.py", "--p0", ",".join(f"{p:g}" for p in pressures),
                      "--shear-realizations", "4", "--bootstrap", str(BOOTSTRAP), "--out", str(tmp_path / "study"), cwd=tmp_path)
    study = json.loads((tmp_path / "study" / "study.json").read_text())
    rows = table(out, "p0 [N/m]")
    assert [float(row[0]) for row in rows] == pressures
    for row, point in zip(rows, study["points"]):
        assert point["values"]["p0"] == float(row[0])
        if point.get("fit_error"):
            assert row[1:3] == ["identification", "failed:"]
            continue
        for i, name in enumerate(("B", "G", "s_max", "A_max")):
            assert float(row[1 + 3 * i]) == pytest.approx(point["parameters"][name]["value"], rel=1e-3)
            assert row[2 + 3 * i] == "+/-"
        assert float(row[13]) == pytest.approx(point["state"]["packing_fraction"], abs=1e-4)
        assert float(row[14]) == pytest.approx(point["state"]["coordination_nonrattler"], abs=1e-3)
    printed = dict(re.findall(r"^\s+(\S+)\s.*a = (\S+) \+/-", out, re.M))
    for name, fit in study["fits"].items():
        law = fit["series"][0]["power_law"]
        if law and name in printed:
            assert float(printed[name]) == pytest.approx(law["exponent"], abs=6e-4)
    assert printed, out
    assert all(math.isfinite(float(v)) for v in printed.values())
