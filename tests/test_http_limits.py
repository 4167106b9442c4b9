"""Issue 8, items 3 and 5 (HTTP side): body limits on the bytes actually received, chunked
included, and one validation path that never answers 500 — with a real uvicorn service
and a real SQLite file; every rejected request stores nothing."""

import json
import socket
import threading
import time
from pathlib import Path

import httpx
import pytest

from service_harness import Service, free_port, tiny_spec

pytestmark = pytest.mark.integration

MiB = 1024 * 1024


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    svc = Service(tmp_path_factory.mktemp("limits")).start()
    yield svc
    svc.stop()


def stored(svc):
    """Rows the API can see: jobs, sweeps, schedules."""
    return (len(svc.get("/v1/jobs").json()), len(svc.get("/v1/sweeps").json()),
            len(svc.get("/v1/schedules").json()))


def rss_bytes(pid):
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise AssertionError("no VmRSS")


def chunked_post(port, path, total, chunk=MiB, headers=(), host="127.0.0.1",
                 content_type="application/json"):
    """POST `total` bytes of '{' padding as a chunked body on a raw socket, stopping as
    soon as the server answers. Returns (status, bytes sent, seconds)."""
    t0 = time.time()
    s = socket.create_connection(("127.0.0.1", port), timeout=30)
    head = [f"POST {path} HTTP/1.1", f"Host: {host}:{port}",
            f"Content-Type: {content_type}", "Transfer-Encoding: chunked", *headers]
    s.sendall(("\r\n".join(head) + "\r\n\r\n").encode())
    piece = b"[" * chunk
    sent, answer = 0, b""
    s.setblocking(False)
    try:
        while sent < total:
            try:
                got = s.recv(65536)
                if got:
                    answer += got
                    break
                break                       # closed without an answer
            except BlockingIOError:
                pass
            try:
                s.setblocking(True)
                s.sendall(f"{len(piece):x}\r\n".encode() + piece + b"\r\n")
                sent += len(piece)
            except (BrokenPipeError, ConnectionResetError):
                break
            finally:
                s.setblocking(False)
        else:
            s.setblocking(True)
            s.sendall(b"0\r\n\r\n")
        s.setblocking(True)
        s.settimeout(10)
        while b"\r\n\r\n" not in answer:
            try:
                got = s.recv(65536)
            except (ConnectionResetError, socket.timeout):
                break
            if not got:
                break
            answer += got
    finally:
        s.close()
    status = int(answer.split(b" ", 2)[1]) if answer.startswith(b"HTTP/1.1 ") else None
    return status, sent, time.time() - t0


# ------------------------------------------------------------------ body limits


def test_a_100_mib_chunked_post_is_cut_at_the_limit(service):
    before = stored(service)
    pid = service.server.pid
    rss0 = rss_bytes(pid)
    status, sent, seconds = chunked_post(service.port, "/v1/jobs", 100 * MiB)
    assert status == 413
    assert sent < 20 * MiB, f"{sent} bytes were read before the 413"  # limit 8 MiB
    assert rss_bytes(pid) - rss0 < 40 * MiB
    # not JSON: FastAPI itself reads the body, and the limit still cuts it
    status, sent, seconds = chunked_post(service.port, "/v1/jobs", 100 * MiB,
                                         content_type="text/plain")
    assert status == 413 and sent < 20 * MiB
    assert rss_bytes(pid) - rss0 < 40 * MiB
    assert stored(service) == before
    assert service.get("/healthz").status_code == 200


def test_content_length_over_the_limit_is_answered_before_the_body(service):
    s = socket.create_connection(("127.0.0.1", service.port), timeout=10)
    try:
        s.sendall(f"POST /v1/sweeps HTTP/1.1\r\nHost: 127.0.0.1:{service.port}\r\n"
                  f"Content-Type: application/json\r\nContent-Length: {300 * MiB}\r\n\r\n"
                  .encode())
        answer = b""                        # nothing of the body was sent
        while b"over the limit" not in answer:  # headers and body may come apart
            piece = s.recv(65536)
            if not piece:
                break
            answer += piece
    finally:
        s.close()
    assert answer.startswith(b"HTTP/1.1 413"), answer[:200]
    assert b"over the limit of 8388608 bytes" in answer


def test_the_upload_prefix_has_its_own_streamed_limit(tmp_path):
    """/v1/worker/… (routes to come: results, checkpoints) stream up to
    max_upload_bytes; every other route keeps max_body_bytes. A dummy upload route on the
    real app, served by a real uvicorn in a thread."""
    import uvicorn
    from fastapi import Request

    from service.app import create_app
    from service.settings import Settings

    app = create_app(Settings(data_dir=tmp_path, max_body_bytes=MiB,
                              max_upload_bytes=3 * MiB))

    @app.post("/v1/worker/echo")
    async def echo(request: Request):
        n = 0
        async for piece in request.stream():
            n += len(piece)
        return {"bytes": n}

    port = free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port,
                                           log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    try:
        deadline = time.time() + 20
        while not server.started:
            assert time.time() < deadline
            time.sleep(0.05)
        url = f"http://127.0.0.1:{port}"

        def gen(n):
            for _ in range(n):
                yield b"x" * (256 * 1024)

        ok = httpx.post(url + "/v1/worker/echo", content=gen(8),
                        headers={"Content-Type": "application/octet-stream"})
        assert ok.status_code == 200 and ok.json() == {"bytes": 2 * MiB}
        # (what the client got to send includes the loopback socket buffers, ~10 MiB)
        status, sent, _ = chunked_post(port, "/v1/worker/echo", 64 * MiB,
                                       chunk=256 * 1024)
        assert status == 413 and sent < 3 * MiB + 16 * MiB
        status, sent, _ = chunked_post(port, "/v1/jobs", 64 * MiB, chunk=256 * 1024)
        assert status == 413 and sent < MiB + 16 * MiB
        # a JSON body is checked whole, so it is never buffered past max_body_bytes
        r = httpx.post(url + "/v1/worker/echo", content=gen(8),
                       headers={"Content-Type": "application/json"})
        assert r.status_code == 413
    finally:
        server.should_exit = True
        thread.join(10)


# ------------------------------------------------------------------ 422, never 500


def post_raw(svc, path, raw: bytes, method="POST"):
    return svc.client.request(method, path, content=raw,
                              headers={"Content-Type": "application/json"})


def assert_422(r, loc, words=""):
    assert r.status_code == 422, (r.status_code, r.text[:500])
    detail = r.json()["detail"]
    assert any(d["loc"] == loc for d in detail), detail
    assert words in json.dumps(detail)
    assert "NaN" not in r.text and "Infinity" not in r.text and "input" not in detail[0]
    json.loads(r.text, parse_constant=lambda c: pytest.fail(f"{c} in the answer"))


def spec_json(**protocol):
    return json.dumps(tiny_spec(1, **protocol))


def test_non_finite_numbers_get_422_naming_the_field(service):
    before = stored(service)
    assert_422(post_raw(service, "/v1/jobs", b'{"spec": {}, "priority": NaN}'),
               ["body", "priority"], "finite")
    assert_422(post_raw(service, "/v1/jobs", b'{"spec": {}, "priority": -Infinity}'),
               ["body", "priority"], "finite")
    body = '{"spec": %s}' % spec_json().replace('"width_mm": 30.0', '"width_mm": 1e400')
    assert_422(post_raw(service, "/v1/jobs", body.encode()),
               ["body", "spec", "specimen", "width_mm"], "finite")
    body = '{"name": "n", "base": %s, "grid": {"material.friction": [0.3, Infinity]}}' % (
        spec_json())
    assert_422(post_raw(service, "/v1/sweeps", body.encode()),
               ["body", "grid", "material.friction", 1], "finite")
    huge_int = b'{"spec": {}, "priority": 1' + b"0" * 400 + b"}"
    assert_422(post_raw(service, "/v1/jobs", huge_int), ["body", "priority"], "finite")
    assert stored(service) == before


@pytest.mark.parametrize("depth", [65, 500, 100_000])
def test_deep_nesting_gets_422_naming_the_path(service, depth):
    before = stored(service)
    deep = "[" * depth + "]" * depth
    for path, body, loc in (
            ("/v1/sweeps", '{"name": "d", "base": {"x": %s}}' % deep, ["body", "base", "x"]),
            ("/v1/sweeps", '{"name": "d", "base": {}, "overrides": [{"a": %s}]}' % deep,
             ["body", "overrides", 0, "a"]),
            ("/v1/sweeps", '{"name": "d", "base": {}, "grid": {"a.b": %s}}' % deep,
             ["body", "grid", "a.b"]),
            ("/v1/jobs", '{"spec": {"specimen": %s}}' % deep, ["body", "spec", "specimen"])):
        r = post_raw(service, path, body.encode())
        assert r.status_code == 422, r.text[:300]
        (d,) = r.json()["detail"]
        assert d["loc"][:len(loc)] == loc and "nested deeper than 64 levels" in d["msg"]
    # 64 levels in all are fine as JSON (and then a plain validation error)
    ok = "[" * 61 + "]" * 61
    r = post_raw(service, "/v1/sweeps", ('{"name": "d", "base": {"x": %s}}' % ok).encode())
    assert r.status_code == 422 and "nested deeper" not in r.text
    assert stored(service) == before


def test_lone_surrogates_and_oversized_strings_get_422(service):
    before = stored(service)
    base = spec_json()
    r = post_raw(service, "/v1/sweeps", ('{"name": "\\ud800", "base": %s}' % base).encode())
    assert_422(r, ["body", "name"], "surrogate")
    r = post_raw(service, "/v1/sweeps", ('{"name": "ok", "base": %s, "grid": {"\\udc00": '
                                         '[1]}}' % base).encode())
    assert_422(r, ["body", "grid"], "surrogate")
    sweep = {"name": "n", "base": tiny_spec(1)}
    for field, value, loc in (("name", "x" * 201, ["body", "name"]),
                              ("timezone", "E" * 10_000, ["body", "timezone"]),
                              ("cron", "* " * 5_000, ["body", "cron"])):
        body = {"name": "s", "cron": "0 3 * * *", "sweep": sweep, field: value}
        r = service.post("/v1/schedules", body)
        assert_422(r, loc)
        assert len(r.content) < 5_000            # the value is not echoed back
    r = service.post("/v1/sweeps", {"name": "y" * 201, "base": tiny_spec(1)})
    assert_422(r, ["body", "name"])
    # a valid pair (an emoji) is text
    r = post_raw(service, "/v1/sweeps", ('{"name": "\\ud83d\\ude00", "base": %s}' % base)
                 .encode())
    assert r.status_code == 201, r.text
    assert stored(service) == (before[0] + 1, before[1] + 1, before[2])


def test_cron_and_time_zone_errors_are_422(service):
    before = stored(service)
    sweep = {"name": "n", "base": tiny_spec(1)}
    for cron, words in (("0 0 30 2 *", "never fires"), ("0 0 31 4 *", "never fires"),
                        ("61 * * * *", "not a cron"), ("", "at least 1"),
                        ("* * * * * */10", "WETDEM_MIN_SCHEDULE_INTERVAL_S")):
        r = service.post("/v1/schedules", {"name": "c", "cron": cron, "sweep": sweep})
        assert_422(r, ["body", "cron"], words)
    for tz in ("Mars/Olympus", "../../etc/passwd", "UTC\u0000", ""):
        r = service.post("/v1/schedules", {"name": "c", "cron": "0 3 * * *",
                                           "timezone": tz, "sweep": sweep})
        assert_422(r, ["body", "timezone"])
    assert stored(service) == before


def test_patch_with_an_empty_cron_or_zone_is_refused_and_nothing_changes(service):
    sweep = {"name": "n", "base": tiny_spec(1)}
    sched = service.post("/v1/schedules", {"name": "p", "cron": "0 3 * * *",
                                           "timezone": "Europe/Paris", "sweep": sweep})
    assert sched.status_code == 201
    sid = sched.json()["id"]
    for body, loc in (({"cron": ""}, ["body", "cron"]), ({"timezone": ""}, ["body", "timezone"]),
                      ({"cron": "0 0 30 2 *"}, ["body", "cron"]),
                      ({"cron": "   "}, ["body", "cron"]),
                      ({"enabled": 0}, ["body", "enabled"]),
                      ({"enabled": "false"}, ["body", "enabled"])):
        r = service.client.patch(f"/v1/schedules/{sid}", json=body)
        assert_422(r, loc)
    now = service.get(f"/v1/schedules/{sid}").json()
    assert (now["cron"], now["timezone"], now["enabled"]) == ("0 3 * * *", "Europe/Paris",
                                                              True)
    # null means "unchanged", as before
    r = service.client.patch(f"/v1/schedules/{sid}", json={"cron": None, "enabled": False})
    assert r.status_code == 200 and r.json()["cron"] == "0 3 * * *"
    assert service.client.delete(f"/v1/schedules/{sid}").status_code == 204


def test_json_bodies_are_strict_query_strings_are_not(service):
    before = stored(service)
    spec = tiny_spec(1)
    for field, value in (("priority", "20"), ("priority", True), ("priority", 2.5),
                         ("force", "yes"), ("force", 1)):
        r = service.post("/v1/jobs", {"spec": spec, field: value})
        assert_422(r, ["body", field])
    r = service.post("/v1/sweeps", {"name": "s", "base": spec, "priority": "1"})
    assert_422(r, ["body", "priority"])
    assert stored(service) == before
    # query strings are text: parsed as usual
    assert service.get("/v1/jobs?limit=5").status_code == 200
    assert service.get("/v1/jobs?limit=five").status_code == 422
