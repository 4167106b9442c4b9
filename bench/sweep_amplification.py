"""What one sweep of a large inline particles_csv costs the service.

    python bench/sweep_amplification.py [--rows 200000] [--jobs 20] [--database-url URL]

A fresh service (uvicorn, SQLite file unless --database-url) gets one sweep whose base
spec carries a `rows`-row particles_csv and whose grid makes `jobs` jobs (friction
varied): the API process's CPU seconds for the POST (from /proc/<pid>/stat), the wall
time of the POST, and how much the database grew (the SQLite file after a checkpoint of
its WAL, or pg_database_size).
"""

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import numpy as np  # noqa: E402
from service_harness import Service  # noqa: E402


def big_csv(rows):
    nx = int(np.ceil(np.sqrt(rows * 1.25)))
    k = np.arange(rows)
    x, y = (k % nx) * 2.2 + 1.1, (k // nx) * 2.2 + 1.1
    r = np.where(k % 2 == 0, 1.0, 0.9)
    return "x_mm,y_mm,r_mm\n" + "".join(f"{a:.3f},{b:.3f},{c:.2f}\n"
                                        for a, b, c in zip(x, y, r))


def cpu_seconds(pid):
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def db_bytes(svc, url):
    if url:
        from sqlalchemy import create_engine, text

        eng = create_engine(url)
        with eng.connect() as c:
            n = c.execute(text("SELECT pg_database_size(current_database())")).scalar()
        eng.dispose()
        return n
    import sqlite3

    with sqlite3.connect(svc.data_dir / "wetdem.db") as c:   # the WAL into the file
        c.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    return (svc.data_dir / "wetdem.db").stat().st_size


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rows", type=int, default=200_000)
    ap.add_argument("--jobs", type=int, default=20)
    ap.add_argument("--database-url", default=None)
    args = ap.parse_args()
    csv = big_csv(args.rows)
    base = {"specimen": {"particles_csv": csv},
            "protocol": {"wet_at_mpa": [0.1], "ramp_increment_mpa": 0.1}}
    grid = {"material.friction": [round(0.2 + 0.01 * k, 3) for k in range(args.jobs)]}
    with tempfile.TemporaryDirectory() as tmp:     # a body limit with room for more rows
        svc = Service(Path(tmp), env={"WETDEM_MAX_BODY_BYTES": str(64 * 1024 ** 2)},
                      database_url=args.database_url).start()
        svc.client.timeout = 600
        try:
            size0 = db_bytes(svc, args.database_url)
            cpu0, t0 = cpu_seconds(svc.server.pid), time.perf_counter()
            r = svc.post("/v1/sweeps", {"name": "big csv", "base": base, "grid": grid})
            wall = time.perf_counter() - t0
            cpu = cpu_seconds(svc.server.pid) - cpu0
            assert r.status_code == 201, r.text[:2000]
            grown = db_bytes(svc, args.database_url) - size0
        finally:
            svc.stop()
    print(f"{args.jobs} jobs of a {args.rows}-row particles_csv ({len(csv) / 1e6:.1f} MB): "
          f"API CPU {cpu:.1f} s, POST wall {wall:.1f} s, database +{grown / 1e6:.1f} MB")


if __name__ == "__main__":
    main()
