"""What the worker's fork server (worker/launch.py) imports before it forks any job
process: the engine and, in the fork server itself, its compiled code — numba's kernels
loaded from its disk cache (compiled there if absent) by one tiny run through every
stage kind of a default spec (specimen, compression, wetting, analyses, results file),
the job process's own modules and the HTTP clients' TLS context — so that each job
process forked from it starts with them loaded. There SIGTERM is ignored,
and every child forked gets the default back."""

import gc
import os
import signal
import tempfile

import engine
from service.client.objects import tls_context

from . import child, stages  # noqa: F401  (what a job process imports: loaded once here)
from .launch import SERVER_ENV

WARM_SPEC = {"specimen": {"radii_mm": [3.0, 2.0], "fractions": [1, 1], "count": 12,
                          "width_mm": 20.0, "seed": 1},
             "protocol": {"wet_at_mpa": [0.1], "ramp_increment_mpa": 0.1,
                          "equilibrium": {"tolerance": 0.05}}}


def warm():
    with tempfile.TemporaryDirectory(prefix="wetdem-warm-") as d:
        engine.run(WARM_SPEC, os.path.join(d, "warm.h5"), threads=1)


if os.environ.get(SERVER_ENV) == str(os.getppid()):   # in the fork server only
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    tls_context()      # the job processes' HTTP clients (their stage store) share it
    os.register_at_fork(
        after_in_child=lambda: signal.signal(signal.SIGTERM, signal.SIG_DFL))
    warm()
    gc.freeze()   # what is loaded now is never collected: the children's pages stay shared
