"""Issue 17, item 8 and logout: proxy headers believed only from the proxies of
WETDEM_FORWARDED_ALLOW_IPS; the login limiter counts wrong tokens atomically and in the
database (40 concurrent wrong logins, two service processes on one database); the right
token signs in from a locked address; POST /logout revokes the session on every process
— on real uvicorn services (`wetdem serve` and the harness), SQLite and PostgreSQL."""

import os
import subprocess
import sys
import threading
import time

import httpx
import pytest

from service.http import security, sessions
from service.db import Database
from service_harness import ROOT, Service, free_port

pytestmark = pytest.mark.integration

TOKEN = "login-" + "3b9d" * 6
FORM = {"Content-Type": "application/x-www-form-urlencoded"}
WRONG = b"token=wrong-guess"
LIMIT = {"WETDEM_API_TOKEN": TOKEN, "WETDEM_LOGIN_MAX_FAILURES": "5",
         "WETDEM_LOGIN_WINDOW_S": "60"}


class Served:
    """`wetdem serve` on 127.0.0.1 (the command users run), stopped by stop()."""

    def __init__(self, data_dir, env):
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        env = {**os.environ, "WETDEM_DATA_DIR": str(data_dir),
               "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
               **env}
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "service.cli", "serve", "--port", str(self.port)],
            cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.time() + 60
        while True:
            try:
                if httpx.get(self.url + "/healthz").status_code == 200:
                    break
            except httpx.TransportError:
                pass
            assert self.proc.poll() is None and time.time() < deadline, "serve did not start"
            time.sleep(0.1)

    def stop(self):
        self.proc.terminate()
        self.proc.wait(15)


@pytest.fixture
def launch(tmp_path):
    """launch(kind, env): a running service, "serve" (wetdem serve) or "uvicorn" (the
    harness: python -m uvicorn --factory); all stopped at the end."""
    started = []

    def start(kind, env, database_url=None, data_dir=None):
        d = data_dir or tmp_path / f"{kind}-{len(started)}"
        d.mkdir(exist_ok=True)
        if kind == "serve":
            env = {**env, **({"WETDEM_DATABASE_URL": database_url} if database_url else {})}
            svc = Served(d, env)
        else:
            svc = Service(d, env=env, database_url=database_url).start()
        started.append(svc)
        return svc

    yield start
    for svc in started:
        svc.stop()


def login(url, body=WRONG, headers=None):
    return httpx.post(url + "/login", content=body, headers={**FORM, **(headers or {})},
                      timeout=60)


def concurrently(calls):
    """Run the calls at once (a barrier, then all together); their results."""
    out = [None] * len(calls)
    barrier = threading.Barrier(len(calls))

    def run(k):
        barrier.wait()
        out[k] = calls[k]()

    threads = [threading.Thread(target=run, args=(k,)) for k in range(len(calls))]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    return out


# ---------------------------------------------------------------- proxy headers

@pytest.mark.parametrize("kind", ["serve", "uvicorn"])
def test_a_varied_x_forwarded_for_does_not_escape_the_limit(launch, kind):
    # Given no WETDEM_FORWARDED_ALLOW_IPS, a loopback client sends a new
    # X-Forwarded-For with every wrong token (and claims https)
    svc = launch(kind, LIMIT)
    codes = [login(svc.url, headers={"X-Forwarded-For": f"198.51.100.{k}",
                                     "X-Forwarded-Proto": "https"}).status_code
             for k in range(12)]
    # Then the limit holds for its real address: 5 wrong tokens, then 429
    assert codes == [401] * 5 + [429] * 7
    # and the claimed https is not believed: the cookie is not marked Secure
    r = login(svc.url, f"token={TOKEN}".encode(), headers={"X-Forwarded-Proto": "https"})
    assert r.status_code == 303 and "secure" not in r.headers["set-cookie"].lower()


def test_a_trusted_proxys_forwarded_address_is_the_clients(launch):
    # Given the loopback is a trusted proxy
    svc = launch("uvicorn", {**LIMIT, "WETDEM_FORWARDED_ALLOW_IPS": "127.0.0.1,::1"})
    # each forwarded client has its own count ...
    codes = [login(svc.url, headers={"X-Forwarded-For": f"198.51.100.{k}"}).status_code
             for k in range(8)]
    assert codes == [401] * 8
    # ... and one forwarded client is limited by its own address, whatever the next
    # proxy in the chain says (the rightmost untrusted entry is the client)
    one = [login(svc.url, headers={"X-Forwarded-For": f"10.0.0.{k}, 203.0.113.7"})
           .status_code for k in range(7)]
    assert one == [401] * 5 + [429] * 2
    assert login(svc.url).status_code == 401         # the proxy's own address: its count
    r = login(svc.url, f"token={TOKEN}".encode(), headers={"X-Forwarded-Proto": "https"})
    assert r.status_code == 303 and "secure" in r.headers["set-cookie"].lower()


def test_a_proxy_that_is_not_this_peer_is_not_believed(launch):
    svc = launch("serve", {**LIMIT, "WETDEM_FORWARDED_ALLOW_IPS": "192.0.2.10/32"})
    codes = [login(svc.url, headers={"X-Forwarded-For": f"198.51.100.{k}"}).status_code
             for k in range(7)]
    assert codes == [401] * 5 + [429] * 2


# ---------------------------------------------------------------- the limiter

def test_40_concurrent_wrong_logins_let_at_most_the_limit_through(launch, database_url):
    svc = launch("uvicorn", LIMIT, database_url)
    codes = [r.status_code for r in concurrently([lambda: login(svc.url)] * 40)]
    assert sorted(codes) == [401] * 5 + [429] * 35
    # the address is locked: a wrong token is refused with the wait ...
    r = login(svc.url)
    assert r.status_code == 429 and 50 <= int(r.headers["retry-after"]) <= 60
    assert "try again in" in r.text
    # ... the right one signs in, and its cookie opens the API
    with httpx.Client(base_url=svc.url, timeout=60) as c:
        r = c.post("/login", content=f"token={TOKEN}&next=/jobs".encode(), headers=FORM)
        assert r.status_code == 303 and r.headers["location"] == "/jobs"
        assert c.get("/v1/jobs").status_code == 200


def test_two_processes_share_the_limit_and_a_logout_revokes_on_both(launch, database_url,
                                                                    tmp_path):
    # Given two service processes on one database (and one data directory)
    shared = tmp_path / "shared"
    a = launch("uvicorn", LIMIT, database_url, data_dir=shared)
    b = launch("serve", LIMIT, database_url, data_dir=shared)
    # 40 wrong tokens at once, half to each: the limit is the limit of both together
    calls = [lambda u=(a.url if k % 2 else b.url): login(u) for k in range(40)]
    codes = [r.status_code for r in concurrently(calls)]
    assert sorted(codes) == [401] * 5 + [429] * 35
    assert login(a.url).status_code == 429 and login(b.url).status_code == 429
    # the right token signs in on B, from the locked address; the cookie works on A
    r = login(b.url, f"token={TOKEN}".encode())
    assert r.status_code == 303
    cookie = r.cookies[security.SESSION_COOKIE]
    jar = {"Cookie": f"{security.SESSION_COOKIE}={cookie}"}
    assert httpx.get(a.url + "/v1/jobs", headers=jar).status_code == 200
    assert httpx.get(b.url + "/", headers={**jar, "Accept": "text/html"}).status_code == 200
    # When it logs out on A
    r = httpx.post(a.url + "/logout", headers={**jar, "Origin": a.url})
    assert r.status_code == 303 and "Max-Age=0" in r.headers["set-cookie"]
    # Then the copied cookie opens nothing, on either process
    for svc in (a, b):
        r = httpx.get(svc.url + "/v1/jobs", headers=jar)
        assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer"
        r = httpx.get(svc.url + "/jobs/x", headers={**jar, "Accept": "text/html"})
        assert r.status_code == 303 and r.headers["location"] == "/login?next=/jobs/x"
        r = httpx.post(svc.url + "/v1/jobs", json={"spec": {}},
                       headers={**jar, "Origin": svc.url})
        assert r.status_code == 401
    # a new sign-in is a new session: it works, the revoked one stays revoked
    fresh = login(a.url, f"token={TOKEN}".encode()).cookies[security.SESSION_COOKIE]
    assert fresh != cookie
    assert httpx.get(b.url + "/v1/jobs", headers={
        "Cookie": f"{security.SESSION_COOKIE}={fresh}"}).status_code == 200
    assert httpx.get(b.url + "/v1/jobs", headers=jar).status_code == 401


def test_a_forged_or_foreign_cookie_opens_nothing(launch):
    svc = launch("uvicorn", LIMIT)
    good = login(svc.url, f"token={TOKEN}".encode()).cookies[security.SESSION_COOKIE]
    expires, sid, sig = good.split(".")
    forged = [
        security.make_session("another-token"),                  # another service's
        f"{expires}.{sid}x.{sig}",                               # another session id
        f"{int(expires) + 3600}.{sid}.{sig}",                    # a later expiry
        security.make_session(TOKEN),                            # signed, never stored
        f"{expires}.{sid}",                                      # the old two-part form
        "9" * 5000 + f".{sid}.{sig}", f"{expires}.{sid}.{sig}\u00e9", "..", ""]
    for cookie in forged:
        r = httpx.get(svc.url + "/v1/jobs", headers={
            "Cookie": f"{security.SESSION_COOKIE}={cookie}".encode("latin-1")})
        assert r.status_code == 401, cookie[:40]
    assert httpx.get(svc.url + "/v1/jobs", headers={
        "Cookie": f"{security.SESSION_COOKIE}={good}"}).status_code == 200
    # a logout without a live cookie revokes nothing and still clears the cookie
    r = httpx.post(svc.url + "/logout", headers={
        "Cookie": f"{security.SESSION_COOKIE}={forged[0]}", "Origin": svc.url})
    assert r.status_code == 303 and "Max-Age=0" in r.headers["set-cookie"]
    assert httpx.get(svc.url + "/v1/jobs", headers={
        "Cookie": f"{security.SESSION_COOKIE}={good}"}).status_code == 200


# ---------------------------------------------------------------- the tables themselves

@pytest.fixture
def db(tmp_path, database_url):
    d = Database(database_url or f"sqlite:///{tmp_path / 'login.db'}")
    d.upgrade()
    yield d
    d.dispose()


def test_the_window_counts_failures_per_address_from_the_first(db):
    for t in (0.0, 1.0, 2.0):
        assert sessions.count_failure(db, "a", 3, 10.0, now=t) is None
    assert sessions.count_failure(db, "a", 3, 10.0, now=2.5) == pytest.approx(7.5)
    assert sessions.count_failure(db, "a", 3, 10.0, now=9.0) == pytest.approx(1.0)
    assert sessions.count_failure(db, "b", 3, 10.0, now=2.5) is None     # per address
    assert sessions.count_failure(db, "a", 3, 10.0, now=10.0) is None    # a new window
    assert sessions.count_failure(db, "a", 3, 10.0, now=11.0) is None
    assert sessions.count_failure(db, "a", 3, 10.0, now=12.0) is None
    assert sessions.count_failure(db, "a", 3, 10.0, now=13.0) == pytest.approx(7.0)
    long = "x" * 500    # a forwarded "address" is header text: cut to the column
    assert sessions.count_failure(db, long, 3, 10.0, now=0.0) is None
    # lapsed windows and expired sessions go; live ones stay
    sessions.create(db, "s-live", expires_at=100.0, now=0.0)
    sessions.create(db, "s-old", expires_at=15.0, now=0.0)
    sessions.purge(db, 10.0, now=19.0, force=True)
    with db.read() as conn:
        rows = conn.exec_driver_sql("SELECT address FROM login_failures").fetchall()
        assert rows == [("a",)]
        assert conn.exec_driver_sql("SELECT COUNT(*) FROM login_sessions").scalar() == 1


def test_a_session_is_alive_until_revoked_or_expired(db):
    sessions.create(db, "sid-1", expires_at=1000.0, now=0.0)
    assert sessions.alive(db, "sid-1", now=10.0)
    assert not sessions.alive(db, "sid-2", now=10.0)
    assert not sessions.alive(db, "sid-1", now=1000.0)
    assert sessions.revoke(db, "sid-1", now=20.0) is True
    assert not sessions.alive(db, "sid-1", now=21.0)
    assert sessions.revoke(db, "sid-1", now=22.0) is False      # once
    with db.read() as conn:   # the database keeps only a digest of the id
        stored = conn.exec_driver_sql("SELECT id_hash FROM login_sessions").scalar()
    assert "sid-1" not in stored and len(stored) == 64
