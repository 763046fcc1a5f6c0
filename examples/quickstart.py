"""Quickstart: prepare a packing, compress it isotropically, shear it, and
tabulate what each test measured.

    python examples/quickstart.py [--particles N]

The table compares the modulus each test identifies (2B: the slope of
sigma_v against eps_v in isotropic compression; 2G: the initial slope of
sigma_dev against gamma in pure shear) with the same modulus of the
prepared state's contact-stiffness tensor (docs/physics.md, eqs. (14)-(17)
and (24)), and gives the stresses, anisotropy and coordination at the end.
"""
from __future__ import annotations

import argparse
import os

import numpy as np

from solver import PrepareConfig, TestConfig, prepare, run_test
from solver.config import STRAIN_NAMES


def parse(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--particles", type=int, default=int(os.environ.get("BIAXDEM_EXAMPLE_N", 1000)),
                        help="disks per packing (default 1000, or BIAXDEM_EXAMPLE_N)")
    parser.add_argument("--seed", type=int, default=1)
    return parser.parse_args(argv)


def main(argv=None) -> None:
    args = parse(argv)
    packing = prepare(PrepareConfig(n_particles=args.particles, seed=args.seed))
    diag = packing.provenance["diagnostics"]
    print(f"prepared {args.particles} disks at p0 = {packing.provenance['prepare']['p0']:g} N/m: "
          f"packing fraction {diag['packing_fraction']:.4f}, coordination {diag['coordination']:.3f} "
          f"(non-rattlers {diag['coordination_nonrattler']:.3f}), {diag['steps']} steps")

    rows = []
    for test in ("isotropic", "pure_shear"):
        curves = run_test(packing, TestConfig(test=test))
        strain = curves[STRAIN_NAMES[test]]
        # the slope that each test identifies, over the first 5 % of its strain
        # (the isotropic curve is straight; the shear curve bends towards s_max)
        stress = curves["sigma_v"] if test == "isotropic" else curves["sigma_dev"]
        tensor = 2 * (curves["B_c"] if test == "isotropic" else curves["G_c"])
        window = strain - strain[0] <= 0.05 * (strain[-1] - strain[0])
        slope = np.polyfit(strain[window], stress[window], 1)[0]
        rows.append({
            "test": test,
            "strain": f"{STRAIN_NAMES[test]} = {strain[-1]:.3g}",
            "modulus": "2B" if test == "isotropic" else "2G",
            "slope": slope,
            "tensor0": tensor[0],
            "sigma_v": curves["sigma_v"][-1],
            "sigma_dev": curves["sigma_dev"][-1],
            "A_over_2B": curves["A_over_2B"][-1],
            "z": curves["coordination"][-1],
        })

    print()
    print(f"{'test':<11} {'to':<15} {'modulus':<7} {'curve [N/m]':>12} {'tensor [N/m]':>13} "
          f"{'sigma_v':>9} {'sigma_dev':>9} {'A/(2B)':>8} {'z':>6}")
    for r in rows:
        print(f"{r['test']:<11} {r['strain']:<15} {r['modulus']:<7} {r['slope']:>12.1f} {r['tensor0']:>13.1f} "
              f"{r['sigma_v']:>9.2f} {r['sigma_dev']:>9.2f} {r['A_over_2B']:>8.4f} {r['z']:>6.3f}")
    print("\ncurve: the initial slope of the test's stress-strain curve (first 5 % of its strain);"
          "\ntensor: the same modulus of the prepared state's stiffness tensor; the rest at the end [N/m].")


if __name__ == "__main__":
    main()
