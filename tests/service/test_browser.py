"""The page in headless Chromium (Debian's package, driven by Playwright for
Python through ``executable_path``; never a downloaded browser): prefilled
form, a submitted tiny run with two validation paths, figures with simulation
and model traces, the validation figures, error table and diagnosis, a field
error shown beside its input, the packing view (disks, contact segments with
their periodic images, the normal rose) and no console error."""
from __future__ import annotations

import json
import math
import shutil

import httpx
import pytest

from svc_helpers import TINY

#: found on PATH as .ci/run finds it (`command -v chromium`), wherever the system installs it
CHROMIUM = shutil.which("chromium")
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]

pytestmark = pytest.mark.skipif(CHROMIUM is None,
                                reason="chromium is not on PATH: install Debian's chromium package "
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


def _clip(x0, y0, x1, y1, Lx, Ly):
    """Liang-Barsky: does the segment have a piece of positive length inside the box?"""
    t0, t1 = 0.0, 1.0
    dx, dy = x1 - x0, y1 - y0
    for p, q in ((-dx, x0), (dx, Lx - x0), (-dy, y0), (dy, Ly - y0)):
        if p == 0:
            if q < 0:
                return False
        else:
            t = q / p
            if p < 0:
                t0 = max(t0, t)
            else:
                t1 = min(t1, t)
    return t0 < t1


def expected_drawing(snap) -> dict:
    """What the packing view must draw for ``snap``: disks, rattlers, contacts,
    clipped segment pieces (x_i -> x_i - branch in every box image), contacts
    across the boundary, and the fabric ratio of the unweighted normals."""
    Lx, Ly = snap["Lx"], snap["Ly"]
    pieces = crossing = 0
    fxx = fyy = 0.0
    for i, (lx, ly) in zip(snap["contact_i"], snap["branch"]):
        xi, yi = snap["pos"][i]
        here = sum(_clip(xi + sx, yi + sy, xi - lx + sx, yi - ly + sy, Lx, Ly)
                   for sx in (0.0, -Lx, Lx) for sy in (0.0, -Ly, Ly))
        pieces += here
        crossing += here > 1
        length = math.hypot(lx, ly)
        fxx += (lx / length) ** 2
        fyy += (ly / length) ** 2
    return {"disks": len(snap["radius"]), "rattlers": sum(snap["rattler"]), "contacts": len(snap["force"]),
            "segments": pieces, "crossing": crossing, "normals": 2 * len(snap["force"]),
            "anisotropy": (fxx - fyy) / (fxx + fyy)}


def _drawn(page) -> dict:
    return page.evaluate("""() => {
        const p = document.getElementById('fig-packing').dataset, r = document.getElementById('fig-rose').dataset;
        const traces = document.getElementById('fig-packing').data;
        const nulls = (t) => t.x.filter(v => v === null).length;
        return {disks: +p.disks, rattlers: +p.rattlers, contacts: +p.contacts, segments: +p.segments,
                crossing: +p.crossing, normals: +r.normals, anisotropy: +r.anisotropy,
                outlines: traces.filter(t => t.meta === 'disks' || t.meta === 'rattlers')
                                .reduce((n, t) => n + nulls(t), 0),
                images: +p.diskImages,
                lines: traces.filter(t => String(t.meta).startsWith('force-')).reduce((n, t) => n + nulls(t), 0),
                rose: document.getElementById('fig-rose').data[0].r.reduce((a, b) => a + b, 0)};
    }""")


def check_packing_view(page, server, run_id, k):
    """The view shows snapshot k as the snapshot JSON says it must."""
    page.wait_for_selector(f"body[data-packing='{k}']", timeout=20_000)
    snap = httpx.get(f"{server.url}/api/runs/{run_id}/snapshots/{k}", timeout=10).json()
    want = expected_drawing(snap)
    got = _drawn(page)
    for key in ("disks", "rattlers", "contacts", "segments", "crossing", "normals"):
        assert got[key] == want[key], (key, got, want)
    assert got["anisotropy"] == pytest.approx(want["anisotropy"], abs=1e-12)
    assert got["outlines"] == got["disks"] + got["images"]  # each disk once, plus its images at the edges
    assert got["lines"] == got["segments"] and got["rose"] == got["normals"]
    assert got["crossing"] > 0  # a small periodic packing always has contacts across the boundary
    return snap


def _leaf(tree, dotted):
    for key in dotted.split("."):
        tree = tree[key]
    return tree


def check_form_shows_defaults(page, server):
    """Every config input of the form holds its value of /api/defaults (the
    page's only source of defaults): numbers equal, null as an empty field."""
    defaults = httpx.get(f"{server.url}/api/defaults", timeout=10).json()
    shown = page.eval_on_selector_all("[name^='config.']", "els => els.map(el => [el.name, el.value])")
    assert len(shown) >= 20, shown
    for name, value in shown:
        want = _leaf({"config": defaults}, name)
        if want is None:
            assert value == "", (name, value)
        elif isinstance(want, str):
            assert value == want, (name, value, want)
        else:
            assert float(value) == want, (name, value, want)
    return defaults


def test_page_runs_and_draws_a_tiny_identification(server_factory, browser_page, tmp_path):
    server = server_factory().start()
    page, console = browser_page
    page.goto(server.url + "/")
    page.wait_for_selector("body[data-ready='1']", timeout=20_000)

    # prefilled from /api/defaults
    assert page.input_value("[name='config.n_particles']") == "1000"
    assert page.input_value("[name='config.material.k']") == "10000"
    check_form_shows_defaults(page, server)
    # units on the labels come from /api/schema
    units = httpx.get(f"{server.url}/api/schema", timeout=10).json()["fields"]
    assert page.text_content("label:has([name='config.p0']) .caption") == f"p0 [{units['p0']['unit']}]"
    assert page.text_content("label:has([name='config.material.gamma_p']) .caption") == "gamma_p [N s/m]"

    # a field error shows beside its field (the 422 loc mapped to the input) ...
    # (and one of a field that only the advanced JSON sets, beside that textarea)
    page.fill("[name='config.material.r_min']", "0.05")
    page.click("details summary")
    page.fill("[name='advanced']", json.dumps({"fit": {"plateau_tolerance": -1}}))
    page.click("#submit")
    page.wait_for_function(  # a function: a string predicate would need eval, which the page's CSP refuses
        "() => document.querySelector(\"[data-error-for='config.material.r_min']\").textContent.length > 0")
    assert "r_max" in page.text_content("[data-error-for='config.material.r_min']")
    assert page.get_attribute("[name='config.material.r_min']", "aria-invalid") == "true"
    assert "fit.plateau_tolerance" in page.text_content("[data-error-for='advanced']")
    assert page.locator("#runs li").count() == 0
    page.fill("[name='config.material.r_min']", "0.0037")
    page.fill("[name='advanced']", "")
    # the validation paths are the solver's catalogue, as checkboxes; one on a
    # kind without identification is refused beside them
    builtin = httpx.get(f"{server.url}/api/schema", timeout=10).json()["validation_paths"]
    boxes = page.eval_on_selector_all("input[name='validation-path']", "els => els.map(el => [el.value, el.checked])")
    assert boxes == [[name, False] for name in builtin]
    page.select_option("[name='config.kind']", "isotropic")
    page.check("input[name='validation-path'][value='iso_unloading']")
    page.click("#submit")
    page.wait_for_function(
        "() => document.querySelector(\"[data-error-for='config.validation']\").textContent.length > 0")
    assert "identification" in page.text_content("[data-error-for='config.validation']")
    assert page.locator("#runs li").count() == 0
    page.select_option("[name='config.kind']", "identification")
    page.uncheck("input[name='validation-path'][value='iso_unloading']")
    # the 422 above is expected; it is the only resource error the page may log
    console[:] = [c for c in console if "status of 422" not in c[1]]

    # ... then a tiny run goes through
    for name in ("n_particles", "iso_realizations", "shear_realizations", "seed"):
        page.fill(f"[name='config.{name}']", str(TINY[name]))
    for test in ("isotropic", "pure_shear"):
        for field in ("strain", "duration", "n_records"):
            page.fill(f"[name='config.{test}.{field}']", str(TINY[test][field]))
    assert page.input_value("[name='config.pure_shear.snapshots']") == "11"  # the default
    page.fill("[name='config.isotropic.snapshots']", "3")
    page.fill("[name='config.pure_shear.snapshots']", "5")
    page.fill("[name='advanced']", json.dumps({"fit": TINY["fit"]}))
    page.fill("[name='name']", "browser")
    paths = ["shear_reversal", "biaxial"]
    for name in paths:
        page.check(f"input[name='validation-path'][value='{name}']")
    page.fill("[name='config.validation_realizations']", "2")
    page.fill("[name='config.validation_time_scale']", "0.1")
    page.click("#submit")
    page.wait_for_selector("body[data-drawn]", timeout=90_000)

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

    # the small-strain zoom: one 2G secant per fit window; the anisotropy
    # figure: the initial-slope line and the saturation level
    run_id = page.evaluate("document.body.dataset.drawn")
    fit = httpx.get(f"{server.url}/api/runs/{run_id}/fit", timeout=10).json()["fit"]
    zoom = _traces(page, "fig-shear-zoom")
    assert sum(t["meta"] == "G-window" for t in zoom) == len(fit["diagnostics"]["G_windows"]) == 3
    assert {"band", "mean", "single", "model"} <= {t["meta"] for t in zoom}
    assert {"initial-slope", "saturation"} <= anisotropy

    # the validation: one figure per path (biaxial with sigma_yy and eps_v), every
    # curve on the path's whole grid; the error table: both identification
    # tests, then each path; the diagnosis of sigma_v in pure shear
    config = httpx.get(f"{server.url}/api/runs/{run_id}", timeout=10).json()["config"]
    assert [p["name"] for p in config["validation"]] == paths
    validation = httpx.get(f"{server.url}/api/runs/{run_id}/validation", timeout=10).json()["validation"]
    assert page.eval_on_selector_all(".validation-path", "els => els.map(el => el.dataset.path)") == paths
    for path, panels in zip(config["validation"], (2, 4)):
        traces = _traces(page, f"fig-validation-{path['name']}")
        points = path["n_records"] + 1
        assert len(validation[path["name"]]["curves"]["strain"]) == points
        for meta in ("single", "mean", "model"):
            assert sum(t["meta"] == meta for t in traces) == panels, (meta, traces)
        assert sum(t["meta"] == "band" for t in traces) == 2 * panels
        assert all(t["n"] == points for t in traces), traces
    biaxial_axes = page.evaluate("""() => { const l = document.getElementById('fig-validation-biaxial').layout;
        return [l.yaxis3.title.text, l.yaxis4.title.text, l.xaxis.title.text]; }""")
    assert biaxial_axes[0].startswith("sigma_yy") and biaxial_axes[1].startswith("eps_v")
    assert "eps_yy" in biaxial_axes[2]
    rows = page.eval_on_selector_all("#error-table tbody tr",
                                     "els => els.map(el => [el.dataset.set, el.children.length])")
    assert rows == [["isotropic", 8], ["pure_shear", 8], ["shear_reversal", 8], ["biaxial", 8]]
    biaxial_row = page.eval_on_selector_all("#error-table tbody tr[data-set='biaxial'] td",
                                            "els => els.map(el => el.textContent)")
    assert biaxial_row[3] != "–" and biaxial_row[6] != "–"  # eps_v error and band: its sigma_xx is held
    shear_row = page.eval_on_selector_all("#error-table tbody tr[data-set='shear_reversal'] td",
                                          "els => els.map(el => el.textContent)")
    want = validation["shear_reversal"]["error"]["sigma_v"]
    assert shear_row[1].endswith("%") and float(shear_row[1][:-1]) == pytest.approx(100 * want, rel=5e-3)
    assert shear_row[3] == "–"
    assert {t["meta"] for t in _traces(page, "fig-diagnosis")} == {"dsigma_v_dgamma_sim", "A_c_sim", "model"}
    assert "d σ_v = A d γ" in page.text_content("#diagnosis-note")

    # the model variants: the ranking table (a row per variant, a cell per curve
    # set, the biaxial one with eps_v and its sign) and the selector, which puts
    # the chosen variant's curve on the validation figures
    models = httpx.get(f"{server.url}/api/runs/{run_id}/models", timeout=10).json()["models"]
    ranking = page.eval_on_selector_all("#ranking-table tbody tr",
                                        "els => els.map(el => [el.dataset.variant, el.children.length])")
    assert ranking == [[name, 1 + len(models["curve_sets"]) + 2] for name in models["variants"]]
    assert "eps_v" in page.text_content("#ranking-table tbody tr[data-variant='dilatancy'] td[data-set='biaxial']")
    page.select_option("#variant-select", "dilatancy")
    page.wait_for_function("() => document.getElementById('fig-validation-biaxial').layout.title.text.includes('dilatancy')",
                           timeout=20_000)
    shown = page.evaluate("""() => document.getElementById('fig-validation-biaxial').data
        .filter((t) => t.meta === 'model').map((t) => Array.from(t.y))""")
    want = models["variants"]["dilatancy"]["predictions"]["biaxial"]
    assert shown[0] == pytest.approx(want["sigma_v"], rel=1e-12)
    page.select_option("#variant-select", models["selected"])

    # the packing view: the last pure-shear snapshot first, then the slider and the test selector
    listing = httpx.get(f"{server.url}/api/runs/{run_id}/snapshots", timeout=10).json()["snapshots"]
    assert [s["test"] for s in listing] == ["isotropic"] * 3 + ["pure_shear"] * 5
    assert page.is_visible("#packing-panel")
    assert page.eval_on_selector("#snap-slider", "el => [el.min, el.max, el.value]") == ["0", "4", "4"]
    check_packing_view(page, server, run_id, 7)
    page.screenshot(path=str(tmp_path / "page.png"), full_page=True)
    page.locator("#packing-panel").screenshot(path=str(tmp_path / "packing.png"))
    page.eval_on_selector("#snap-slider", "el => { el.value = '1'; el.dispatchEvent(new Event('input')); }")
    check_packing_view(page, server, run_id, 4)
    assert "γ = " in page.text_content("#snap-label")
    page.select_option("#snap-test", "isotropic")
    check_packing_view(page, server, run_id, 2)
    assert page.eval_on_selector("#snap-slider", "el => el.max") == "2"
    assert "ε_v" in page.text_content("#snap-label")

    # the Defaults button puts back exactly /api/defaults; reopening the run
    # from the list loads its config into the form ...
    page.click("#reset")
    check_form_shows_defaults(page, server)
    page.click("#runs li")
    page.wait_for_function("() => document.querySelector(\"[name='config.n_particles']\").value === '%d'"
                           % TINY["n_particles"], timeout=20_000)
    assert page.input_value("[name='name']") == "browser"
    assert page.input_value("[name='config.pure_shear.snapshots']") == "5"
    assert page.eval_on_selector_all("input[name='validation-path']:checked", "els => els.map(el => el.value)") == paths
    # ... and Defaults puts the defaults back
    page.click("#reset")
    check_form_shows_defaults(page, server)
    assert page.locator("input[name='validation-path']:checked").count() == 0

    assert (tmp_path / "page.png").stat().st_size > 10_000
    assert (tmp_path / "packing.png").stat().st_size > 10_000
    assert console == [], console
