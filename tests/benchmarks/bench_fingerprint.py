"""Same bits as a reference tree: the bit fingerprints of ``fingerprint.py``
(shears of N = 1000 in one call and in eight, of a 25,000-disk tiling on 2
threads, mu = 0 and 0.5, and two preparations) for this tree, its scalar
walks, and the tree of ``BIAXDEM_REF`` (if set), printed side by side with
the CPU and each build's ``build_info()``.  For a change meant to keep every
result to the bit (a kernel speed-up); it fails where a line differs.  Two
builds of one source with different ``BIAXDEM_MARCH`` (``x86-64-v3``: AVX2,
four frictional pairs per vector, against the native AVX-512 build: eight)
compare the vector paths; ``x86-64-v2`` has no FMA and rounds differently
by design.

    BIAXDEM_REF=DIR python -m pytest -m benchmark -s tests/benchmarks/bench_fingerprint.py
"""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from harness import ROOT, cpu_name, packed_dump, reference_tree

pytestmark = pytest.mark.benchmark

# .get: an older tree's build_info lacks some keys (f88763e: friction_lanes)
INFO = "import json, solver._core as c; i = c.build_info(); print(json.dumps({k: i.get(k) for k in " \
       "('march', 'avx2', 'avx512f', 'friction_lanes')}))"


def run(tree: Path, *args: str) -> str:
    env = dict(os.environ, PYTHONPATH=str(tree))
    return subprocess.run([sys.executable, *args], cwd=tree, env=env, capture_output=True, text=True,
                          check=True).stdout


def test_same_bits_as_reference(tmp_path):
    dump = str(packed_dump(tmp_path))
    script = str(Path(__file__).with_name("fingerprint.py"))
    runs = {"this tree": (ROOT, ()), "its scalar walks": (ROOT, ("--scalar",))}
    ref = reference_tree()
    if ref is not None:
        runs["reference"] = (ref, ())
    out = {}
    print(f"\n{cpu_name()}")
    for name, (tree, extra) in runs.items():
        info = json.loads(run(tree, "-c", INFO))
        out[name] = run(tree, script, dump, *extra).splitlines()
        print(f"{name} ({tree}; {info}):")
        print("\n".join("    " + line for line in out[name]))
    base = out["this tree"]
    assert all("chunks-equal" in line for line in base if line.startswith("shear")), base
    for name, lines in out.items():
        same = lines == base
        print(f"{name}: {'identical to this tree' if same else 'DIFFERS from this tree'}")
    assert all(lines == base for lines in out.values())
