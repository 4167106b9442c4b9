"""The `wetdem` command line on bad input files, signals, a busy port and its help, run
as real processes (issue 8, item 7)."""

import json
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

import engine

from test_cli import ROOT, TINY, wetdem

CLOSED_URL = "http://127.0.0.1:9"  # nothing is sent: the file is refused first

BAD_FILES = {
    "nan.toml": (TINY.replace("width_mm = 35.0", "width_mm = nan").encode(),
                 "holds nan at specimen.width_mm: numbers must be finite"),
    "inf.toml": (TINY.replace("friction = 0.5", "friction = -inf").encode(),
                 "holds -inf at material.friction: numbers must be finite"),
    "nan.json": (b'{"specimen": {"width_mm": NaN}}', "holds NaN: numbers must be finite"),
    "arrays.toml": ((TINY + "[x]\ny = " + "[" * 1000 + "]" * 1000 + "\n").encode(),
                    "nests tables or arrays too deeply"),
    "tables.toml": ((TINY + "[" + ".".join(f"t{i}" for i in range(1000)) + "]\nz = 1\n")
                    .encode(), "nests tables or arrays too deeply at t0.t1.t2"),
    "objects.json": (b'{"a":' * 1000 + b"1" + b"}" * 1000,
                     "nests tables or arrays too deeply"),
    "date.toml": ((TINY + "[x]\nwhen = 2026-12-15T10:00:00Z\n").encode(),
                  "holds the date or time 2026-12-15 10:00:00+00:00 at x.when: give it as a "
                  "string"),
    "surrogate.json": (b'{"name": "a\\ud800b", "specimen": {}}',
                       "holds a lone surrogate (\\ud800-\\udfff) in a string at name"),
    "latin1.toml": (TINY.encode().replace(b"seed = 1", b"seed = 1 # caf\xe9"),
                    "is not UTF-8 text (byte 0xe9 on line 7)"),
}


@pytest.mark.parametrize("name", list(BAD_FILES))
def test_a_bad_file_is_one_line_and_exit_2_in_run_and_submit(tmp_path, name):
    data, message = BAD_FILES[name]
    f = tmp_path / name
    f.write_bytes(data)
    for args in (["run", str(f), "-o", str(tmp_path / "out.h5")],
                 ["submit", str(f), "--url", CLOSED_URL]):
        p = wetdem(*args)
        assert p.returncode == 2, (args, p.stderr)
        assert p.stderr.startswith(f"error: {f} {message}"), p.stderr
        assert p.stderr.count("\n") == 1, p.stderr  # one line
        assert "Traceback" not in p.stderr and p.stdout == ""
    assert not (tmp_path / "out.h5").exists()


SLOW = TINY.replace("count = 40", "count = 150").replace("width_mm = 35.0", "width_mm = 60.0") \
    .replace("wet_at_mpa = [0.2]", "wet_at_mpa = [0.1, 0.2, 0.3]") \
    + "[numerics]\ncheckpoint_every_s = 0.2\n"


def test_sigterm_stops_run_like_ctrl_c_and_the_checkpoint_resumes(tmp_path):
    spec = tmp_path / "slow.toml"
    spec.write_text(SLOW)
    ref = wetdem("run", str(spec), "-o", str(tmp_path / "ref.h5"), "--json")
    assert ref.returncode == 0, ref.stderr
    out = tmp_path / "out.h5"
    proc = subprocess.Popen([sys.executable, "-m", "service.cli", "run", str(spec), "-o",
                             str(out), "--json"], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    seen = []
    for line in proc.stderr:  # a stage boundary has passed: a checkpoint is on disk
        seen.append(line)
        if "compress 0.2 MPa" in line:
            proc.send_signal(signal.SIGTERM)
            break
    stdout, rest = proc.communicate(timeout=120)
    assert proc.returncode == 1, "".join(seen) + rest
    assert f"interrupted; resume with the same command (checkpoint {out}.ckpt)" in rest
    assert "Traceback" not in rest and stdout == ""
    assert Path(f"{out}.ckpt").exists() and not out.exists()
    resumed = wetdem("run", str(spec), "-o", str(out), "--json")
    assert resumed.returncode == 0, resumed.stderr
    assert "specimen: specimen" not in resumed.stderr  # it did not start over
    a, b = json.loads(resumed.stdout), json.loads(ref.stdout)
    assert a.pop("timing")["steps"] == b.pop("timing")["steps"]
    assert a == b  # bitwise the numbers of the uninterrupted run
    assert not Path(f"{out}.ckpt").exists()


@pytest.mark.parametrize("command", ["up", "serve"])
def test_a_busy_port_is_a_hint_not_errno_98(tmp_path, command):
    with socket.create_server(("127.0.0.1", 0)) as busy:
        port = busy.getsockname()[1]
        args = [command, "--host", "127.0.0.1", "--port", str(port)]
        if command == "up":
            args += ["--data-dir", str(tmp_path / "data"), "--workers", "1"]
        p = wetdem(*args)
    assert p.returncode == 2, p.stderr
    assert f"port {port} on 127.0.0.1 is already in use" in p.stderr
    assert f"try --port {port + 1}" in p.stderr
    assert "Errno" not in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "data").exists()  # nothing started, nothing made


def test_version_option_and_plain_help():
    p = wetdem("--version")
    assert p.returncode == 0 and p.stdout.strip() == engine.__version__
    helps = {cmd: wetdem(*cmd.split(), "--help") for cmd in
             ("pack", "run", "submit", "ls", "up", "schedule add", "results", "")}
    for cmd, h in helps.items():
        assert h.returncode == 0, (cmd, h.stderr)
        assert "<bool>" not in h.stdout, cmd
    assert "--version" in helps[""].stdout
    pack = helps["pack"].stdout
    for unit in ("box width [mm]", "disk radii [mm]", "[MPa]", "[N/m]", "[1/s]"):
        assert unit in pack, unit
    assert "--json " in pack and "--json <" not in pack  # a flag takes no value
    name_help = " ".join(helps["schedule add"].stdout.split())
    assert "--name <str> the schedule's name (default: the sweep's `name` in FILE" in \
        name_help
