"""The repository cites its own documentation, and the citations hold: every
section and equation of ``docs/physics.md`` that code, tests or examples cite
exists on that page; every path in README's layout table and every page it
links to exists; every page of ``docs/`` is in the site's navigation (the
strict build in ``.ci/run`` checks links and docstrings)."""
from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PHYSICS = ROOT / "docs" / "physics.md"
CITING = ("solver", "service", "tests", "examples")
CITATION = re.compile(r"docs/physics\.md,?\s+(sections?\s+[\d.]+(?:\s*(?:-|,|and)\s*[\d.]+)*)?,?\s*"
                      r"(eqs?\.\s*\(\w+\)(?:\s*(?:-|,|and)\s*\(\w+\))*)?")


def _physics_labels() -> tuple[set[str], set[str]]:
    text = PHYSICS.read_text()
    equations = set(re.findall(r"^\((\d+[a-z]?)\)\s", text, re.M))
    sections = set(re.findall(r"^#{2,3} (\d+(?:\.\d+)?)\. ", text, re.M)) | set(
        re.findall(r"^#{2,3} (\d+\.\d+) ", text, re.M))
    return equations, sections


def _citations():
    for package in CITING:
        for path in sorted((ROOT / package).rglob("*.py")):
            text = " ".join(path.read_text().split())  # a citation may wrap across lines
            for match in CITATION.finditer(text):
                yield path.relative_to(ROOT), match


def test_cited_sections_and_equations_exist():
    equations, sections = _physics_labels()
    assert {"5", "14", "21", "24", "8b"} <= equations and {"4.2", "7"} <= sections  # the parser reads the page
    missing, cited = [], 0
    for path, match in _citations():
        sec, eqs = match.group(1), match.group(2)
        for number in re.findall(r"[\d.]+", sec or ""):
            cited += 1
            if number.rstrip(".") not in sections:
                missing.append(f"{path}: section {number}")
        for number in re.findall(r"\((\w+)\)", eqs or ""):
            cited += 1
            if number not in equations:
                missing.append(f"{path}: eq. ({number})")
    assert cited > 30
    assert not missing, missing


def test_readme_layout_and_links_exist():
    readme = (ROOT / "README.md").read_text()
    layout = readme.split("| module | owns |", 1)[1].split("\n## ", 1)[0]
    missing = []
    for row in layout.splitlines():
        cells = row.split("|")
        if len(cells) < 3 or not cells[1].strip().startswith("`"):
            continue
        names = re.findall(r"`([^`]+)`", cells[1])
        folder = Path(names[0]).parent if "/" in names[0].rstrip("/") else Path(".")
        for name in names:
            path = ROOT / (name if "/" in name else folder / name)
            if "*" in name:
                if not list(path.parent.glob(path.name)):
                    missing.append(name)
            elif not path.exists():
                missing.append(name)
    links = re.findall(r"\]\(((?!https?:)[^)#]+)", readme)
    missing += [link for link in links if not (ROOT / link).exists()]
    assert links and not missing, missing


def test_every_page_is_in_the_navigation():
    nav = (ROOT / "mkdocs.yml").read_text()
    pages = {str(p.relative_to(ROOT / "docs")) for p in (ROOT / "docs").rglob("*.md")
             if "_incoming" not in p.parts}
    assert pages and all(page in nav for page in pages), sorted(p for p in pages if p not in nav)


def test_cli_page_lists_the_recorded_curves():
    """docs/cli.md names every recorded curve, in the kernel's order: the page
    cannot drift from ``solver.CURVE_NAMES``."""
    from solver.measure import CURVE_NAMES

    page = " ".join((ROOT / "docs" / "cli.md").read_text().split())
    listed = page.split("## Recorded curves", 1)[1].split("`", 2)[1]
    assert [name.strip() for name in listed.split(",")] == list(CURVE_NAMES)


def test_physics_page_defaults_are_the_config_defaults():
    """The physics page's Table 1 is the configuration's defaults."""
    from solver.config import Material, PrepareConfig

    defaults = {**Material().model_dump(), **PrepareConfig().model_dump()}
    text = PHYSICS.read_text().split("## 3. Parameters and time step", 1)[1].split("\n### ", 1)[0]
    rows = {cells[1].strip(): cells[2].strip() for cells in (row.split("|") for row in text.splitlines())
            if len(cells) > 3 and cells[1].strip() not in ("symbol", "---")}
    fields = {"k": "k", "gamma_b": "gamma_b", "gamma_L": "gamma_L", "gamma_p": "gamma_p", "p0": "p0",
              "rho": "rho", "N": "n_particles"}
    assert set(fields) | {"r_min, r_max"} == set(rows)
    for symbol, field in fields.items():
        assert float(rows[symbol].split()[0]) == defaults[field], symbol
    r_min, r_max = (float(v.split()[0]) for v in rows["r_min, r_max"].split(","))
    assert (r_min, r_max) == (defaults["r_min"], defaults["r_max"])


def test_site_builds_strictly(tmp_path):
    """``mkdocs build --strict`` passes (as ``.ci/run`` requires): a broken
    link, an anchor that is gone, an object documented on two pages or a
    docstring that mkdocstrings cannot parse fails here, in the suite every
    change runs, and not only in CI."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    run = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    assert (tmp_path / "site" / "physics" / "index.html").is_file()
