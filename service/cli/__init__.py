"""The `wetdem` command line, a package by role: local.py (engine commands: `pack`,
`run`, `plot FILE`, `version`), server.py (`serve`, `worker`, `up`), the client
commands (httpx against --url, default WETDEM_URL or http://127.0.0.1:8000):
client_cmds.py (`submit`, `ls`, `show`, `wait`), extend.py (`extend`), bundle.py (`bundle`, `unbundle`), results_cmds.py (`results`, `plot ID`,
`download`), control_cmds.py (`cancel`, `retry`); schedules.py
(`schedule …`), viz.py (`export`, `movie`), slurm.py (`slurm submit|ls|cancel`: workers
as a Slurm job array), autoscale.py (`slurm autoscale`, deciding by autoscale_plan.py);
tables.py and progress.py render, common.py holds the shared options, the service
connection and the exit statuses.

Progress and logs go to stderr, results to stdout (a table on a terminal, tab-separated
lines when piped, JSON with --json); the exit status (HTTPie's ExitStatus, gh's
`run watch`):
  0 ok, 1 the job/sweep failed or was cancelled (or the service refused: 409),
  2 bad input (a bad file or option, or the service answered 422), 3 cannot reach the
  service, 4 not found, 5 the service failed (5xx or an unexpected answer), 6 the
  service wants a token (401/403: set WETDEM_API_TOKEN), 124 `wait --timeout` ran out,
  130 interrupted (service/cli/exits.py lists them once).
"""

from typing import Annotated

import typer

from . import (autoscale, bundle, client_cmds, control_cmds, exits, extend, local,
               results_cmds, schedules, server, slurm, viz)

# rich_markup_mode=None: plain help, so that "[mm]" stays text (rich markup would eat
# it) and flags show no "<bool>" metavar
app = typer.Typer(add_completion=False, no_args_is_help=True, rich_markup_mode=None,
                  help="wetdem: 2D DEM of wetting-induced collapse in an oedometer.",
                  epilog=exits.epilog())


def _print_version(value: bool):
    if value:
        import engine

        typer.echo(engine.__version__)
        raise typer.Exit()


@app.callback()
def _options(version: Annotated[bool, typer.Option(
        "--version", callback=_print_version, is_eager=True,
        help="print the wetdem version and exit")] = False):
    """wetdem: 2D DEM of wetting-induced collapse in an oedometer."""


for part in (local.app, server.app, client_cmds.app, extend.app, bundle.app,
             results_cmds.app, control_cmds.app, schedules.app, slurm.app):
    for command in part.registered_commands:  # whole first lines in the command lists
        doc = command.help or (command.callback.__doc__ or "")
        command.short_help = command.short_help or doc.strip().split("\n\n")[0]
app.add_typer(local.app)
app.add_typer(server.app)
app.add_typer(client_cmds.app)
app.add_typer(extend.app)
app.add_typer(bundle.app)
app.add_typer(results_cmds.app)
app.add_typer(control_cmds.app)
app.add_typer(viz.app)
app.add_typer(schedules.app, name="schedule")
app.add_typer(slurm.app, name="slurm")


def main():
    try:
        app()
    except ModuleNotFoundError as exc:     # an extra this installation lacks
        from .common import EXIT_BAD_INPUT, err
        from .extras import explain

        message = explain(exc)
        if message is None:
            raise
        err(message)
        raise SystemExit(EXIT_BAD_INPUT) from None
