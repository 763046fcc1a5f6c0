"""The study view and the overlay in headless Chromium (the fixtures of
test_browser.py): a tiny three-point pressure study submitted from the page,
one figure per quantity with error bars, log axes and the power law the API
fitted (with its standard error), each point linking to its run, then two
point runs overlaid
(sigma_dev against gamma) from the runs list; no console error."""
from __future__ import annotations

import json

import httpx

from solver.present import number
from test_browser import browser_page, pytestmark  # noqa: F401 - the fixture, and its skip without chromium
from test_studies import BASE


def test_page_runs_a_tiny_study_and_overlays_its_runs(server_factory, browser_page, tmp_path):  # noqa: F811
    server = server_factory().start()
    page, console = browser_page
    page.goto(server.url + "/")
    page.wait_for_selector("body[data-ready='1']", timeout=20_000)

    # the varied fields are the numeric fields of /api/schema
    schema = httpx.get(f"{server.url}/api/schema", timeout=10).json()
    numeric = [path for path, f in schema["fields"].items() if f["type"] in ("integer", "number")]
    assert page.eval_on_selector_all("#study-field-0 option", "els => els.map(el => el.value)") == numeric
    assert page.input_value("#study-field-0") == "p0"

    # the base experiment is the run form's; a bad value list is refused beside it
    page.click("details summary")
    page.fill("[name='advanced']", json.dumps(BASE))
    page.fill("#study-values-0", "50, x")
    page.click("#submit-study")
    assert "not a list of numbers" in page.text_content("[data-error-for='vary.0']")
    page.fill("#study-values-0", "50, 100, 200")  # a power law needs three points
    page.fill("#study-name", "pressure")
    page.click("#submit-study")
    page.wait_for_selector("body[data-study]", timeout=90_000)

    study_id = page.evaluate("document.body.dataset.study")
    study = httpx.get(f"{server.url}/api/studies/{study_id}", timeout=10).json()
    assert study["status"] == "succeeded" and study["name"] == "pressure"
    assert study["config"]["base"]["n_particles"] == BASE["n_particles"]
    assert page.text_content("#study-state") == "succeeded"
    assert page.locator("#studies li").count() == 1
    # one figure per quantity: the points with error bars, log axes, the power law and its exponent
    figures = page.eval_on_selector_all("#study-figures .figure", "els => els.map(el => el.dataset.quantity)")
    assert figures == list(study["fits"])
    drawn = page.evaluate("""() => { const el = document.getElementById('fig-study-B');
        return {metas: el.data.map(t => t.meta), x: el.data[0].x, y: el.data[0].y, err: el.data[0].error_y.array,
                runs: el.data[0].customdata, law: (el.data.find(t => t.meta === 'power-law') || {}).name,
                xtype: el.layout.xaxis.type, ytype: el.layout.yaxis.type}; }""")
    [series] = study["fits"]["B"]["series"]
    assert drawn["metas"] == ["points", "power-law"] and drawn["x"] == series["x"] and drawn["y"] == series["y"]
    assert drawn["err"] == series["yerr"] and drawn["xtype"] == drawn["ytype"] == "log"
    assert drawn["runs"] == [p["run_id"] for p in study["points"]]
    law = series["power_law"]
    assert f"p0^{number(law['exponent'], 3)} ± {number(law['exponent_stderr'], 2)} (3 points)" in drawn["law"]
    # the point table links each point to its run, which opens like any run
    links = page.eval_on_selector_all("#study-points a.point-run", "els => els.map(el => el.getAttribute('href'))")
    assert links == [f"/?run={p['run_id']}" for p in study["points"]]
    page.screenshot(path=str(tmp_path / "study.png"), full_page=True)
    page.click("#study-points a.point-run >> nth=0")
    page.wait_for_selector(f"body[data-drawn='{study['points'][0]['run_id']}']", timeout=20_000)
    assert page.is_hidden("#study-panel")
    # a run's link shows the run with its own config in the form: p0 = 50, not the default 100
    assert float(page.input_value("[name='config.p0']")) == study["points"][0]["values"]["p0"] == 50.0
    page.goto(f"{server.url}/?run={study['points'][0]['run_id']}")  # the same as a shared link
    page.wait_for_selector(f"body[data-drawn='{study['points'][0]['run_id']}']", timeout=20_000)
    assert float(page.input_value("[name='config.p0']")) == 50.0

    # the overlay: both point runs, selected in the runs list, on one plot
    page.wait_for_function("() => document.querySelectorAll('#runs li').length === 3", timeout=20_000)
    for k in range(2):
        page.check(f"#runs li >> nth={k} >> input.overlay-pick")
    assert page.input_value("#overlay-x") == "gamma" and page.input_value("#overlay-y") == "sigma_dev"
    page.click("#overlay-button")
    page.wait_for_selector("body[data-overlay='2']", timeout=20_000)
    assert page.is_hidden("#run-status") and page.is_visible("#overlay-panel")
    means = page.evaluate("""() => document.getElementById('fig-overlay').data
        .filter(t => t.meta === 'mean').map(t => ({run: t.customdata[0], x: t.x, y: t.y}))""")
    runs_listed = page.eval_on_selector_all("#runs li", "els => els.slice(0, 2).map(el => el.dataset.id)")
    assert {m["run"] for m in means} == set(runs_listed)
    for mean in means:
        curves = httpx.get(f"{server.url}/api/runs/{mean['run']}/curves", timeout=10).json()["curves"]["pure_shear"]
        assert mean["x"] == curves["mean"]["gamma"] and mean["y"] == curves["mean"]["sigma_dev"]
    page.screenshot(path=str(tmp_path / "overlay.png"), full_page=True)
    page.locator("#overlay-panel").screenshot(path=str(tmp_path / "overlay-figure.png"))
    assert (tmp_path / "study.png").stat().st_size > 10_000
    assert console == [], console
