"""A request to stop the run in this process (`request_stop`, safe from a signal handler,
as worker/child.py's SIGTERM handler): at its next equilibrium check the run writes its
checkpoint, then raises stages.Interrupted with the reason, so that it loses nothing
past that check."""

_REASONS = []


def request_stop(reason="stop requested"):
    _REASONS.append(reason)


def stop_reason():
    """The first reason a stop was asked for, or None."""
    return _REASONS[0] if _REASONS else None
