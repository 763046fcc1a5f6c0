"""Regenerate ``frictionless_curves.npz``: the frictionless curves of the tree
*before* friction was added, so that ``test_friction.py`` can check
that mu = 0 still reproduces them.  Run explicitly, from the repository root,
with the pre-friction kernel built in place::

    python tests/solver/golden/make_frictionless_golden.py

or from a plain copy of that tree (``git archive main | tar -x -C DIR``, built
in DIR) with ``PYTHONPATH=DIR`` and ``GOLDEN_SOURCE`` naming the commit.
Never regenerate it from a tree with friction: that would make the test
compare the code with itself.

The metadata records the build that made the file (``solver._core.build_info()``:
compiler, -march and the instruction-set features).  A trajectory of many
contacts is chaotic: one rounding difference (e.g. FMA contraction on or off)
grows to a macroscopic one, so the file is exact only for a build with the same
arithmetic; ``test_friction.py`` compares bit for bit then and at path-mean
tolerances otherwise.
"""
import json
import os
from pathlib import Path

import numpy as np

from solver import _core
from solver.config import PrepareConfig, StrainLeg, TestConfig
from solver.measure import CURVE_NAMES
from solver.protocols import prepare, run_test

HERE = Path(__file__).parent
PREPARE = dict(n_particles=120, seed=3)
TESTS = {
    "pure_shear": TestConfig(test="pure_shear", strain=0.02, duration=0.05, n_records=10),
    "cycle": TestConfig(legs=[StrainLeg(d_eps_xx=0.01, d_eps_yy=-0.01, duration=0.02),
                              StrainLeg(d_eps_xx=-0.005, sigma_yy=100.0, duration=0.02)], n_records=10),
}


def curves():
    packing = prepare(PrepareConfig(**PREPARE))
    out = {"prepare_pos": packing.state.by_id(packing.state.wrapped_positions()),
           "prepare_steps": np.array(packing.state.step)}
    for name, test in TESTS.items():
        c = run_test(packing, test)
        for key in CURVE_NAMES:
            out[f"{name}/{key}"] = c[key]
    return out


if __name__ == "__main__":
    data = curves()
    meta = {"prepare": PREPARE, "tests": {k: v.model_dump(mode="json") for k, v in TESTS.items()},
            "curve_names": list(CURVE_NAMES), "source": os.environ.get("GOLDEN_SOURCE", ""),
            "build": _core.build_info()}
    np.savez(HERE / "frictionless_curves.npz", meta=np.array(json.dumps(meta)), **data)
    print("wrote", HERE / "frictionless_curves.npz", len(data), "arrays")
