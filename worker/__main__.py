"""python -m worker [--concurrency N] [--burst]: run jobs from the service's queue."""

import argparse
import logging
import os

from service.settings import Settings

from .supervisor import Supervisor


def main(argv=None):
    ap = argparse.ArgumentParser(prog="wetdem worker", description=__doc__)
    ap.add_argument("--concurrency", type=int, default=os.cpu_count() or 1,
                    help="jobs run at once, each in its own process (default: CPU count)")
    ap.add_argument("--burst", action="store_true", help="drain the queue, then exit")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    logging.getLogger("httpx").setLevel(logging.WARNING)   # not a line per request
    Supervisor(Settings(), args.concurrency, burst=args.burst).run()


if __name__ == "__main__":
    main()
