"""`wetdem slurm autoscale`: a Slurm fleet of workers that follows the queue.

In the foreground, every --interval seconds: ask the service for the work waiting for
this installation's engine identity (GET /v1/worker/queue, with the worker token), list
its own tasks in squeue (those whose Slurm comment is this autoscaler's tag for that
identity, service/cli/slurm_script.py: so a restart finds them and submits nothing
twice), decide (service/cli/autoscale_plan.py) and act: `wetdem slurm submit`'s script
and token rules (service/cli/slurm.py), each submission an array whose comment says
why, which `wetdem slurm ls` shows. A service or squeue that does not answer changes
nothing (it tries again at the next interval). Stopping it leaves its tasks: burst ones
end when the queue has nothing for them, `wetdem slurm cancel` ends the rest.
"""

import os
import re
import shutil
import signal
import threading
import time
from pathlib import Path
from typing import Annotated

import typer

from .autoscale_plan import decide
from .common import EXIT_UNREACHABLE, err, print_json
from .slurm import ACTIVE, DEFAULT_DIR, app, bad, launch, prepare, slurm, squeue_tasks
from .slurm_script import DEFAULT_STOP_S, JOB_NAME, autoscale_comment, autoscale_tag


def stamp():
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def own_tasks(job_name, engine):
    """This autoscaler's active tasks (its tag for `engine` in their comment)."""
    out = []
    for r in squeue_tasks(job_name):
        tag = autoscale_tag(r["comment"])
        if tag and tag["engine"] == engine and r["state"] in ACTIVE:
            out.append({**r, "role": tag["role"]})
    return out


def work_waiting(url, token, engine):
    """The service's counts for `engine`; None (and a message) if it does not answer."""
    from ..client import Client, ClientError

    try:
        with Client(url, timeout=15.0, token=token or "") as c:
            return c.work_waiting(engine)
    except ClientError as exc:
        err(f"{stamp()} the service at {url} does not answer ({exc}): no change")
        return None


def step(plan, engine, limits, token, dry_run):
    """One round: (decision, submitted array IDs, cancelled task IDs), or None if the
    service did not answer. Exit statuses of Slurm's commands raise typer.Exit."""
    work = work_waiting(plan["url"], token, engine)
    if work is None:
        return None
    if dry_run and shutil.which("squeue") is None:
        err("(squeue is not on PATH: counting no tasks of this autoscaler)")
        tasks = []
    else:
        tasks = own_tasks(plan["job_name"], engine)   # reads only
    d = decide(work, tasks, **limits)
    submitted, cancelled = [], []
    if dry_run:
        return d, submitted, cancelled
    if d.cancel:
        slurm(["scancel", *d.cancel], "cancel")
        cancelled = list(d.cancel)
    for role, n in (("floor", d.submit_floor), ("burst", d.submit_burst)):
        if n:
            why = f"{stamp()} submitted {n} for {d.why}"
            job_id, _ = launch(plan, n, burst=role == "burst",
                               comment=autoscale_comment(engine, role, why))
            submitted.append(job_id)
    return d, submitted, cancelled


@app.command("autoscale")
def autoscale(
    max_workers: Annotated[int, typer.Option(min=1, max=100_000, help="at most this many "
                                             "pending + running tasks")],
    cpus_per_task: Annotated[int, typer.Option(min=1, help="CPUs of each task; its worker "
                                               "runs that many jobs at once")],
    time_limit: Annotated[str, typer.Option("--time", help="walltime of each task, "
                                            "HH:MM:SS or D-HH:MM:SS")],
    min_workers: Annotated[int, typer.Option(min=0, help="tasks kept while the queue is "
                                             "empty (workers that stay; the others "
                                             "exit when it drains)")] = 0,
    partition: Annotated[str | None, typer.Option(help="Slurm partition")] = None,
    mem: Annotated[str | None, typer.Option(help="memory of each task (sbatch --mem: "
                                            "4000 MB, 500M, 4G)")] = None,
    account: Annotated[str | None, typer.Option(help="the Slurm account to charge")] = None,
    sbatch_arg: Annotated[list[str] | None, typer.Option(
        "--sbatch-arg", help="one more argument for sbatch (repeatable)")] = None,
    interval: Annotated[float, typer.Option(min=0.5, help="seconds between two looks "
                                            "at the queue")] = 30.0,
    once: Annotated[bool, typer.Option("--once", help="decide and act once, then exit")]
        = False,
    dry_run: Annotated[bool, typer.Option("--dry-run", help="print the decision; submit "
                                          "and cancel nothing")] = False,
    stop_before: Annotated[int | None, typer.Option(
        min=1, max=65535, help=f"seconds before the walltime at which Slurm sends SIGTERM "
                               f"(default {DEFAULT_STOP_S}, or half the walltime)")] = None,
    url: Annotated[str | None, typer.Option(
        "--url", help="the service as the compute nodes (and this host) reach it "
                      "(default: WETDEM_URL)", show_default=False)] = None,
    directory: Annotated[Path, typer.Option(
        "--dir", help="where scripts and task logs go (one private directory per "
                      "submission)")] = DEFAULT_DIR,
    data_dir: Annotated[Path | None, typer.Option(
        help="the workers' WETDEM_DATA_DIR (default: a fresh one per task)")] = None,
    job_name: Annotated[str, typer.Option(help="the tasks' Slurm job name")] = JOB_NAME,
    as_json: Annotated[bool, typer.Option("--json", help="--once: the decision as "
                                          "JSON")] = False,
):
    """Keep pending + running worker tasks in line with the queued work of this
    installation's engine identity (at most --max-workers, back to --min-workers)."""
    if min_workers > max_workers:
        bad(f"--min-workers {min_workers} is more than --max-workers {max_workers}")
    plan = prepare(cpus_per_task=cpus_per_task, time_limit=time_limit,
                   partition=partition, mem=mem, account=account, sbatch_arg=sbatch_arg,
                   stop_before=stop_before, url=url, directory=directory,
                   data_dir=data_dir, job_name=job_name)
    if any(re.match(r"^--?(comment|array|job-name|J|a)\b", a.strip()) for a in plan[
            "extra_args"]):
        bad("--sbatch-arg --comment, --array or --job-name: the autoscaler sets them "
            "(it finds its tasks by their comment)")
    from engine.identity import ENGINE_IDENTITY, OVERRIDE_ENV

    engine = ENGINE_IDENTITY
    if not re.match(r"^\S+$", engine):
        bad(f"the engine identity {engine!r} holds whitespace ({OVERRIDE_ENV})")
    if os.environ.get(OVERRIDE_ENV, "").strip():
        err(f"warning: {OVERRIDE_ENV} is set here; the tasks do not get it (their workers "
            f"compute their own identity): counting the work of {engine}")
    if not plan["token"] and not dry_run:
        err("warning: WETDEM_WORKER_TOKEN is not set: the workers will send no token")
    token = plan["token"] or os.environ.get("WETDEM_API_TOKEN")
    limits = dict(cpus_per_task=cpus_per_task, max_workers=max_workers,
                  min_workers=min_workers)
    stop = threading.Event()
    if not once:
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda *_: stop.set())
        err(f"{stamp()} autoscaling {job_name} tasks for engine {engine} against "
            f"{plan['url']}: {min_workers} to {max_workers} task(s) of {cpus_per_task} "
            f"CPU(s), every {interval:g} s")
    last = None
    while True:
        try:
            out = step(plan, engine, limits, token, dry_run)
        except typer.Exit:      # Slurm refused or is missing: the message is out
            if once:
                raise
            out = None
        if once:
            if out is None:
                raise typer.Exit(EXIT_UNREACHABLE)
            report(*out, dry_run=dry_run, as_json=as_json)
            return
        if out is not None:
            d, submitted, cancelled = out
            line = f"{d.why}: {d.action()}"
            if line != last or submitted or cancelled:
                err(f"{stamp()} {line}" + (f" (arrays {', '.join(submitted)})"
                                           if submitted else ""))
            last = line
        if stop.wait(interval):
            break
    err(f"{stamp()} stopped; its tasks keep running (burst tasks end when the queue "
        f"has nothing for them; `wetdem slurm cancel` ends them all)")


def report(d, submitted, cancelled, dry_run, as_json):
    """The decision of --once (--dry-run: what it would do), on stdout."""
    if as_json:
        print_json({**d.as_json(), "dry_run": dry_run, "submitted": submitted,
                    "cancelled": cancelled})
        return
    typer.echo(d.why)
    typer.echo(("would " if dry_run else "") + d.action()
               + (f" (arrays {', '.join(submitted)})" if submitted else ""))
