"""Progress on stderr: lines of a local run, and the live bar (or, when stderr is not a
terminal, a line per change) of `wetdem wait`; off a terminal a line at least every
LINE_EVERY_S seconds either way, so a log shows the run is alive."""

import sys
import time

import typer

from .common import err

LINE_EVERY_S = 30.0
TERMINAL_EVERY_S = 2.0


def progress_printer(every=None):
    """A progress callback writing a line to stderr on each new phase and otherwise
    every `every` seconds (2 on a terminal, else LINE_EVERY_S)."""
    t0 = time.perf_counter()
    if every is None:
        every = TERMINAL_EVERY_S if sys.stderr.isatty() else LINE_EVERY_S
    last = {"t": None, "phase": None}

    def progress(fraction, phase, message):
        now = time.perf_counter()
        if phase == last["phase"] and last["t"] is not None and now - last["t"] < every \
                and phase != "done":
            return
        last.update(t=now, phase=phase)
        typer.echo(f"[{now - t0:7.1f} s {100 * fraction:5.1f} %] {phase}: "
                   f"{message}", err=True)

    return progress


class Watch:
    """A live progress bar on a terminal stderr (rich), else a line per change."""

    def __init__(self, every=LINE_EVERY_S):
        self.live = sys.stderr.isatty()
        self.t0 = time.monotonic()
        self.last = None
        self.every = every
        self.last_t = None

    def __enter__(self):
        if self.live:
            from rich.console import Console
            from rich.progress import (BarColumn, Progress, SpinnerColumn, TaskProgressColumn,
                                       TextColumn, TimeElapsedColumn)

            self.bar = Progress(SpinnerColumn(),
                                TextColumn("{task.description}", markup=False),
                                BarColumn(), TaskProgressColumn(), TimeElapsedColumn(),
                                TextColumn("{task.fields[eta]}"),
                                console=Console(stderr=True))
            self.bar.start()
            self.task = self.bar.add_task("", total=1.0, eta="")
        return self

    def update(self, key, text, fraction, eta=None, ended=None):
        """ended: the state of a job or sweep that ended otherwise than succeeded,
        shown instead of its percentage."""
        if self.live:
            self.bar.update(self.task, description=text if ended is None else
                            f"{text} [{ended}]", completed=fraction,
                            eta="" if eta is None else f"about {eta:.0f} s left")
            return
        now = time.monotonic()
        key = (key, int(10 * fraction), ended)  # a line per change, and per 10 %
        if key != self.last or self.last_t is None or now - self.last_t >= self.every:
            self.last, self.last_t = key, now
            where = f"{100 * fraction:5.1f} %" if ended is None else ended
            tail = "" if eta is None or ended else f" · about {eta:.0f} s left"
            err(f"[{now - self.t0:7.1f} s {where}] {text}{tail}")

    def __exit__(self, *exc):
        if self.live:
            self.bar.stop()
