"""The client side of Idempotency-Key: every submission carries a fresh uuid4 key, and a
connection that drops after the request was sent is tried once more with the same key.
Against a tiny local HTTP server that drops the first connection(s) it gets."""

import json
import socket
import struct
import subprocess
import sys
import threading
import uuid
from pathlib import Path

import pytest

from service.client import Client, Unreachable

ROOT = Path(__file__).resolve().parent.parent


class DroppingServer:
    """Accepts connections on 127.0.0.1; reads each request in full, then drops the first
    `drops` connections (closed, or reset if `reset`) and answers the others 201 with
    `answer` as JSON. `requests` records (method, path, headers, body) of each."""

    def __init__(self, drops=1, reset=False, answer=None):
        self.drops, self.reset = drops, reset
        self.answer = answer or {"id": "j0123456789abcdef", "state": "queued"}
        self.requests = []
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.url = f"http://127.0.0.1:{self.sock.getsockname()[1]}"
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self):
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            with conn:
                self._handle(conn)

    def _handle(self, conn):
        data = b""
        while b"\r\n\r\n" not in data:
            chunk = conn.recv(65536)
            if not chunk:
                return
            data += chunk
        head, body = data.split(b"\r\n\r\n", 1)
        lines = head.decode("latin-1").split("\r\n")
        method, path, _ = lines[0].split(" ", 2)
        headers = {k.strip().lower(): v.strip()
                   for k, v in (line.split(":", 1) for line in lines[1:])}
        while len(body) < int(headers.get("content-length", 0)):
            body += conn.recv(65536)
        self.requests.append((method, path, headers, body))
        if len(self.requests) <= self.drops:
            if self.reset:  # an RST instead of a FIN
                conn.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
            return
        payload = json.dumps(self.answer).encode()
        conn.sendall(b"HTTP/1.1 201 Created\r\ncontent-type: application/json\r\n"
                     b"content-length: %d\r\nconnection: close\r\n\r\n%s"
                     % (len(payload), payload))

    def keys(self):
        return [h.get("idempotency-key") for _, _, h, _ in self.requests]

    def close(self):
        self.sock.close()


@pytest.fixture
def server(request):
    s = DroppingServer(**getattr(request, "param", {}))
    yield s
    s.close()


@pytest.mark.parametrize("server", [{"reset": False}, {"reset": True}], indirect=True,
                         ids=["closed", "reset"])
def test_a_dropped_submission_is_sent_again_with_the_same_key(server):
    with Client(server.url) as c:
        job = c.submit_job({"specimen": {}}, priority=3)
    assert job == server.answer
    assert len(server.requests) == 2
    (m1, p1, _, b1), (m2, p2, _, b2) = server.requests
    assert (m1, p1) == (m2, p2) == ("POST", "/v1/jobs") and b1 == b2
    k1, k2 = server.keys()
    assert k1 == k2 and uuid.UUID(k1).version == 4


def test_every_submission_has_a_fresh_key_and_sweeps_have_one_too(server):
    server.drops = 0
    with Client(server.url) as c:
        c.submit_sweep({"base": {}})
        c.submit_sweep({"base": {}})
        c.submit_job({})
    assert [p for _, p, _, _ in server.requests] == ["/v1/sweeps", "/v1/sweeps", "/v1/jobs"]
    keys = server.keys()
    assert len(set(keys)) == 3 and all(uuid.UUID(k).version == 4 for k in keys)


def test_it_retries_only_once_and_only_submissions(server):
    server.drops = 2
    with Client(server.url) as c, pytest.raises(Unreachable):
        c.submit_job({})
    assert len(server.requests) == 2  # one retry, then the error
    server.requests.clear()
    server.drops = 1
    with Client(server.url) as c, pytest.raises(Unreachable):
        c.cancel_job("j1")  # not a submission: no key, no retry
    assert len(server.requests) == 1 and server.keys() == [None]


def test_wetdem_submit_survives_a_dropped_connection(server, tmp_path):
    spec = tmp_path / "spec.json"
    # a valid spec: submit checks it locally before it sends anything
    spec.write_text(json.dumps({"specimen": {"radii_mm": [3.0, 2.0], "fractions": [1, 1],
                                             "count": 30, "width_mm": 30.0, "seed": 1}}))
    p = subprocess.run([sys.executable, "-m", "service.cli", "submit", str(spec), "--url",
                        server.url], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == server.answer["id"]
    k1, k2 = server.keys()
    assert k1 == k2 and uuid.UUID(k1).version == 4
    assert json.loads(server.requests[1][3])["spec"] == json.loads(spec.read_text())
