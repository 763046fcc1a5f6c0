"""Validation: identify the model from isotropic compression and pure shear,
then ask whether it predicts paths it was not fitted to.

    python examples/validation_variants.py [--particles N] [--paths shear_reversal,biaxial]

Ends in the error table of every curve set: the two calibration tests, then
each validation path (the model integrated under the DEM's own control,
docs/validation.md), as RMS errors relative to the path's stress scale
(docs/physics.md, eq. (26)) and the share of records where the model lies
inside the ensemble's mean +/- one standard deviation.
"""
from __future__ import annotations

import argparse
import os

from solver import ExperimentConfig, FitOptions, TestConfig, run_experiment
from solver.config import ValidationPath

#: Quick-experiment sizes: 2 + 8 realizations, the tests at twice the default
#: rate (still quasi-static, docs/physics.md eq. (8c)), 2 per validation path.
SIZES = {"iso_realizations": 2, "shear_realizations": 8, "validation_realizations": 2}


def parse(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--particles", type=int, default=int(os.environ.get("BIAXDEM_EXAMPLE_N", 500)),
                        help="disks per packing (default 500, or BIAXDEM_EXAMPLE_N)")
    parser.add_argument("--paths", default="shear_reversal,biaxial,iso_after_shear",
                        help="built-in validation paths, comma-separated")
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


def main(argv=None) -> int:
    args = parse(argv)
    paths = [name for name in args.paths.split(",") if name]

    # ---- MODEL VARIANTS ---------------------------------------------------------------
    # Today the identification knows one law, the paper's (docs/physics.md eqs. (18)-(21)).
    # When FitOptions gains `model` (the variants of docs/model-variants.md), list them
    # here, e.g. VARIANTS = {"paper": FitOptions(model="paper"), ...}: each is identified
    # from the same two tests and gets its own error table below, side by side.
    VARIANTS = {"paper": FitOptions()}
    # ------------------------------------------------------------------------------------

    for variant, fit in VARIANTS.items():
        data = run_experiment(config(args.particles, paths, fit), workers=args.workers).to_json()
        if data.get("fit_error"):
            print(f"\nmodel {variant}: identification failed: {data['fit_error']['message']}")
            return 1
        params = data["fit"]["parameters"]
        print(f"\nmodel {variant}, identified on isotropic compression and pure shear "
              f"({args.particles} disks):")
        for name in ("B", "G", "s_max", "A_max", "beta_a"):
            p = params[name]
            print(f"  {name:<7} = {p['value']:12.5g} +/- {p['stderr']:.3g}")
        print_table(f"errors of model {variant} (calibrated: fitted on it; predicted: never seen)",
                    error_rows(data))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
