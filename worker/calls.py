"""Calls to the service with retries: a `Caller` keeps the backoff of one line of calls
(the supervisor's claims, the heartbeat thread, each job's transfers), so that a service
that does not answer slows that line only, and a 429 is sent again after its Retry-After.

A call's answer is the service's, or one of the sentinels: DOWN (no usable answer now:
logged, tried again later), LOST (the lease is not the job's any more: stop), or a
`Refused` (the service refused the request itself, a 413 or a 422: sending it again
cannot help).
"""

import logging
import time

from service.client.worker import Busy, LeaseLost, Refused, ServiceDown

log = logging.getLogger("wetdem.worker")
BACKOFF_FIRST_S = 0.25
BACKOFF_CAP_S = 10.0
DOWN = object()    # what a call returns when the service did not take it (retried later)
LOST = object()    # ... when the service said the lease is not the job's any more


class Caller:
    def __init__(self, lease_seconds):
        """lease_seconds() → the lease now (the service says it in its answers)."""
        self.lease_seconds = lease_seconds
        self.failures = 0
        self.retry_at = 0.0

    def ready(self):
        return time.monotonic() >= self.retry_at

    def __call__(self, what, fn, lost_expected=False):
        """fn() → its answer; DOWN if the service did not answer (or asked to wait),
        LOST if it refused the lease (logged unless `lost_expected`), the `Refused` if
        it refused the request."""
        if not self.ready():
            return DOWN
        try:
            result = fn()
        except LeaseLost as exc:
            if not lost_expected:
                log.info("%s: lease lost (%s)", what, exc)
            result = LOST
        except Refused as exc:
            log.warning("%s: refused by the service (%s)", what, exc)
            return exc
        except Busy as exc:   # not a failure: the service asks to send again later
            self.retry_at = time.monotonic() + exc.retry_after
            log.info("%s: the service is busy (%s); again in %.2f s", what, exc,
                     exc.retry_after)
            return DOWN
        except (ServiceDown, OSError) as exc:
            self.failures += 1
            # capped at a quarter of the lease: after a restart the service waits one
            # lease before it takes over expired leases, so a heartbeat gets in first
            cap = min(BACKOFF_CAP_S, max(BACKOFF_FIRST_S, self.lease_seconds() / 4))
            delay = min(cap, BACKOFF_FIRST_S * 2 ** min(self.failures - 1, 16))
            self.retry_at = time.monotonic() + delay
            log.warning("service unavailable during %s (%s); attempt %d, next in %.2f s",
                        what, str(exc).splitlines()[0][:300] if str(exc) else
                        type(exc).__name__, self.failures, delay)
            return DOWN
        if self.failures:
            log.warning("service reachable again after %d failed attempts", self.failures)
            self.failures = 0
        return result
