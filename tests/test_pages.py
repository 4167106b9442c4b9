"""The HTML pages in a real headless Chromium (Playwright), against a real service and
worker: the lists with live progress, a sweep with its summary and figures, a job with its
results and figures; and the login form when the service has an API token.

Needs Playwright for Python and a Chromium (Debian's `chromium` at /usr/bin/chromium, or
WETDEM_CHROMIUM=path). Set WETDEM_PAGE_SCREENSHOTS=DIR to keep screenshots of the pages.
"""

import time

import httpx
import pytest

from browser_harness import Watch, browser, shot  # noqa: F401  (the browser fixture)
from service_harness import Service, tiny_spec

pytestmark = pytest.mark.integration

TOKEN = "s3cret"
NAME = 'tiny <img src=x> & "co"'          # must show literally, never as markup
ALL_IMAGES_LOADED = "Array.from(document.images).every(i => i.complete)"


# ------------------------------------------------------------------ fixtures


@pytest.fixture(scope="module")
def live(browser, tmp_path_factory):
    """An open service, a page opened on it before anything was submitted, then a sweep
    of two tiny jobs submitted and run while that page (and the sweep's page) are open."""
    svc = Service(tmp_path_factory.mktemp("pages")).start()
    context = browser.new_context(viewport={"width": 1300, "height": 900})
    watch = Watch(context)
    try:
        index = context.new_page()
        index.goto(svc.url + "/")
        index.wait_for_selector("#sweeps tr[data-empty]:not([hidden])")
        r = svc.post("/v1/sweeps", {"name": NAME, "base": tiny_spec(1),
                                    "grid": {"specimen.seed": [1, 2]}})
        assert r.status_code == 201, r.text
        sweep = r.json()
        # the new sweep and its jobs appear without a reload, queued
        row = f'#sweeps tr[data-id="{sweep["id"]}"]'
        index.wait_for_selector(row, timeout=15_000)
        for jid in sweep["job_ids"]:
            index.wait_for_selector(f'#jobs tr[data-id="{jid}"]', timeout=15_000)
        assert index.text_content(f"{row} [data-f=state]") == "queued"
        sweep_page = context.new_page()
        sweep_page.goto(f"{svc.url}/sweeps/{sweep['id']}")
        assert sweep_page.get_attribute("body", "data-state") == "queued"
        svc.start_worker(concurrency=2)
        done = svc.wait_sweep(sweep["id"])
        assert done["state"] == "succeeded", done
        yield svc, context, watch, sweep, index, sweep_page
    finally:
        context.close()
        svc.stop()


@pytest.fixture(scope="module")
def guarded(browser, tmp_path_factory):
    """A service with an API token (its worker with the worker token) and one succeeded
    job."""
    env = {"WETDEM_API_TOKEN": TOKEN, "WETDEM_WORKER_TOKEN": "pages-worker-token"}
    svc = Service(tmp_path_factory.mktemp("pages_token"), env=env)
    svc.start()
    try:
        svc.client.headers["Authorization"] = f"Bearer {TOKEN}"
        svc.start_worker(concurrency=1)
        r = svc.post("/v1/jobs", {"spec": tiny_spec(3)})
        assert r.status_code == 201, r.text
        job = svc.wait_job(r.json()["id"])
        assert job["state"] == "succeeded", job
        yield svc, job
    finally:
        svc.stop()


def assert_images_loaded(page, at_least=1, timeout=180_000):
    page.wait_for_function(ALL_IMAGES_LOADED, timeout=timeout)
    images = page.evaluate("Array.from(document.images).map(i => "
                           "({src: i.getAttribute('src'), w: i.naturalWidth}))")
    assert len(images) >= at_least, images
    broken = [i for i in images if not i["w"]]
    assert not broken, broken
    return [i["src"] for i in images]


# ------------------------------------------------------------------ the open service


def test_index_updates_in_place_and_lists_the_sweep(live):
    svc, context, watch, sweep, index, _ = live
    row = f'#sweeps tr[data-id="{sweep["id"]}"]'
    # the page opened before the sweep existed follows it to the end by polling
    index.wait_for_function(
        f"document.querySelector('{row} [data-f=state]').textContent === 'succeeded'",
        timeout=20_000)
    assert index.inner_text(f"{row} [data-f=pct]") == "100%"
    assert index.inner_text(f"{row} [data-f=counts]") == "2 jobs · 2 succeeded"
    for jid in sweep["job_ids"]:
        index.wait_for_function(
            f"document.querySelector('#jobs tr[data-id=\"{jid}\"] [data-f=state]')"
            f".textContent === 'succeeded'", timeout=20_000)
    assert index.inner_text(f"{row} [data-f=name]") == NAME
    # and a fresh load renders the same
    page = context.new_page()
    page.goto(svc.url + "/")
    assert page.title().startswith("Sweeps and jobs")
    assert page.inner_text(f"{row} [data-f=name]") == NAME
    assert page.text_content(f"{row} [data-f=state]") == "succeeded"
    assert page.locator("#jobs tbody tr[data-id]").count() == 2
    assert page.locator("img").count() == 0          # the name was not parsed as HTML
    page.wait_for_timeout(2_500)                      # at least one poll
    assert page.inner_text("#live").startswith("live")
    shot(page, "index")
    page.close()
    watch.assert_clean()


def test_sweep_page_shows_the_summary_and_figures(live):
    svc, context, watch, sweep, _, sweep_page = live
    # the page opened while queued reloads itself when the sweep is done
    sweep_page.wait_for_function("document.body.dataset.state === 'succeeded'",
                                 timeout=30_000)
    sweep_page.wait_for_load_state("load")
    assert_images_loaded(sweep_page, at_least=2)
    page = context.new_page()
    page.goto(f"{svc.url}/sweeps/{sweep['id']}")
    assert page.inner_text("h1") == NAME
    rows = page.locator("#summary tbody tr")
    assert rows.count() == 2
    headers = page.inner_text("#summary thead")
    for h in ("Job", "seed", "σv = 0.1 MPa", "Δe", "K0 before", "K0 after",
              "particles after", "fractal B"):
        assert h in headers, (h, headers)
    first = rows.nth(0).text_content()
    assert sweep["job_ids"][0] in first and "succeeded" in first
    seeds = [rows.nth(k).locator("td.param").inner_text() for k in range(2)]
    assert seeds == ["1", "2"]
    # numbers at 4 significant digits at most
    import re

    for k in range(2):
        for cell in rows.nth(k).locator("td.num").all_inner_texts():
            digits = re.sub(r"×10.*", "", cell).replace("−", "").replace(".", "")
            assert len(digits.lstrip("0")) <= 4, cell
    # the CSV link works
    href = page.get_attribute("a[download]", "href")
    assert href.endswith("format=csv")
    csv = svc.get(href)
    assert csv.status_code == 200 and len(csv.text.strip().splitlines()) == 3
    srcs = assert_images_loaded(page, at_least=2)
    assert sorted(s for s in srcs if s.startswith("/v1/jobs/")) == sorted(
        f"/v1/jobs/{j}/plots/compression.png" for j in sweep["job_ids"])
    # the trend figures above the table, loaded (replicate mean ± 95 % CI over the seeds)
    trends = [s for s in srcs if s.startswith(f"/v1/sweeps/{sweep['id']}/plots/trend_")]
    assert f"/v1/sweeps/{sweep['id']}/plots/trend_delta_e.png" in trends, srcs
    assert page.locator("#trends img.trend").count() == len(trends) >= 3
    widths = page.evaluate("Array.from(document.querySelectorAll('#trends img'))"
                           ".map(i => i.naturalWidth)")
    assert all(w == 660 for w in widths), widths
    assert "95 % CI" in page.inner_text("#trends")
    assert page.locator("#summary th", has_text="Flags").count() == 1
    # the job links
    assert page.locator(f'#summary a[href="/jobs/{sweep["job_ids"][1]}"]').count() == 1
    shot(page, "sweep")
    # the mean over the seeds
    page.click("p.links a:has-text('mean over')")   # the view link, not a caption
    page.wait_for_selector("#summary.aggregate")
    assert page.locator("#summary tbody tr").count() == 1
    assert "±" in page.inner_text("#summary tbody")
    assert "mean ± 95 % CI half-width" in page.inner_text("#summary thead")
    assert_images_loaded(page, at_least=2)   # its figures too, before the page closes
    page.close()
    watch.assert_clean()


def test_job_page_shows_results_and_every_figure(live):
    svc, context, watch, sweep, _, _ = live
    jid = sweep["job_ids"][0]
    names = svc.get(f"/v1/jobs/{jid}/plots").json()["plots"]
    assert "compression" in names and len(names) > 3
    page = context.new_page()
    page.goto(f"{svc.url}/jobs/{jid}")
    assert jid in page.inner_text("h1")
    assert page.text_content(".title [data-f=state]") == "succeeded"
    srcs = assert_images_loaded(page, at_least=len(names))
    assert sorted(srcs) == sorted(f"/v1/jobs/{jid}/plots/{n}.png" for n in names)
    table = page.locator("#results")
    assert table.locator("tbody tr").count() == 1
    head = table.locator("thead").inner_text()
    for h in ("σv [MPa]", "e before", "e after", "Δe", "K0", "Particles", "breakage events",
              "Fractal", "a", "b", "c", "eq. 10 after"):
        assert h in head, (h, head)
    summary = svc.get(f"/v1/jobs/{jid}/results").json()["wetting"][0]
    cells = table.locator("tbody td").all_inner_texts()
    assert cells[0] == "0.1" and cells[1] == "lubrication"
    assert cells[2] == f"{summary['e_before']:.4g}"
    assert cells[5] == f"{summary['k0_before']:.4g}".replace("-", "−")
    assert cells[8] == str(summary["n_particles_before"])
    # the downloads
    for text, path in (("HDF5", f"/v1/jobs/{jid}/hdf5"), ("results (JSON)",
                                                         f"/v1/jobs/{jid}/results")):
        link = page.locator(f"a:has-text('{text}')")
        assert link.get_attribute("href") == path
        assert svc.get(path).status_code == 200
    # the breadcrumb leads back to the sweep, by name
    assert page.locator(f'header a[href="/sweeps/{sweep["id"]}"]').inner_text() == NAME
    shot(page, "job")
    page.close()
    watch.assert_clean()


def test_unknown_ids_get_a_404_page(live):
    svc = live[0]
    for path, text in (("/jobs/jnothing", "No job jnothing"),
                       ("/sweeps/s<b>x", "No sweep s&lt;b&gt;x")):
        r = svc.get(path, headers={"Accept": "text/html"})
        assert r.status_code == 404 and r.headers["content-type"].startswith("text/html")
        assert text in r.text
        assert "<b>x" not in r.text


def test_login_without_a_token_goes_home(live):
    svc = live[0]
    r = svc.get("/login?next=/jobs/x", headers={"Accept": "text/html"})
    assert r.status_code == 303 and r.headers["location"] == "/"
    assert svc.post("/login", content=b"token=x").status_code == 303


# ------------------------------------------------------------------ with a token


def test_the_api_needs_the_token(guarded):
    svc, _job = guarded
    with httpx.Client(base_url=svc.url, timeout=30) as c:
        assert c.get("/v1/jobs").status_code == 401
        assert c.get("/v1/jobs", headers={"Authorization": f"Bearer {TOKEN}"}).status_code == 200
        assert c.get("/v1/jobs", headers={"Authorization": "Bearer wrong"}).status_code == 401
        assert c.get("/healthz").status_code == 200
        # the pages and static files too; the login form is open
        assert c.get("/static/app.js").status_code == 401
        r = c.get("/", headers={"Accept": "text/html"})
        assert r.status_code == 303 and r.headers["location"] == "/login?next=/"
        form = c.get("/login")
        assert form.status_code == 200 and 'type="password"' in form.text
        # a wrong token, then `next` only ever leads to this site
        r = c.post("/login", content=b"token=nope&next=/jobs",
                   headers={"Content-Type": "application/x-www-form-urlencoded"})
        assert r.status_code == 401 and "not the service" in r.text
        assert "set-cookie" not in r.headers
        for nxt, where in (("/jobs/x?y=1", "/jobs/x?y=1"), ("https://evil.example/", "/"),
                           ("//evil.example/", "/"), ("/\\evil.example", "/"),
                           ("javascript:alert(1)", "/"), ("", "/")):
            body = httpx.QueryParams({"token": TOKEN, "next": nxt})
            r = c.post("/login", content=str(body).encode(),
                       headers={"Content-Type": "application/x-www-form-urlencoded"})
            assert r.status_code == 303 and r.headers["location"] == where, (nxt, r.headers)
        cookie = r.headers["set-cookie"]
        assert "HttpOnly" in cookie and "SameSite=strict" in cookie.replace("Strict", "strict")
        assert "Path=/" in cookie and "Max-Age=43200" in cookie and "Secure" not in cookie


def test_login_in_the_browser(browser, guarded):
    svc, job = guarded
    context = browser.new_context(viewport={"width": 1300, "height": 900})
    watch = Watch(context)
    try:
        page = context.new_page()
        page.goto(f"{svc.url}/jobs/{job['id']}")
        assert page.url == f"{svc.url}/login?next=/jobs/{job['id']}"
        assert page.locator("input[type=password]").count() == 1
        watch.assert_clean()           # the login form loads nothing behind the token
        # a wrong token: the form again, with the error, status 401
        page.fill("input[name=token]", "wrong")
        with page.expect_response(lambda r: r.request.method == "POST") as resp:
            page.click("button[type=submit]")
        assert resp.value.status == 401
        assert "not the service's API token" in page.inner_text("[role=alert]")
        assert context.cookies() == []
        page.wait_for_timeout(300)     # let the console report the 401 ...
        watch.clear()                  # ... which was the point
        # the right token: to the job's page, with its figures
        page.fill("input[name=token]", TOKEN)
        with page.expect_navigation():
            page.click("button[type=submit]")
        assert page.url == f"{svc.url}/jobs/{job['id']}"
        assert_images_loaded(page, at_least=4)
        assert page.locator("#results tbody tr").count() == 1
        (cookie,) = context.cookies()
        assert cookie["name"] == "wetdem_session"
        assert cookie["httpOnly"] is True and cookie["sameSite"] == "Strict"
        assert cookie["path"] == "/" and cookie["expires"] > time.time() + 11 * 3600
        assert page.evaluate("document.cookie") == ""      # not readable by scripts
        # the index page's polls go through with the cookie
        page.goto(svc.url + "/")
        assert page.locator(f'#jobs tr[data-id="{job["id"]}"]').count() == 1
        page.wait_for_function("document.getElementById('live').textContent"
                               ".startsWith('live ·')", timeout=10_000)
        watch.assert_clean()
    finally:
        context.close()
