"""uvicorn on a slow disk: every os.fsync sleeps WETDEM_TEST_FSYNC_DELAY_S first (as a
large file's fsync does on a busy disk); for the tests that the service keeps answering."""

import os
import sys
import time

_fsync = os.fsync
_delay = float(os.environ.get("WETDEM_TEST_FSYNC_DELAY_S", "0"))


def slow_fsync(fd):
    time.sleep(_delay)
    _fsync(fd)


os.fsync = slow_fsync

if __name__ == "__main__":
    from uvicorn.main import main

    sys.argv[0] = "uvicorn"
    main()
