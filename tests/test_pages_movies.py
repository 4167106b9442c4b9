"""The job page plays the movie of a job's snapshots (headless Chromium, a real service
and worker): the player waits while the service renders, then plays the movie."""

import pytest

from service_harness import Service, tiny_spec
from browser_harness import Watch, browser, shot  # noqa: F401  (the browser fixture)

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def movie_job(tmp_path_factory):
    svc = Service(tmp_path_factory.mktemp("pages_movies")).start()
    try:
        spec = tiny_spec(1, wetting={"kind": "lubrication", "friction": 0.286})
        spec["output"] = {"snapshot_every_checks": 5, "snapshot_stages": ["wet"]}
        ids = [svc.post("/v1/jobs", {"spec": s}).json()["id"] for s in (spec, tiny_spec(2))]
        svc.start_worker(concurrency=2, burst=True)
        for jid in ids:
            assert svc.wait_job(jid, timeout=300)["state"] == "succeeded"
        yield svc, ids[0], ids[1]
    finally:
        svc.stop()


def test_job_page_plays_the_movie_once_rendered(browser, movie_job):  # noqa: F811
    svc, jid, plain = movie_job
    context = browser.new_context(viewport={"width": 1300, "height": 900})
    watch = Watch(context)
    try:
        page = context.new_page()
        page.goto(f"{svc.url}/jobs/{jid}")
        assert page.locator("h2:has-text('Movies')").count() == 1
        card = page.locator("figure.movie")
        assert card.count() == 1 and "Wetting at 0.1 MPa" in card.inner_text()
        # the player (a video, or the GIF where H.264 cannot play) is ready once rendered
        page.wait_for_selector("figure.movie [data-ready]", state="attached",
                               timeout=240_000)
        ready = page.evaluate(
            "(() => { const e = document.querySelector('figure.movie [data-ready]');"
            " return e.tagName === 'VIDEO' ? new Promise(ok => {"
            "   if (e.readyState >= 1) ok(['VIDEO', e.videoWidth, e.duration]);"
            "   e.addEventListener('loadedmetadata', () => ok(['VIDEO', e.videoWidth,"
            "   e.duration])); })"
            " : new Promise(ok => { if (e.complete) ok(['IMG', e.naturalWidth, 0]);"
            "   e.onload = () => ok(['IMG', e.naturalWidth, 0]); }); })()")
        assert ready[1] == 640, ready
        assert page.text_content("[data-movie-state]") == ""
        shot(page, "job_movie")
        # a job without snapshots has no movie section
        page.goto(f"{svc.url}/jobs/{plain}")
        assert page.locator("h2:has-text('Movies')").count() == 0
        page.close()
        watch.assert_clean()
    finally:
        context.close()


def test_the_export_link_waits_for_the_export_then_downloads_it(browser, movie_job):  # noqa: F811
    import zipfile

    svc, jid, _ = movie_job
    context = browser.new_context(viewport={"width": 1300, "height": 900},
                                  accept_downloads=True)
    watch = Watch(context)
    try:
        page = context.new_page()
        asked = []
        page.on("response", lambda r: "/export" in r.url and
                asked.append((r.request.method, r.status)))
        page.goto(f"{svc.url}/jobs/{jid}")
        link = page.locator("a[data-export]")
        assert link.count() == 1 and link.inner_text() == "ParaView files"
        # the service answers 202 first: the page says so, asks again, then downloads
        with page.expect_download(timeout=240_000) as dl:
            link.click()
            page.wait_for_function(
                "document.querySelector('[data-export-state]').textContent"
                " === 'preparing …' || document.querySelector('a[data-export][data-ready]')",
                timeout=30_000)
        download = dl.value
        assert asked[0] == ("HEAD", 202) and ("HEAD", 200) in asked, asked
        assert download.suggested_filename == f"{jid}_vtk_wet_0.100MPa.zip"
        with zipfile.ZipFile(download.path()) as z:
            assert f"{jid}/wet_0.100MPa.pvd" in z.namelist()
        assert page.get_attribute("a[data-export]", "data-ready") == "1"
        assert page.text_content("[data-export-state]") == ""
        watch.assert_clean()
    finally:
        context.close()
