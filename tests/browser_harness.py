"""Headless Chromium for the page tests (Playwright): the `browser` fixture, a watcher of
console errors and failed requests, and optional screenshots (WETDEM_PAGE_SCREENSHOTS).

Debian's `chromium` at /usr/bin/chromium, or WETDEM_CHROMIUM=path. Test modules import
the fixture: `from browser_harness import browser  # noqa: F401`.
"""

import os
import shutil
from pathlib import Path

import pytest

# .ci/run installs Chromium and sets WETDEM_REQUIRE_BROWSER=1: there these tests may not
# skip; elsewhere they skip without Playwright or Chromium
REQUIRED = os.environ.get("WETDEM_REQUIRE_BROWSER") == "1"
if REQUIRED:
    import playwright.sync_api as sync_api
else:
    sync_api = pytest.importorskip("playwright.sync_api")

CHROMIUM = os.environ.get("WETDEM_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic"]


@pytest.fixture(scope="module")
def browser():
    if not Path(CHROMIUM).exists():
        if REQUIRED:
            pytest.fail(f"no Chromium at {CHROMIUM}, and WETDEM_REQUIRE_BROWSER=1")
        pytest.skip(f"no Chromium at {CHROMIUM} (apt-get install chromium)")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


class Watch:
    """Console errors, page errors and failed requests of every page of a context."""

    def __init__(self, context):
        self.errors, self.failed = [], []
        context.on("page", self.attach)

    def attach(self, page):
        page.on("console", lambda m: m.type == "error" and
                self.errors.append(f"{page.url}: console: {m.text}"))
        page.on("pageerror", lambda e: self.errors.append(f"{page.url}: exception: {e}"))
        page.on("requestfailed", self.request_failed)
        page.on("response", lambda r: r.status >= 400 and
                self.failed.append(f"{r.request.method} {r.url}: HTTP {r.status}"))

    def request_failed(self, req):
        # a poll or an image cut short by leaving or reloading the page is the browser's
        # choice, not a failure (a server error arrives as a response >= 400; the tests
        # check that the images of the page left standing loaded: assert_images_loaded)
        if req.failure == "net::ERR_ABORTED" and req.resource_type in ("fetch", "image"):
            return
        self.failed.append(f"{req.method} {req.url}: {req.failure}")

    def clear(self):
        self.errors.clear()
        self.failed.clear()

    def assert_clean(self):
        assert not self.errors, self.errors
        assert not self.failed, self.failed


def shot(page, name):
    out = os.environ.get("WETDEM_PAGE_SCREENSHOTS")
    if out:
        Path(out).mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(Path(out) / f"{name}.png"), full_page=True)
