"""Render locks in the database (service/queue/render_locks.py, service/routes/renders.py),
on SQLite and PostgreSQL: one limit over several service processes (two Database engines
here, racing), one render per output, and a holder that died blocks nothing once its
lock expires."""

import threading
import time

import pytest

from service.db import Database
from service.queue import render_locks as rl
from service.routes.renders import Renders


@pytest.fixture
def dbs(tmp_path, database_url):
    url = database_url or f"sqlite:///{tmp_path / 'locks.db'}"
    a, b = Database(url), Database(url)     # two service processes' engines
    a.upgrade()
    yield a, b
    a.dispose()
    b.dispose()


def acquire(db, key, owner, limit=2, ttl=30.0):
    with db.write() as conn:
        return rl.acquire(conn, key, "export", owner, limit, ttl)


def test_racing_acquires_of_two_processes_honour_one_limit(dbs):
    # Given two processes, each with 6 threads asking for 6 different outputs at once
    results = []
    barrier = threading.Barrier(12)

    def ask(db, k, owner):
        barrier.wait()
        results.append((k, acquire(db, f"export:c/{k}", owner, limit=2)))

    threads = [threading.Thread(target=ask, args=(dbs[k % 2], k, f"p{k % 2}"))
               for k in range(12)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    # Then exactly two start, the other ten wait their turn
    states = sorted(s for _, s in results)
    assert states == [rl.QUEUED] * 10 + [rl.STARTED] * 2
    with dbs[1].read() as conn:
        assert len(rl.live(conn)) == 2


def test_identical_requests_share_one_render(dbs):
    a, b = dbs
    barrier = threading.Barrier(6)
    results = []

    def ask(k):
        barrier.wait()
        results.append(acquire((a, b)[k % 2], "movie:c/wet.mp4", f"p{k % 2}"))

    threads = [threading.Thread(target=ask, args=(k,)) for k in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(results) == [rl.RENDERING] * 5 + [rl.STARTED]


def test_a_dead_holder_blocks_nothing_once_its_lock_expires(dbs):
    a, b = dbs
    # Given a holder that took the only slot and then died (never renews, never releases)
    assert acquire(a, "export:c/x.zip", "dead", limit=1, ttl=1.0) == rl.STARTED
    assert acquire(b, "export:c/x.zip", "alive", limit=1) == rl.RENDERING
    assert acquire(b, "export:c/y.zip", "alive", limit=1) == rl.QUEUED
    time.sleep(1.3)
    # Then its output and its slot are taken over
    assert acquire(b, "export:c/x.zip", "alive", limit=1) == rl.STARTED
    with b.read() as conn:
        (row,) = rl.live(conn)
    assert (row.key, row.owner) == ("export:c/x.zip", "alive")


def test_a_live_holder_renews_its_lock_and_releases_it_when_done(dbs):
    a, b = dbs
    # Given a render of process a that runs past several lock periods
    renders = Renders(a, limit=1, ttl=0.6)
    done = threading.Event()

    def work(run_child):
        assert run_child(["sleep", "2"]) == 0
        done.set()

    assert renders.start("movie:c/long.mp4", "movie", work) == rl.STARTED
    time.sleep(1.4)
    # Then process b still sees it held, with its renderer's pid, and cannot take it
    assert acquire(b, "movie:c/long.mp4", "b", limit=1, ttl=0.6) == rl.RENDERING
    assert acquire(b, "movie:c/other.mp4", "b", limit=1, ttl=0.6) == rl.QUEUED
    with b.read() as conn:
        (row,) = rl.live(conn)
    assert row.owner == renders.owner and row.pid > 0
    assert done.wait(5)
    deadline = time.time() + 5
    while time.time() < deadline:
        with b.read() as conn:
            if not rl.live(conn):
                break
        time.sleep(0.05)
    # And once done the slot is free at once (not after an expiry)
    assert acquire(b, "movie:c/other.mp4", "b", limit=1, ttl=30) == rl.STARTED
    renders.stop()


def test_stop_ends_the_renders_and_frees_their_slots(dbs):
    a, b = dbs
    renders = Renders(a, limit=1, ttl=30.0)
    codes = []
    assert renders.start("export:c/z.zip", "export",
                         lambda run: codes.append(run(["sleep", "30"]))) == rl.STARTED
    deadline = time.time() + 5
    while renders.running.get("export:c/z.zip") is None and time.time() < deadline:
        time.sleep(0.02)
    t0 = time.time()
    renders.stop()
    deadline = time.time() + 5
    while not codes and time.time() < deadline:
        time.sleep(0.02)
    assert codes and codes[0] < 0 and time.time() - t0 < 5    # ended by a signal
    assert acquire(b, "export:c/other.zip", "b", limit=1) == rl.STARTED
