"""A PostgreSQL 15 cluster of a test's own (initdb in a temporary directory, another
port), which the test may stop and start; never the server the other tests share."""

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from service_harness import free_port

BIN = Path("/usr/lib/postgresql/15/bin")


def _as_postgres(cmd):
    # initdb and postgres refuse to run as root: as the postgres user then
    if os.geteuid() == 0:
        cmd = ["runuser", "-u", "postgres", "--", *cmd]
    return subprocess.run(cmd, check=True, capture_output=True, text=True, timeout=120)


class Cluster:
    def __init__(self):
        self.dir = Path(tempfile.mkdtemp(prefix="wetdem-pg-", dir="/tmp"))
        self.port = free_port()
        if os.geteuid() == 0:
            shutil.chown(self.dir, "postgres", "postgres")
        _as_postgres([str(BIN / "initdb"), "-D", str(self.dir / "data"), "-U", "wetdem",
                      "--auth=trust", "-E", "UTF8"])
        self.url = f"postgresql+psycopg://wetdem@127.0.0.1:{self.port}/postgres"

    def start(self):
        _as_postgres([str(BIN / "pg_ctl"), "-D", str(self.dir / "data"), "-w", "-l",
                      str(self.dir / "log"), "-o",
                      f"-p {self.port} -c listen_addresses=127.0.0.1 -k {self.dir}",
                      "start"])
        return self

    def stop(self, mode="fast"):
        _as_postgres([str(BIN / "pg_ctl"), "-D", str(self.dir / "data"), "-w", "-m", mode,
                      "stop"])

    def remove(self):
        try:
            self.stop("immediate")
        except subprocess.CalledProcessError:
            pass      # not running
        shutil.rmtree(self.dir, ignore_errors=True)
