"""A request to stop the run in this process (`request_stop`, safe from a signal handler,
as worker/child.py's SIGTERM handler): at its next equilibrium check the run writes its
checkpoint, then raises stages.Interrupted with the reason, so that it loses nothing
past that check.

`StageWait`: raised by a run whose stage store gives the slot back rather than wait
(`store.gives_back`, a worker's: worker/stages.py) when the next stage is one another job
computes; its checkpoint is saved first, and the job waits, queued, for that stage."""

_REASONS = []


def request_stop(reason="stop requested"):
    _REASONS.append(reason)


def stop_reason():
    """The first reason a stop was asked for, or None."""
    return _REASONS[0] if _REASONS else None


class StageWait(Exception):
    """The run stopped to wait for stage `key`, which `holder` computes."""

    def __init__(self, key, holder):
        super().__init__(f"waiting for stage {key} computed by {holder}")
        self.key, self.holder = key, holder


def wait_target(keys, parents, k, held):
    """(key, holder) to wait for: the last stage of the chain from stage k that one job
    computes (held: key → holder), so that a waiter waits once for a shared prefix."""
    j, who = k, held[keys[k]]
    while j + 1 < len(keys) and parents[j + 1] == j and held.get(keys[j + 1]) == who:
        j += 1
    return keys[j], who
