"""Issue 8, item 4: the Origin check of cookie-authenticated writes, the Host check of a
tokenless bind (DNS rebinding), POST /logout, the login rate limit and blank tokens —
against real uvicorn services."""

import contextlib
import socket
import subprocess
import sys
import time

import httpx
import pytest

from test_http_limits import chunked_post
from service_harness import ROOT, Service, free_port, tiny_spec

pytestmark = pytest.mark.integration

TOKEN = "s3cret-token"
FORM = {"Content-Type": "application/x-www-form-urlencoded"}


@pytest.fixture(scope="module")
def guarded(tmp_path_factory):
    svc = Service(tmp_path_factory.mktemp("guarded"), env={"WETDEM_API_TOKEN": TOKEN}).start()
    yield svc
    svc.stop()


@pytest.fixture(scope="module")
def open_service(tmp_path_factory):
    svc = Service(tmp_path_factory.mktemp("open")).start()
    yield svc
    svc.stop()


@contextlib.contextmanager
def signed_in(svc):
    """An httpx client holding the session cookie of a real login."""
    with httpx.Client(base_url=svc.url, timeout=30) as c:
        r = c.post("/login", content=f"token={TOKEN}&next=/".encode(), headers=FORM)
        assert r.status_code == 303 and "wetdem_session" in c.cookies
        yield c


def jobs_count(svc):
    return len(svc.get("/v1/jobs", headers={"Authorization": f"Bearer {TOKEN}"}).json())


def test_cookie_writes_need_this_sites_origin(guarded):
    bearer = {"Authorization": f"Bearer {TOKEN}"}
    job = guarded.post("/v1/jobs", {"spec": tiny_spec(1)}, headers=bearer).json()
    before = jobs_count(guarded)
    with signed_in(guarded) as c:
        evil = {"Origin": "https://evil.example"}
        r = c.post("/v1/jobs", json={"spec": tiny_spec(2)}, headers=evil)
        assert r.status_code == 403 and "evil.example" in r.json()["detail"]
        r = c.post(f"/v1/jobs/{job['id']}/cancel", headers=evil)
        assert r.status_code == 403
        r = c.post(f"/v1/jobs/{job['id']}/cancel",
                   headers={"Referer": "https://evil.example/page"})
        assert r.status_code == 403
        r = c.post("/v1/jobs", json={"spec": tiny_spec(2)})      # no Origin, no Referer
        assert r.status_code == 403 and "Origin" in r.json()["detail"]
        r = c.request("DELETE", "/v1/sweeps/s0", headers={"Origin": "null"})
        assert r.status_code == 403
        assert jobs_count(guarded) == before
        assert guarded.get(f"/v1/jobs/{job['id']}", headers=bearer).json()["state"] == "queued"
        # reads need no Origin; this site's own origin may write
        assert c.get("/v1/jobs").status_code == 200
        same = {"Origin": guarded.url}
        assert c.post("/v1/jobs", json={"spec": tiny_spec(3)}, headers=same).status_code == 201
        r = c.post(f"/v1/jobs/{job['id']}/cancel",
                   headers={"Referer": guarded.url + "/jobs/" + job["id"]})
        assert r.status_code == 200 and r.json()["state"] == "cancelled"
    # a bearer token is not sent by browsers on their own: no Origin check
    r = guarded.post("/v1/jobs", {"spec": tiny_spec(4)},
                     headers={**bearer, "Origin": "https://evil.example"})
    assert r.status_code == 201


def test_logout_clears_the_cookie_and_the_pages_offer_it(guarded):
    with signed_in(guarded) as c:
        page = c.get("/", headers={"Accept": "text/html"})
        assert page.status_code == 200
        assert '<form class="logout" method="post" action="/logout">' in page.text
        r = c.post("/logout", headers={"Origin": guarded.url})
        assert r.status_code == 303 and r.headers["location"] == "/login"
        cleared = r.headers["set-cookie"]
        assert cleared.startswith("wetdem_session=") and "Max-Age=0" in cleared
        assert "wetdem_session" not in c.cookies
        assert c.get("/v1/jobs").status_code == 401
        r = c.get("/", headers={"Accept": "text/html"})
        assert r.status_code == 303 and r.headers["location"].startswith("/login")


def test_a_tokenless_service_answers_only_for_the_loopback(open_service):
    svc = open_service
    for host in ("evil.example", f"evil.example:{svc.port}", "10.0.0.1", "127.0.0.1.evil.example",
                 "localhost.evil.example"):
        r = svc.get("/v1/jobs", headers={"Host": host})
        assert r.status_code == 421, host
        r = svc.post("/v1/jobs", {"spec": tiny_spec(1)}, headers={"Host": host})
        assert r.status_code == 421, host
    assert svc.get("/v1/jobs").json() == []
    for host in (f"127.0.0.1:{svc.port}", f"localhost:{svc.port}", "localhost",
                 f"[::1]:{svc.port}", "127.0.0.2"):
        assert svc.get("/v1/jobs", headers={"Host": host}).status_code == 200, host
    # without a token, a browser's write from another site is refused too
    r = svc.post("/v1/jobs", {"spec": tiny_spec(1)}, headers={"Origin": "http://evil.example"})
    assert r.status_code == 403
    assert svc.post("/v1/jobs", {"spec": tiny_spec(1)},
                    headers={"Origin": svc.url}).status_code == 201
    assert len(svc.get("/v1/jobs").json()) == 1


def test_a_300_mib_chunked_login_is_cut_fast(guarded):
    status, sent, seconds = chunked_post(guarded.port, "/login", 300 * 1024 * 1024,
                                         content_type="application/x-www-form-urlencoded")
    assert status == 413
    assert sent < 32 * 1024 * 1024 and seconds < 10
    assert guarded.get("/healthz").status_code == 200


def test_wrong_logins_are_rate_limited_per_address(tmp_path):
    svc = Service(tmp_path, env={"WETDEM_API_TOKEN": TOKEN,
                                 "WETDEM_LOGIN_WINDOW_S": "3"}).start()
    try:
        with httpx.Client(base_url=svc.url, timeout=30) as c:
            start = time.monotonic()
            codes = [c.post("/login", content=b"token=wrong", headers=FORM).status_code
                     for _ in range(300)]
            elapsed = time.monotonic() - start
            assert codes[:11] == [401] * 10 + [429]
            assert set(codes) == {401, 429}
            # at most 10 failures let through per 3 s window, however slow the machine
            assert codes.count(401) <= 10 * (1 + int(elapsed / 3))
            # (a window may have lapsed at the very end: at most 10 more 401s)
            r = next(r for r in (c.post("/login", content=b"token=wrong", headers=FORM)
                                 for _ in range(11)) if r.status_code == 429)
            wait = int(r.headers["retry-after"])
            assert 1 <= wait <= 3 and "try again in" in r.text
            # the right token signs in all the same (only wrong ones are refused)
            r = c.post("/login", content=f"token={TOKEN}".encode(), headers=FORM)
            assert r.status_code == 303 and "wetdem_session" in c.cookies
            time.sleep(wait + 0.2)
            r = c.post("/login", content=b"token=wrong", headers=FORM)
            assert r.status_code == 401           # the window lapsed
    finally:
        svc.stop()


@pytest.mark.parametrize("token", ["", "   ", "\t\n"])
def test_a_blank_token_refuses_to_start(tmp_path, token):
    env = {"WETDEM_DATA_DIR": str(tmp_path), "WETDEM_API_TOKEN": token,
           "PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT)}
    port = free_port()
    p = subprocess.run([sys.executable, "-m", "service.cli", "serve", "--port", str(port)],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
    assert p.returncode != 0
    assert "WETDEM_API_TOKEN is blank" in p.stderr
    # nothing listens
    with socket.socket() as s:
        assert s.connect_ex(("127.0.0.1", port)) != 0
    # the app factory refuses it too (uvicorn --factory, as the test harness runs it)
    p = subprocess.run([sys.executable, "-m", "uvicorn", "--factory", "service.app:create_app",
                        "--port", str(port)], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=60)
    assert p.returncode != 0 and "WETDEM_API_TOKEN is blank" in p.stderr


def test_host_names_of_the_loopback():
    from service.http import security

    for host in ("127.0.0.1", "127.0.0.1:8000", "localhost", "LOCALHOST:1", "[::1]",
                 "[::1]:8000", "127.9.9.9:80"):
        assert security.host_is_loopback(host), host
    for host in (None, "", ":8000", "evil.example", "localhost.evil.example:80",
                 "[::2]:80", "10.0.0.1", "0.0.0.0:8000", "127.0.0.1@evil.example"):
        assert not security.host_is_loopback(host), host
