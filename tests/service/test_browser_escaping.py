"""User text in the page: a run's name reaches plotly's legend as the characters
typed, never as markup, under the service's Content-Security-Policy (headless
Chromium, the fixtures of ``test_browser``)."""
from __future__ import annotations

import httpx

from svc_helpers import tiny, wait_for
from test_browser import browser_page  # noqa: F401 - the fixture

EVIL = '<a href="https://evil.example/phish">CLICK ME</a>'


def test_run_name_with_markup_is_shown_as_text_in_the_overlay(server_factory, browser_page):  # noqa: F811
    server = server_factory().start()
    page, console = browser_page
    with httpx.Client(base_url=server.url, timeout=10) as api:
        ids = [api.post("/api/runs", json={"name": name, "config": tiny()}).json()["id"] for name in (EVIL, "plain")]
        for run_id in ids:
            assert wait_for(api, run_id, timeout=120)["status"] == "succeeded"
        policy = api.get("/").headers["content-security-policy"]
    assert "default-src 'self'" in policy and "script-src 'self';" in policy
    page.goto(server.url + "/")
    page.wait_for_selector("body[data-ready='1']", timeout=20_000)
    page.wait_for_selector("#runs li >> nth=1 >> input.overlay-pick", timeout=20_000)
    assert page.inner_text("#runs li >> nth=1").startswith(EVIL)  # the list shows it as text (newest first)
    for k in (0, 1):
        page.check(f"#runs li >> nth={k} >> input.overlay-pick")
    page.click("#overlay-button")
    page.wait_for_selector("body[data-overlay='2']", timeout=20_000)
    legend = page.evaluate("() => [...document.querySelectorAll('#fig-overlay .legendtext')]"
                           ".map(el => el.textContent).join('\\n')")
    assert EVIL in legend, legend
    assert page.locator("#fig-overlay .legend a").count() == 0
    assert page.locator("a[href*='evil.example']").count() == 0
    assert console == [], console
