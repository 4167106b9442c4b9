"""Progress on stderr: a line per update of a local run, and the live bar (or a line
per change when stderr is not a terminal) of `wetdem wait`."""

import sys
import time

import typer

from .common import err


def progress_printer():
    """A progress callback that writes one line per update to stderr."""
    t0 = time.perf_counter()

    def progress(fraction, phase, message):
        typer.echo(f"[{time.perf_counter() - t0:7.1f} s {100 * fraction:5.1f} %] {phase}: "
                   f"{message}", err=True)

    return progress


class Watch:
    """A live progress bar on a terminal stderr (rich), else a line per change."""

    def __init__(self):
        self.live = sys.stderr.isatty()
        self.t0 = time.monotonic()
        self.last = None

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

    def update(self, key, text, fraction, eta=None):
        if self.live:
            self.bar.update(self.task, description=text, completed=fraction,
                            eta="" if eta is None else f"eta {eta:.0f} s")
            return
        key = (key, int(10 * fraction))  # a line per change, and per 10 %
        if key != self.last:
            self.last = key
            err(f"[{time.monotonic() - self.t0:7.1f} s {100 * fraction:5.1f} %] {text}")

    def __exit__(self, *exc):
        if self.live:
            self.bar.stop()
