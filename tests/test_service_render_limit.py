"""Issue 17, item 5 across processes: two service processes (uvicorn) on one database
and data directory, SQLite and PostgreSQL, honour one WETDEM_MAX_RENDERS for movies and
exports together, share one render per output, and a holder killed mid-render blocks
its output only until its render lock expires."""

import os
import signal
import threading
import time

import pytest

from service_harness import Service, tiny_spec
from test_service_exports import RenderWatch, renderers, wait_idle

pytestmark = pytest.mark.integration
LOCK_S = 3.0


@pytest.fixture(scope="module")
def pair(tmp_path_factory, module_database_url):
    data = tmp_path_factory.mktemp("render_limit")
    env = {"WETDEM_MAX_RENDERS": "1", "WETDEM_RENDER_LOCK_SECONDS": str(LOCK_S)}
    a = Service(data, env=env, database_url=module_database_url).start()
    b = Service(data, env=env, database_url=module_database_url).start()
    spec = tiny_spec(1, wetting={"kind": "lubrication", "friction": 0.286})
    spec["output"] = {"snapshot_every_checks": 5, "snapshot_stages": ["wet"]}
    jid = a.post("/v1/jobs", {"spec": spec}).json()["id"]
    a.start_worker(burst=True)
    assert a.wait_job(jid, timeout=300)["state"] == "succeeded"
    yield a, b, jid, module_database_url
    b.stop()
    a.stop()


def poll(svc, url, params, timeout=240):
    deadline = time.time() + timeout
    while time.time() < deadline:
        r = svc.get(url, params=params)
        if r.status_code == 200:
            return r
        assert r.status_code == 202, r.text
        time.sleep(0.2)
    raise TimeoutError(url)


def test_two_service_processes_honour_one_render_limit(pair):
    a, b, jid, url = pair
    wait_idle(a, url)
    movie = (f"/v1/jobs/{jid}/movie.gif", {"sigma": 0.1, "color_by": "speed"})
    export = (f"/v1/jobs/{jid}/export", {"format": "vtk"})
    with RenderWatch([a.server, b.server], ("movie", "export")) as watch:
        # Given a movie rendering for process a, the only slot of both taken
        first = a.get(movie[0], params=movie[1])
        assert (first.status_code, first.json()["state"]) == (202, "rendering")
        # When process b is asked for an export, and for the same movie
        other = b.get(export[0], params=export[1])
        same = b.get(movie[0], params=movie[1])
        # Then the export waits its turn and the movie is the one already rendering
        assert (other.status_code, other.json()["state"]) == (202, "queued")
        assert (same.status_code, same.json()["state"]) == (202, "rendering")
        gif = poll(b, *movie)
        zipped = poll(b, *export)
    assert gif.content[:3] == b"GIF" and zipped.content[:2] == b"PK"
    # two renders in all, never two at once, over both processes
    assert len(watch.seen) == 2 and watch.most == 1


def test_identical_exports_asked_of_two_processes_share_one_render(pair):
    a, b, jid, url = pair
    wait_idle(a, url)
    route, params = f"/v1/jobs/{jid}/export", {"format": "lammps-dump"}
    barrier = threading.Barrier(6)
    answers = []

    def ask(svc):
        barrier.wait()
        answers.append(svc.client.get(route, params=params).json()["state"])

    with RenderWatch([a.server, b.server], "export") as watch:
        threads = [threading.Thread(target=ask, args=((a, b)[k % 2],)) for k in range(6)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert answers == ["rendering"] * 6
        assert poll(a, route, params).content == poll(b, route, params).content
    assert len(watch.seen) == 1


def test_a_killed_holder_blocks_its_render_only_until_its_lock_expires(pair):
    a, b, jid, url = pair
    wait_idle(a, url)
    movie = (f"/v1/jobs/{jid}/movie.gif", {"sigma": 0.1, "color_by": "omega"})
    # Given process a renders a movie ...
    assert a.get(movie[0], params=movie[1]).json()["state"] == "rendering"
    deadline = time.time() + 30
    while not (mine := renderers([a.server], "movie")):
        assert time.time() < deadline
        time.sleep(0.01)
    # ... when it is killed outright, its renderer with it
    a.server.send_signal(signal.SIGKILL)
    a.server.wait()
    for pid in mine:
        os.killpg(pid, signal.SIGKILL)
    killed = time.monotonic()
    a.server = None
    # Then process b answers "rendering" (the lock still holds) without starting one ...
    r = b.get(movie[0], params=movie[1])
    assert (r.status_code, r.json()["state"]) == (202, "rendering")
    assert not renderers([b.server], "movie")
    # ... and once the lock expired, renders it itself and serves it
    with RenderWatch([b.server], "movie") as watch:
        gif = poll(b, *movie)
    assert gif.content[:3] == b"GIF" and len(watch.seen) == 1
    assert time.monotonic() - killed < LOCK_S + 60
    a.start()
