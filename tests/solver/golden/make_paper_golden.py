"""Writes paper_model.json: the paper's model as it was before the model
variants (the single module solver/model.py at commit da0166d), on a few
paths, so that test_model_variants pins the reference variant bit for bit.

Run from the repository root (needs git history): python tests/solver/golden/make_paper_golden.py
"""
import importlib.util
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

source = subprocess.run(["git", "show", "da0166d:solver/model.py"], check=True, capture_output=True, text=True).stdout
source = source.replace("from .errors import BiaxdemError", "from solver.errors import BiaxdemError")
with tempfile.NamedTemporaryFile("w", suffix=".py", delete=False) as handle:
    handle.write(source)
spec = importlib.util.spec_from_file_location("old_model", handle.name)
old = importlib.util.module_from_spec(spec)
sys.modules["old_model"] = old
spec.loader.exec_module(old)
P = dict(B=5000.0, G=800.0, s_max=0.08, A_max=250.0, beta_a=60.0, A0=20.0)
m = 121
t = np.linspace(0, 1, m)
rng = np.random.default_rng(5)
paths = {
  "pure_shear_reversal": dict(eps_v=np.zeros(m), gamma=0.05 * np.sin(2 * np.pi * t)),
  "mixed_diagonal": dict(eps_v=0.004 * t, gamma=0.03 * (1 - np.cos(np.pi * t)) / 2),
  "isotropic_roundoff": dict(eps_v=0.01 * t, gamma=rng.choice([-2.8e-17, 0.0, 2.8e-17], size=m)),
}
out = {"source": "solver/model.py at commit da0166d (before the model variants)", "parameters": P,
       "strain_driven": {}, "mixed": {}}
for name, path in paths.items():
    for rate in ("one", "S"):
        params = old.ModelParameters(**P, anisotropy_rate_factor=rate)
        r = old.integrate(params, path["eps_v"], path["gamma"], 100.0, 0.3, substeps=3)
        out["strain_driven"][f"{name}/{rate}"] = {"eps_v": path["eps_v"].tolist(), "gamma": path["gamma"].tolist(),
            "rate": rate, **{k: r[k].tolist() for k in ("sigma_v", "sigma_dev", "A", "S")}}
eps_yy = 0.05 * (1 - np.cos(np.pi * t)) / 2
exx = np.full(m, np.nan); exx[0] = 0.0
r = old.integrate_mixed(old.ModelParameters(**P), exx, eps_yy, np.full(m, 100.0), np.full(m, np.nan), 100.0, 0.0, substeps=4)
out["mixed"]["biaxial"] = {"eps_yy": eps_yy.tolist(), **{k: r[k].tolist() for k in ("eps_xx", "sigma_v", "sigma_dev", "A", "S")}}
(Path(__file__).parent / "paper_model.json").write_text(json.dumps(out))
print("ok")
