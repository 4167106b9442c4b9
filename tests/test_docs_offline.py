"""/docs renders in headless Chromium with every non-loopback request blocked (issue 8
item 8): Swagger UI's assets come from the package, not a CDN; with a token they are
reached with the session cookie, as /docs is."""

from urllib.parse import urlsplit

import httpx
import pytest

from browser_harness import browser  # noqa: F401  (the browser fixture)
from service_harness import Service

pytestmark = pytest.mark.integration

TOKEN = "docs-token"





def offline_context(browser):
    """A context whose every request to a host other than the loopback is aborted;
    returns (context, blocked URLs, console errors)."""
    context = browser.new_context(viewport={"width": 1300, "height": 900})
    blocked, errors = [], []

    def only_loopback(route):
        host = urlsplit(route.request.url).hostname
        if host in ("127.0.0.1", "localhost", "::1"):
            route.continue_()
        else:
            blocked.append(route.request.url)
            route.abort("internetdisconnected")

    context.route("**/*", only_loopback)
    context.on("page", lambda page: page.on(
        "console", lambda m: m.type == "error" and errors.append(m.text)))
    return context, blocked, errors


def assert_swagger_renders(page, url):
    page.goto(url + "/docs")
    page.wait_for_selector(".swagger-ui .info .title", timeout=20_000)
    assert "wetdem" in page.inner_text(".swagger-ui .info .title")
    page.wait_for_selector(".opblock", timeout=20_000)
    paths = page.locator(".opblock-summary-path").all_inner_texts()
    assert any("/v1/jobs" in p for p in paths) and any("/v1/sweeps" in p for p in paths)
    assert page.locator(".opblock").count() >= 15


def test_docs_render_without_internet(browser, tmp_path):
    svc = Service(tmp_path).start()
    context, blocked, errors = offline_context(browser)
    try:
        page = context.new_page()
        assert_swagger_renders(page, svc.url)
        assert blocked == [], f"the docs asked for outside resources: {blocked}"
        assert errors == [], errors
        assert httpx.get(svc.url + "/redoc").status_code == 404     # not offered
    finally:
        context.close()
        svc.stop()


def test_docs_with_a_token_render_after_sign_in(browser, tmp_path):
    svc = Service(tmp_path, env={"WETDEM_API_TOKEN": TOKEN}).start()
    context, blocked, errors = offline_context(browser)
    try:
        assert httpx.get(svc.url + "/docs/assets/swagger-ui-bundle.js").status_code == 401
        page = context.new_page()
        page.goto(svc.url + "/login?next=/docs")
        page.fill("input[name=token]", TOKEN)
        with page.expect_navigation():
            page.click("button[type=submit]")
        assert page.url == svc.url + "/docs"
        assert_swagger_renders(page, svc.url)
        assert blocked == [] and errors == [], (blocked, errors)
        # the sign-out button on the pages ends the session
        page.goto(svc.url + "/")
        with page.expect_navigation():
            page.click("form.logout button")
        assert page.url.startswith(svc.url + "/login")
        assert context.cookies() == []
    finally:
        context.close()
        svc.stop()
