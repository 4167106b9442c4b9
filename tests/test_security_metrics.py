"""Binding beyond loopback needs a token; the token guards every route but /healthz;
/metrics speaks Prometheus."""

import subprocess
import sys
import time

import httpx
import pytest

from service.http import security
from service_harness import ROOT, Service, free_port, tiny_spec

pytestmark = pytest.mark.integration


def test_loopback_detection_and_constant_time_checks():
    assert security.is_loopback("127.0.0.1") and security.is_loopback("127.8.0.1")
    assert security.is_loopback("::1") and security.is_loopback("localhost")
    assert not security.is_loopback("0.0.0.0") and not security.is_loopback("10.1.2.3")
    with pytest.raises(security.InsecureBind, match="WETDEM_API_TOKEN"):
        security.check_bind("0.0.0.0", None)
    security.check_bind("0.0.0.0", "tok")
    security.check_bind("127.0.0.1", None)
    cookie = security.make_session("tok", now=1000.0)
    assert security.session_ok(cookie, "tok", now=1001.0)
    assert not security.session_ok(cookie, "other", now=1001.0)
    assert not security.session_ok(cookie, "tok", now=1000.0 + security.SESSION_SECONDS + 1)
    assert not security.session_ok(cookie.replace(".", ".0"), "tok", now=1001.0)


def test_serve_on_a_public_address_refuses_to_start_without_a_token(tmp_path):
    env = {"WETDEM_DATA_DIR": str(tmp_path), "PATH": "/usr/bin:/bin",
           "PYTHONPATH": str(ROOT)}
    p = subprocess.run([sys.executable, "-m", "service.cli", "serve", "--host", "0.0.0.0",
                        "--port", str(free_port())], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=60)
    assert p.returncode != 0
    assert "refusing to listen on 0.0.0.0" in p.stderr and "WETDEM_API_TOKEN" in p.stderr


def test_public_bind_with_token_guards_every_route_but_healthz(tmp_path):
    port = free_port()
    env = {"WETDEM_DATA_DIR": str(tmp_path), "WETDEM_API_TOKEN": "s3cret",
           "WETDEM_WORKER_TOKEN": "w0rker", "PATH": "/usr/bin:/bin",
           "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "service.cli", "serve", "--host",
                             "0.0.0.0", "--port", str(port)], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    try:
        for _ in range(150):
            try:
                if httpx.get(url + "/healthz").status_code == 200:
                    break
            except httpx.TransportError:
                time.sleep(0.1)
        assert httpx.get(url + "/healthz").status_code == 200
        for path in ("/v1/jobs", "/v1/sweeps", "/v1/schedules", "/metrics", "/docs"):
            r = httpx.get(url + path)
            assert r.status_code == 401, path
            assert r.headers["www-authenticate"] == "Bearer"
        assert httpx.get(url + "/v1/jobs",
                         headers={"Authorization": "Bearer wrong"}).status_code == 401
        ok = httpx.post(url + "/v1/jobs", json={"spec": tiny_spec(1)},
                        headers={"Authorization": "Bearer s3cret"})
        assert ok.status_code == 201
        assert httpx.post(url + "/v1/jobs", json={"spec": tiny_spec(2)}).status_code == 401
        # the CLI sends WETDEM_API_TOKEN as its bearer
        ls = subprocess.run([sys.executable, "-m", "service.cli", "ls", "--json", "--url",
                             url], cwd=ROOT, env=env, capture_output=True, text=True,
                            timeout=60)
        assert ls.returncode == 0, ls.stderr
        assert ok.json()["id"] in ls.stdout
        no_token = dict(env)
        no_token.pop("WETDEM_API_TOKEN")
        ls = subprocess.run([sys.executable, "-m", "service.cli", "ls", "--url", url],
                            cwd=ROOT, env=no_token, capture_output=True, text=True,
                            timeout=60)
        assert ls.returncode == 6 and "401" in ls.stderr      # EXIT_AUTH
        assert "WETDEM_API_TOKEN" in ls.stderr
    finally:
        proc.terminate()
        proc.wait(15)


def test_metrics_in_prometheus_text_format(tmp_path, database_url):
    svc = Service(tmp_path, database_url=database_url).start()
    try:
        for k in range(3):
            svc.post("/v1/jobs", {"spec": tiny_spec(40 + k, count=20)})
        first = svc.get("/metrics")
        assert first.status_code == 200
        assert first.headers["content-type"].startswith("text/plain")
        assert 'wetdem_jobs{state="queued"} 3.0' in first.text
        assert "wetdem_queue_depth 3.0" in first.text
        svc.start_worker(concurrency=1)
        deadline = time.time() + 120
        while 'wetdem_jobs{state="succeeded"} 3.0' not in svc.get("/metrics").text:
            assert time.time() < deadline
            time.sleep(0.3)
        text = svc.get("/metrics").text
        assert "wetdem_queue_depth 0.0" in text
        assert 'wetdem_job_duration_seconds_count 3.0' in text
        assert 'wetdem_job_duration_seconds_bucket{le="+Inf"} 3.0' in text
        assert "# TYPE wetdem_worker_heartbeat_age_seconds gauge" in text
    finally:
        svc.stop()
