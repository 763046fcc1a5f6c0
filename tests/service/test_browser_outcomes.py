"""Honest outcomes and a page a newcomer can drive, in headless Chromium (the
fixtures of test_browser.py): presets with their cost, progress beside the
Run button with stage and time left, a failed identification shown as such
with what to change and its validation ensemble kept, a frictional packing
that is not all rattlers, a study whose failed points say why and whose
exponents need three points, /docs with the network blocked, and one number
format for page and report.

Screenshots go to ``tmp_path``, or to ``$BIAXDEM_SCREENSHOTS`` when set."""
from __future__ import annotations

import json
import os
from pathlib import Path

import httpx

from solver.present import number
from test_browser import browser_page, pytestmark  # noqa: F401 - the fixture, and its skip without chromium
from svc_helpers import TINY


def _screens(tmp_path) -> Path:
    out = Path(os.environ.get("BIAXDEM_SCREENSHOTS") or tmp_path)
    out.mkdir(parents=True, exist_ok=True)
    return out


def _fill(page, config: dict, fit: dict, name: str) -> None:
    for key in ("n_particles", "iso_realizations", "shear_realizations", "seed"):
        page.fill(f"[name='config.{key}']", str(config[key]))
    for test in ("isotropic", "pure_shear"):
        for key in ("strain", "duration", "n_records", "snapshots"):
            page.fill(f"[name='config.{test}.{key}']", str(config[test][key]))
    if not page.is_visible("[name='advanced']"):
        page.click("details summary")
    page.fill("[name='advanced']", json.dumps({"fit": fit}))
    page.fill("[name='name']", name)


def test_presets_progress_and_a_failed_identification(server_factory, browser_page, tmp_path):  # noqa: F811
    screens = _screens(tmp_path)
    server = server_factory().start()
    page, console = browser_page
    page.goto(server.url + "/")
    page.wait_for_selector("body[data-ready='1']", timeout=20_000)

    # presets fill the form, their cost on this server shown before running
    page.wait_for_selector("#preset-buttons button[data-preset='quick']", timeout=60_000)
    presets = httpx.get(f"{server.url}/api/presets", timeout=60).json()
    cost = page.text_content("#preset-cost")
    for name, preset in presets["presets"].items():
        assert f"{name}: {preset['estimate']['text']}" in cost
    page.click("#preset-buttons button[data-preset='quick']")
    quick = presets["presets"]["quick"]["config"]
    assert int(page.input_value("[name='config.n_particles']")) == quick["n_particles"] == 500
    assert int(page.input_value("[name='config.shear_realizations']")) == quick["shear_realizations"]
    assert "particle-steps/s per core" in page.text_content("#preset-cost")
    page.click("#preset-buttons button[data-preset='paper']")
    assert int(page.input_value("[name='config.shear_realizations']")) == 100
    page.screenshot(path=str(screens / "presets.png"), clip={"x": 0, "y": 0, "width": 420, "height": 520})

    # an identification that fails (eq. 21 cannot pass its saturation check),
    # long enough to watch its progress beside the Run button
    config = {**TINY, "n_particles": 150,
              "isotropic": {**TINY["isotropic"], "duration": 0.3, "snapshots": 0},
              "pure_shear": {**TINY["pure_shear"], "duration": 2.0, "snapshots": 2}}
    _fill(page, config, {**TINY["fit"], "anisotropy_min_saturation": 1e6}, "unidentifiable")
    page.check("input[name='validation-path'][value='shear_reversal']")
    page.fill("[name='config.validation_realizations']", "1")
    page.fill("[name='config.validation_time_scale']", "0.1")
    page.click("#submit")
    page.wait_for_function("() => document.querySelector('#submit-progress-text').textContent.includes('realizations done')",
                           timeout=60_000)
    near = page.text_content("#submit-progress-text")
    assert page.is_visible("#submit-progress") and "%" in near and "unidentifiable" in near
    assert "realization" in near
    # the Run button and its progress stay in view at the bottom of the long form
    box = page.locator("#submit-progress").bounding_box()
    assert 0 <= box["y"] <= page.viewport_size["height"]
    page.screenshot(path=str(screens / "progress.png"), clip={"x": 0, "y": max(0, box["y"] - 300), "width": 420,
                                                              "height": 400})
    page.wait_for_function("() => document.querySelector('#submit-progress-text').textContent.includes('left')",
                           timeout=60_000)
    page.wait_for_selector("body[data-drawn]", timeout=180_000)

    run_id = page.evaluate("document.body.dataset.drawn")
    assert page.evaluate("location.search") == f"?run={run_id}"  # the address bar names the open run
    assert page.text_content("#run-state") == "identification failed"
    assert "identification_failed" in page.get_attribute("#run-state", "class")
    assert page.text_content("#runs li .state") == "identification failed"
    fit = httpx.get(f"{server.url}/api/runs/{run_id}/fit", timeout=10).json()
    shown = fit["presentation"]["identification"]
    assert page.is_visible("#outcome-banner")
    assert page.text_content("#outcome-headline") == shown["headline"]
    assert page.text_content("#outcome-advice") == shown["advice"]
    assert "raise the shear strain" in shown["advice"]
    # the validation path was simulated: its ensemble is drawn, without model curves
    traces = page.evaluate("""() => document.getElementById('fig-validation-shear_reversal').data.map(t => t.meta)""")
    assert "mean" in traces and "model" not in traces
    assert "No model curves" in page.text_content(".validation-path[data-path='shear_reversal'] .note")
    page.evaluate("window.scrollTo(0, 0)")
    page.screenshot(path=str(screens / "identification_failed.png"), full_page=False)
    assert console == [], console


def test_frictional_packing_view_is_not_all_rattlers(server_factory, browser_page, tmp_path):  # noqa: F811
    """mu = 0.5, 500 disks: the packing view was all orange and coordination_nonrattler 0."""
    screens = _screens(tmp_path)
    server = server_factory().start()
    config = {"kind": "pure_shear", "n_particles": 500, "shear_realizations": 1, "seed": 2,
              "material": {"mu": 0.5},
              "pure_shear": {"strain": 0.1, "duration": 1.0, "n_records": 20, "snapshots": 3}}
    run = httpx.post(f"{server.url}/api/runs", json={"name": "frictional", "config": config}, timeout=10).json()
    page, console = browser_page
    page.set_viewport_size({"width": 900, "height": 1400})  # the rose title fits at 900 px
    page.goto(f"{server.url}/?run={run['id']}")
    page.wait_for_selector("body[data-packing]", timeout=240_000)
    drawn = page.evaluate("""() => ({disks: +document.getElementById('fig-packing').dataset.disks,
        rattlers: +document.getElementById('fig-packing').dataset.rattlers})""")
    assert drawn["disks"] == 500 and drawn["rattlers"] < 0.25 * drawn["disks"], drawn
    assert "fewer than 2 contacts" in page.text_content("#packing-note")
    curves = httpx.get(f"{server.url}/api/runs/{run['id']}/curves", timeout=10).json()["curves"]["pure_shear"]
    assert min(curves["mean"]["coordination_nonrattler"]) > 2.0
    # the figures follow their cells and the rose title is not clipped: both lines inside the figure
    inside = """() => { const f = document.getElementById('fig-rose'), t = f.querySelector('.gtitle');
        const a = f.getBoundingClientRect(), b = t.getBoundingClientRect();
        return f._fullLayout.width === f.clientWidth && b.left >= a.left && b.right <= a.right; }"""
    page.wait_for_function(inside, timeout=10_000)
    page.locator("#packing-panel").screenshot(path=str(screens / "packing_frictional.png"))
    assert console == [], console


def test_study_view_says_why_points_failed_and_fits_no_exponent_through_two(
        server_factory, browser_page, tmp_path):  # noqa: F811
    screens = _screens(tmp_path)
    server = server_factory().start()
    base = {**TINY, "isotropic": {**TINY["isotropic"], "strain": None}}
    body = {"name": "two pressures", "config": {"base": base, "vary": [
        {"field": "p0", "values": [50, 100]}, {"field": "fit.anisotropy_min_saturation", "values": [0.0, 1e6]}]}}
    study = httpx.post(f"{server.url}/api/studies", json=body, timeout=10).json()
    page, console = browser_page
    page.goto(f"{server.url}/?study={study['id']}")
    page.wait_for_selector("body[data-study]", timeout=240_000)
    study = httpx.get(f"{server.url}/api/studies/{study['id']}", timeout=10).json()
    failed = [p for p in study["points"] if p.get("fit_error")]
    assert len(failed) == 2 and all(p["run_outcome"] == "identification_failed" for p in failed)
    reasons = page.eval_on_selector_all("#study-points tr.failed-point td.bad", "els => els.map(el => el.textContent)")
    assert reasons == [f"identification failed: {p['fit_error']['error_type']}: {p['fit_error']['message']}"
                       for p in failed]
    # two pressures: no exponent, and the figure says why
    B = page.evaluate("""() => { const el = document.getElementById('fig-study-B');
        return {laws: el.data.filter(t => t.meta === 'power-law').length, note: el.dataset.note,
                exponents: +el.dataset.exponents}; }""")
    assert B["laws"] == B["exponents"] == 0 and "needs at least 3" in B["note"]
    page.screenshot(path=str(screens / "study_failed_points.png"), full_page=True)
    assert console == [], console


def test_docs_work_offline_and_numbers_format_alike(server_factory, browser_page, tmp_path):  # noqa: F811
    screens = _screens(tmp_path)
    server = server_factory().start()
    page, console = browser_page
    blocked = []

    def only_this_server(route):
        if route.request.url.startswith(server.url):
            route.continue_()
        else:
            blocked.append(route.request.url)
            route.abort()

    page.route("**/*", only_this_server)
    page.goto(server.url + "/docs")
    page.wait_for_selector(".swagger-ui .info .title", timeout=30_000)
    assert "biaxdem" in page.text_content(".swagger-ui .info .title")
    assert page.locator(".opblock").count() > 10 and blocked == []
    page.screenshot(path=str(screens / "docs_offline.png"))
    # the page's own formatter (plot legends) is the report's
    page.goto(server.url + "/")
    page.wait_for_selector("body[data-ready='1']", timeout=20_000)
    values = [0.00785, 0.785, 12.3456, 12345.6, 123456.0, 1.234e-4, -19.8, 0.0, 3.14159e7, 1e-3, 99999.4]
    js = page.evaluate("""async (values) => { const { fmt } = await import('/static/units.js');
        return values.map(v => fmt(v)).concat(values.map(v => fmt(v, 3))); }""", values)
    assert js == [number(v) for v in values] + [number(v, 3) for v in values]
    assert console == [], console
