"""The exit statuses of `wetdem`, listed once: the `--help` epilog is made from this
list, and docs/service.md's "Exit status" table is checked against it
(tests/test_exit_statuses.py)."""

from .common import (EXIT_AUTH, EXIT_BAD_INPUT, EXIT_FAILED, EXIT_INTERRUPTED,
                     EXIT_NOT_FOUND, EXIT_OK, EXIT_SERVICE, EXIT_TIMEOUT, EXIT_UNREACHABLE)

# (status, a few words for --help, what it means in full for the docs' table)
STATUSES = [
    (EXIT_OK, "ok", "ok"),
    (EXIT_FAILED, "job/sweep failed or cancelled (or refused)",
     "the job or sweep failed or was cancelled, or the service refused the request (409); "
     "`run`: interrupted (Ctrl-C or SIGTERM), its checkpoint kept; `slurm`: Slurm refused"),
    (EXIT_BAD_INPUT, "bad input",
     "bad input: a bad file or option, the service's 422 (each field named), a body too "
     "large (413), a port in use, or an extra this installation lacks (the pip command "
     "named)"),
    (EXIT_UNREACHABLE, "cannot reach the service",
     "the service cannot be reached at `--url` / `WETDEM_URL`; `slurm`: Slurm's commands "
     "are not on PATH"),
    (EXIT_NOT_FOUND, "not found", "no such job, sweep, schedule or Slurm task"),
    (EXIT_SERVICE, "service error", "the service failed (a 5xx or an unexpected answer)"),
    (EXIT_AUTH, "needs a token (401/403: set WETDEM_API_TOKEN)",
     "the service wants a token (401) or refused the one given (403): set "
     "`WETDEM_API_TOKEN` to its API token (not the worker token)"),
    (EXIT_TIMEOUT, "wait timed out",
     "`wait --timeout`, or the `--timeout` of `export` or `movie` of a job, ran out"),
    (EXIT_INTERRUPTED, "interrupted", "interrupted (Ctrl-C) while waiting"),
]


def epilog():
    return "Exit status: " + ", ".join(f"{code} {short}" for code, short, _ in STATUSES) + "."
