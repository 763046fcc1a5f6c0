"""A small pressure study: the identified parameters and the prepared state
against the preparation pressure p0, with power-law exponents.

    python examples/pressure_study.py [--particles N] [--p0 30,100,300] [--out DIR]

Every p0 is a whole identification (docs/studies.md); all realizations of
all points share one pool of work.  Ends in one row per p0 (parameters with
standard errors, packing fraction and non-rattler coordination) and the
power laws y = c p0^a fitted through them (the jamming literature predicts
them in p/k; docs/studies.md).
"""
from __future__ import annotations

import argparse
import os
import tempfile

from solver import ExperimentConfig, FitOptions, TestConfig
from solver.study import StudyConfig, run_study, write_study

PARAMETERS = ("B", "G", "s_max", "A_max")


def parse(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--particles", type=int, default=int(os.environ.get("BIAXDEM_EXAMPLE_N", 500)),
                        help="disks per packing (default 500, or BIAXDEM_EXAMPLE_N)")
    parser.add_argument("--p0", default="30,100,300", help="preparation pressures [N/m], comma-separated")
    parser.add_argument("--shear-realizations", type=int, default=8, help="pure-shear realizations per point")
    parser.add_argument("--bootstrap", type=int, default=FitOptions().n_bootstrap,
                        help="bootstrap resamples of the standard errors")
    parser.add_argument("--out", default=None, help="study directory (default: a new temporary one)")
    parser.add_argument("--workers", type=int, default=None, help="worker processes (default: one per core)")
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = parse(argv)
    pressures = [float(v) for v in args.p0.split(",") if v]
    base = ExperimentConfig(n_particles=args.particles, iso_realizations=2, shear_realizations=args.shear_realizations,
                            isotropic=TestConfig(test="isotropic", duration=0.5),
                            pure_shear=TestConfig(test="pure_shear", duration=2.5),
                            fit=FitOptions(n_bootstrap=args.bootstrap))
    config = StudyConfig(base=base, vary=[{"field": "p0", "values": pressures}])
    out = args.out or tempfile.mkdtemp(prefix="biaxdem-study-")
    result = run_study(config, out_dir=out, workers=args.workers)
    files = write_study(result, out)

    header = f"{'p0 [N/m]':>9}" + "".join(f" {name + ' +/- err':>22}" for name in PARAMETERS)
    print(f"\n{args.particles} disks, {base.iso_realizations} + {base.shear_realizations} realizations per point")
    print(header + f" {'phi':>7} {'z (non-rattler)':>15}")
    failed = 0
    for point in result.points:
        p0 = point["values"]["p0"]
        if point.get("fit_error"):
            failed += 1
            print(f"{p0:>9g}  identification failed: {point['fit_error'].get('message')}")
            continue
        cells = "".join(f" {point['parameters'][n]['value']:>11.4g} +/- {point['parameters'][n]['stderr']:<6.2g}"
                        for n in PARAMETERS)
        state = point["state"]
        print(f"{p0:>9g}{cells} {state['packing_fraction']:>7.4f} {state['coordination_nonrattler']:>15.3f}")

    print("\npower laws y = c p0^a (weighted least squares in log-log):")
    for name in PARAMETERS + ("coordination_nonrattler",):
        for series in result.fits.get(name, {}).get("series", []):
            law = series.get("power_law")
            if law:
                of = law.get("of", name)
                print(f"  {of:<55} a = {law['exponent']:.3f} +/- {law['exponent_stderr']:.3f}")
            else:
                print(f"  {name:<55} no power law fitted")
    print(f"\nwrote {', '.join(files.values())}")
    return 1 if failed == len(result.points) else 0


if __name__ == "__main__":
    raise SystemExit(main())
