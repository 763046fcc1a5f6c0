"""Validation with model variants: identify the model from isotropic
compression and pure shear, then ask whether it predicts paths it was not
fitted to, and which variant predicts them best.

    python examples/validation_variants.py [--particles N] [--paths shear_reversal,biaxial]
                                           [--model paper] [--out DIR]

Ends in two tables.  The error table of the selected variant on every curve
set: the two calibration tests, then each validation path (the model
integrated under the DEM's own control, docs/validation.md), as RMS errors
relative to the path's stress scale (docs/physics.md, eq. (26)) and the
share of records where the model lies inside the ensemble's mean +/- one
standard deviation.  Then the ranking: every variant (docs/model-variants.md)
on every curve set, calibrated ones marked, with the mean over the predicted
ones.
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path

from solver import ExperimentConfig, FitOptions, TestConfig, run_experiment
from solver.config import MODEL_VARIANTS, ValidationPath
from solver.outputs import write_outputs

#: Quick-experiment sizes: 2 + 8 realizations, the tests at twice the default
#: rate (still quasi-static, docs/physics.md eq. (8c)), 2 per validation path.
SIZES = {"iso_realizations": 2, "shear_realizations": 8, "validation_realizations": 2}


def parse(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--particles", type=int, default=int(os.environ.get("BIAXDEM_EXAMPLE_N", 500)),
                        help="disks per packing (default 500, or BIAXDEM_EXAMPLE_N)")
    parser.add_argument("--paths", default="shear_reversal,biaxial,iso_after_shear",
                        help="built-in validation paths, comma-separated")
    parser.add_argument("--model", default=FitOptions().model, choices=MODEL_VARIANTS,
                        help="the variant whose prediction fills the error table (all are ranked)")
    parser.add_argument("--bootstrap", type=int, default=FitOptions().n_bootstrap,
                        help="bootstrap resamples of the standard errors")
    parser.add_argument("--out", default=None, help="also write results.json, the CSVs and report.html here")
    parser.add_argument("--workers", type=int, default=None, help="worker processes (default: one per core)")
    return parser.parse_args(argv)


def config(particles: int, paths: list[str], fit: FitOptions) -> ExperimentConfig:
    return ExperimentConfig(
        n_particles=particles, **SIZES,
        isotropic=TestConfig(test="isotropic", duration=0.5),
        pure_shear=TestConfig(test="pure_shear", duration=2.5),
        validation=[ValidationPath(name=name) for name in paths],
        validation_time_scale=0.5, fit=fit)


def error_rows(data: dict) -> list[dict]:
    """One row per curve set: calibration tests first, then validation paths."""
    rows = []
    for name, err in (data.get("prediction_error") or {}).items():
        rows.append({"curve set": name, "role": "calibrated", **_row(err, err.get("within_band") or {})})
    for name, path in (data.get("validation") or {}).items():
        if path.get("error") is None:
            rows.append({"curve set": name, "role": "failed", "note": path.get("message", "no realization")})
            continue
        rows.append({"curve set": name, "role": "predicted", **_row(path["error"], path.get("within_band") or {})})
    return rows


def _row(err: dict, band: dict) -> dict:
    return {"sigma_v": err.get("sigma_v"), "sigma_dev": err.get("sigma_dev"), "eps_v": err.get("eps_v"),
            "band_v": band.get("sigma_v"), "band_dev": band.get("sigma_dev")}


def print_table(title: str, rows: list[dict]) -> None:
    def pct(x):
        return f"{100 * x:8.2f}" if x is not None else f"{'-':>8}"
    print(f"\n{title}")
    print(f"{'curve set':<17} {'role':<11} {'RMS sigma_v %':>13} {'RMS sigma_dev %':>15} {'RMS eps_v %':>11} "
          f"{'in band sigma_v %':>17} {'in band sigma_dev %':>19}")
    for r in rows:
        if r["role"] == "failed":
            print(f"{r['curve set']:<17} {'failed':<11} {r['note']}")
            continue
        print(f"{r['curve set']:<17} {r['role']:<11} {pct(r['sigma_v']):>13} {pct(r['sigma_dev']):>15} "
              f"{pct(r['eps_v']):>11} {pct(r['band_v']):>17} {pct(r['band_dev']):>19}")


def print_ranking(models: dict) -> None:
    """Every variant on every curve set: RMS of sigma_v / sigma_dev [%], calibrated sets marked *."""
    sets = models.get("curve_sets") or []
    calibrated = set(models.get("calibrate_on") or [])
    names = [f"{name}{'*' if name in calibrated else ''}" for name in sets]
    print("\nevery variant, identified from the same two tests (RMS sigma_v / sigma_dev, % of the stress scale;"
          "\n* = calibrated on it; mean over the predicted sets last):")
    print(f"{'variant':<17}" + "".join(f" {name:>15}" for name in names) + f" {'predicted mean':>15}")
    for variant, entry in (models.get("variants") or {}).items():
        if "error" in entry:
            print(f"{variant:<17} failed: {entry['error'].get('message')}")
            continue
        cells = []
        for name in sets:
            err = (entry.get("errors") or {}).get(name) or {}
            if "sigma_v" in err:
                cells.append(f"{100 * err['sigma_v']['rms']:.2f} / {100 * err['sigma_dev']['rms']:.2f}")
            else:
                cells.append("-")
        summary = (entry.get("summary") or {}).get("predicted") or {}
        mean = (f"{100 * summary['sigma_v']:.2f} / {100 * summary['sigma_dev']:.2f}"
                if summary.get("sigma_v") is not None else "-")
        print(f"{variant:<17}" + "".join(f" {c:>15}" for c in cells) + f" {mean:>15}")


def main(argv=None) -> int:
    args = parse(argv)
    paths = [name for name in args.paths.split(",") if name]
    # The identification fits every model variant (docs/model-variants.md) from the same
    # two tests; FitOptions.model only selects the one whose prediction fills the
    # error table below.  The ranking after it puts all of them side by side.
    fit = FitOptions(model=args.model, n_bootstrap=args.bootstrap)
    result = run_experiment(config(args.particles, paths, fit), workers=args.workers)
    if args.out:
        files = write_outputs(result, Path(args.out))["files"]
        print(f"wrote {', '.join(str(f) for f in files.values())}")
    data = result.to_json()
    if data.get("fit_error"):
        print(f"\nidentification failed: {data['fit_error']['message']}")
        return 1
    params = data["fit"]["parameters"]
    print(f"\nidentified on isotropic compression and pure shear ({args.particles} disks):")
    for name in ("B", "G", "s_max", "A_max", "beta_a"):
        p = params[name]
        print(f"  {name:<7} = {p['value']:12.5g} +/- {p['stderr']:.3g}")
    print_table(f"errors of model {fit.model} (calibrated: fitted on it; predicted: never seen)",
                error_rows(data))
    if data.get("models"):
        print_ranking(data["models"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
