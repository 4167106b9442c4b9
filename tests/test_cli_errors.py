"""The client commands' errors: a sweep or spec refused before anything is sent (with the
sweep's own paths and the field meant), and a 401/403 naming WETDEM_API_TOKEN with an
exit status of its own (6)."""

import os
import subprocess
import sys

import pytest

from service_harness import ROOT, Service, free_port, scaled

TOKEN = "api-token-" + "a" * 24
WORKER_TOKEN = "worker-token-" + "b" * 24

SWEEP = """
name = "typo"
[base.specimen]
radii_mm = [3.0, 2.0]
fractions = [1, 1]
count = 30
width_mm = 30.0
seed = 1
[base.protocol]
wet_at_mpa = [0.1]
ramp_increment_mpa = 0.1
[grid]
"specimen.sed" = [1, 2, 3, 4, 5, 6]
"""


def wetdem(*args, env=None):
    base = {k: v for k, v in os.environ.items() if k != "WETDEM_API_TOKEN"}
    base["PYTHONPATH"] = str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")
    return subprocess.run([sys.executable, "-m", "service.cli", *args], cwd=ROOT,
                          env={**base, **(env or {})}, capture_output=True, text=True,
                          timeout=scaled(60))


def test_submit_refuses_a_bad_sweep_before_sending_it(tmp_path):
    f = tmp_path / "typo.toml"
    f.write_text(SWEEP)
    closed = f"http://127.0.0.1:{free_port()}"   # nothing listens: a send would exit 3
    p = wetdem("submit", str(f), "--url", closed)
    assert p.returncode == 2, p.stderr
    assert "nothing was sent" in p.stderr
    lines = [x for x in p.stderr.splitlines() if "specimen.sed" in x]
    assert lines == ["  grid.\"specimen.sed\": unknown field (did you mean 'seed'?)"]
    # a single spec likewise, with the unit mistake named first
    f = tmp_path / "job.toml"
    f.write_text(SWEEP.split("[grid]")[0].replace("[base.", "[")
                 .replace("name = \"typo\"", "").replace("radii_mm = [3.0, 2.0]",
                                                          "radii_mm = [0.003, 0.002]"))
    p = wetdem("submit", str(f), "--url", closed)
    assert p.returncode == 2, p.stderr
    assert p.stderr.splitlines()[1] == (
        "  specimen.radii_mm: 0.003 looks like metres; radii_mm is in mm (0.003 m = 3 mm)")


def test_exit_status_6_is_documented():
    p = wetdem("--help")
    assert "6 needs a token (401/403: set WETDEM_API_TOKEN)" in " ".join(p.stdout.split())


@pytest.mark.integration
def test_a_401_or_403_names_the_token_variable_and_exits_6(tmp_path):
    svc = Service(tmp_path, env={"WETDEM_API_TOKEN": TOKEN,
                                 "WETDEM_WORKER_TOKEN": WORKER_TOKEN}).start()
    try:
        p = wetdem("ls", "--url", svc.url)
        assert p.returncode == 6, p.stderr
        assert "401" in p.stderr and "set WETDEM_API_TOKEN to the service's API token" \
            in p.stderr
        p = wetdem("ls", "--url", svc.url, env={"WETDEM_API_TOKEN": "wrong-" + "c" * 24})
        assert p.returncode == 6 and "WETDEM_API_TOKEN is set but not accepted" in p.stderr
        p = wetdem("ls", "--url", svc.url, env={"WETDEM_API_TOKEN": WORKER_TOKEN})
        assert p.returncode == 6 and "403" in p.stderr and "not the worker token" in p.stderr
        p = wetdem("ls", "--url", svc.url, env={"WETDEM_API_TOKEN": TOKEN})
        assert p.returncode == 0, p.stderr
    finally:
        svc.stop()
