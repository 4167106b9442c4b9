"""The supervisor's pause between two turns of its loop: until a job process exits, a
transfer ends, or `seconds` pass, whichever comes first — so that a finished child's
results go up, and the next job is claimed, at once rather than on the next poll."""

import os
from multiprocessing.connection import wait


class Wake:
    def __init__(self):
        # never closed: a transfer thread may nudge until the process ends
        self.r, self.w = os.pipe()
        os.set_blocking(self.r, False)
        os.set_blocking(self.w, False)

    def nudge(self, *_):
        """Wake the loop (from any thread; a future's done callback)."""
        try:
            os.write(self.w, b".")
        except BlockingIOError:   # the pipe is full: the loop will wake anyway
            pass

    def pause(self, seconds, sentinels=()):
        """Wait for a nudge or one of the processes' sentinels, at most `seconds`."""
        wait([self.r, *sentinels], timeout=seconds)
        try:
            while os.read(self.r, 4096):
                pass
        except BlockingIOError:
            pass
