"""The page in headless Chromium (Debian's package, driven by Playwright for
Python through ``executable_path``; never a downloaded browser): prefilled
form, a submitted tiny run, figures with simulation and model traces, a field
error shown beside its input, and no console error."""
from __future__ import annotations

import json
import os

import pytest

from svc_helpers import TINY

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]

pytestmark = pytest.mark.skipif(not os.path.exists(CHROMIUM),
                                reason=f"{CHROMIUM} is missing: install Debian's chromium package "
                                       "(apt-get install chromium) to run the browser test")


@pytest.fixture
def browser_page():
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        page = browser.new_page(viewport={"width": 1400, "height": 1700})
        console = []
        page.on("console", lambda msg: console.append((msg.type, msg.text)) if msg.type == "error" else None)
        page.on("pageerror", lambda exc: console.append(("pageerror", str(exc))))
        yield page, console
        browser.close()


def _traces(page, div_id):
    return page.evaluate(f"""() => (document.getElementById({div_id!r}).data || [])
        .map(t => ({{meta: t.meta, name: t.name, n: (t.y || []).filter(v => v !== null).length}}))""")


def test_page_runs_and_draws_a_tiny_identification(server_factory, browser_page, tmp_path):
    server = server_factory().start()
    page, console = browser_page
    page.goto(server.url + "/")
    page.wait_for_selector("body[data-ready='1']", timeout=20_000)

    # prefilled from /api/defaults
    assert page.input_value("[name='config.n_particles']") == "1000"
    assert page.input_value("[name='config.material.k']") == "10000"

    # a field error shows beside its field (the 422 loc mapped to the input) ...
    # (and one of a field that only the advanced JSON sets, beside that textarea)
    page.fill("[name='config.material.r_min']", "0.05")
    page.click("details summary")
    page.fill("[name='advanced']", json.dumps({"fit": {"plateau_tolerance": -1}}))
    page.click("#submit")
    page.wait_for_function(
        "document.querySelector(\"[data-error-for='config.material.r_min']\").textContent.length > 0")
    assert "r_max" in page.text_content("[data-error-for='config.material.r_min']")
    assert page.get_attribute("[name='config.material.r_min']", "aria-invalid") == "true"
    assert "fit.plateau_tolerance" in page.text_content("[data-error-for='advanced']")
    assert page.locator("#runs li").count() == 0
    page.fill("[name='config.material.r_min']", "0.0037")
    # the 422 above is expected; it is the only resource error the page may log
    console[:] = [c for c in console if "status of 422" not in c[1]]

    # ... then a tiny run goes through
    for name in ("n_particles", "iso_realizations", "shear_realizations", "seed"):
        page.fill(f"[name='config.{name}']", str(TINY[name]))
    for test in ("isotropic", "pure_shear"):
        for field in ("strain", "duration", "n_records"):
            page.fill(f"[name='config.{test}.{field}']", str(TINY[test][field]))
    page.fill("[name='advanced']", json.dumps({"fit": TINY["fit"]}))
    page.fill("[name='name']", "browser")
    page.click("#submit")
    page.wait_for_selector("body[data-drawn]", timeout=60_000)

    assert page.text_content("#run-state").startswith("succeeded")
    for div in ("fig-isotropic", "fig-pure_shear"):
        traces = _traces(page, div)
        metas = {t["meta"] for t in traces}
        assert {"single", "mean", "band", "model"} <= metas, traces
        assert all(t["n"] > 10 for t in traces)
    anisotropy = {t["meta"] for t in _traces(page, "fig-anisotropy")}
    assert {"mean", "model"} <= anisotropy
    rows = page.locator("#fit-table tbody tr")
    assert rows.count() == 6
    assert {rows.nth(k).locator("td").first.text_content() for k in range(6)} == {
        "B", "G", "s_max", "A_max", "beta_a", "A0"}
    assert page.locator("#runs li").count() == 1
    assert "browser" in page.text_content("#runs li")

    page.screenshot(path=str(tmp_path / "page.png"), full_page=True)
    assert (tmp_path / "page.png").stat().st_size > 10_000
    assert console == [], console
