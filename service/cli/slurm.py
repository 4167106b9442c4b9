"""`wetdem slurm submit|ls|cancel`: workers as a Slurm job array.

`submit` writes an sbatch script (service/cli/slurm_script.py, a pure rendering) into a
private directory (0700; the script 0600) and submits it: N array tasks, each one
`wetdem worker --concurrency C [--burst]` of this same installation (the absolute path
of this interpreter) against the service of WETDEM_URL. The tasks get only
WETDEM_URL, WETDEM_WORKER_TOKEN, PATH and HOME (and VIRTUAL_ENV) of the submitting
environment (--export, never ALL); no token is in the script, and a token in --url or
an --sbatch-arg is refused. Before the walltime Slurm sends SIGTERM to the task's
shell (--signal=B:TERM@margin), which hands it to the worker: the worker ends its job
processes, hands their checkpoints back and releases the jobs, and another worker
resumes them. `scancel` does the same (SIGTERM to every process of the task).
`prepare` (the checks) and `launch` (the private script, sbatch) are also those of
`wetdem slurm autoscale` (service/cli/autoscale.py), whose tasks `ls` shows with why.
"""

import os
import re
import secrets
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Annotated

import typer

from .common import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_NOT_FOUND, EXIT_UNREACHABLE, err
from .common import JsonOption, print_json
from .slurm_script import (DEFAULT_STOP_S, JOB_NAME, autoscale_tag, default_stop_before,
                           exports, render_script, source_root, walltime_seconds, why_of)
from .tables import table

app = typer.Typer(no_args_is_help=True, help="Workers as a Slurm job array.")

DEFAULT_DIR = Path("~/.wetdem/slurm")
ACTIVE = ("PENDING", "CONFIGURING", "RUNNING", "COMPLETING", "SUSPENDED", "REQUEUED",
          "RESIZING", "SIGNALING", "STAGE_OUT", "STOPPED", "RESV_DEL_HOLD",
          "REQUEUE_HOLD", "REQUEUE_FED", "SPECIAL_EXIT")
JOB_ID = re.compile(r"^[0-9]+(_[0-9]+)?$")
SQUEUE_FIELDS = ("job_id", "raw_job_id", "array_job_id", "task_id", "state", "elapsed",
                 "time_limit", "node", "reason", "name", "comment")
# the comment last: the only field a user's --sbatch-arg=--comment=… may fill with "|"
SQUEUE_FORMAT = "|".join(("%i", "%A", "%F", "%K", "%T", "%M", "%l", "%N", "%r", "%j",
                          "%k"))


def private_dir(root: Path):
    """A fresh directory for one submission, under root, both 0700."""
    root = root.expanduser().absolute()
    root.mkdir(parents=True, exist_ok=True, mode=0o700)
    os.chmod(root, 0o700)
    d = root / f"{time.strftime('%Y%m%d-%H%M%S')}-{secrets.token_hex(3)}"
    d.mkdir(mode=0o700)
    os.chmod(d, 0o700)
    return d


def write_private(path: Path, text):
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.chmod(path, 0o600)


def slurm(args, what):
    """Run a Slurm command; its output. A missing command is exit 3, a refusal exit 1."""
    if shutil.which(args[0]) is None:
        err(f"error: {args[0]} is not on PATH: {what} needs Slurm's client commands")
        raise typer.Exit(EXIT_UNREACHABLE)
    proc = subprocess.run(args, capture_output=True, text=True)
    if proc.returncode != 0:
        msg = (proc.stderr or proc.stdout).strip() or f"exit status {proc.returncode}"
        err(f"error: {shlex.join(args[:1])} failed: {msg}")
        raise typer.Exit(EXIT_FAILED)
    return proc.stdout


def reachable(url):
    """Warn (only) if the service does not answer from here: the workers retry."""
    from ..client import Client, ClientError

    try:
        with Client(url, timeout=5.0) as c:
            c.health()
    except ClientError as exc:
        err(f"warning: the service at {url} does not answer from here ({exc}); the "
            f"workers will keep trying to reach it")


def bad(text):
    err(f"error: {text}")
    raise typer.Exit(EXIT_BAD_INPUT)


def check_secrets(url, extra, worker_token, api_token):
    """Refuse (exit 2) a token in --url or an --sbatch-arg (the script, Slurm's record of
    the job and `ps` would show it), an --sbatch-arg that changes what the tasks get
    of the environment, and a worker token that is the API token."""
    api = api_token.strip() if api_token and api_token.strip() else None
    worker = worker_token.strip() if worker_token and worker_token.strip() else None
    if api and worker and api == worker:
        bad("WETDEM_WORKER_TOKEN is WETDEM_API_TOKEN: the tasks would get the API token; "
            "give the workers the service's worker token")
    for name, secret in (("the API token (WETDEM_API_TOKEN)", api),
                         ("the worker token", worker)):
        if secret and secret in url:
            bad(f"--url (or WETDEM_URL) holds {name}: give the service's address only "
                f"(the workers send the worker token in a header)")
        if secret and any(secret in a for a in extra):
            bad(f"an --sbatch-arg holds {name}; the worker token reaches the tasks "
                f"through their environment (and an argument would be stored in the "
                f"job's record)")
    for a in extra:
        if re.match(r"^--?(export|get-user-env)\b", a.strip()):
            bad(f"--sbatch-arg {a.split('=', 1)[0]!r}: the script exports exactly what a "
                f"worker needs ({exports(os.environ)}); it cannot be changed")


MEM = re.compile(r"^[0-9]+[KMGT]?$")
NAME_LIST = re.compile(r"^[A-Za-z0-9_.,+-]+$")


def prepare(*, cpus_per_task, time_limit, partition=None, mem=None, account=None,
            throttle=None, sbatch_arg=None, stop_before=None, url=None,
            directory=DEFAULT_DIR, data_dir=None, job_name=JOB_NAME):
    """Check the options of a submission (exit 2 naming the bad one) and the token rules;
    the render_script arguments but `workers`, `burst` and `directory`, with "where"
    (the submissions' root) and "token" (the worker token of this environment)."""
    try:
        wall = walltime_seconds(time_limit)
    except ValueError as exc:
        bad(str(exc))
    stop = stop_before if stop_before is not None else default_stop_before(wall)
    if stop >= wall:
        bad(f"--stop-before {stop} s is not shorter than --time {time_limit} ({wall} s)")
    url = url or os.environ.get("WETDEM_URL")
    if not url or not url.strip():
        bad("no service URL: set WETDEM_URL (or --url) to the service's address as the "
            "compute nodes reach it")
    if not re.match(r"^https?://[^\s/]+", url):
        bad(f"--url/WETDEM_URL {url!r} is not an http:// or https:// URL")
    if partition is not None and not NAME_LIST.match(partition):
        bad(f"--partition {partition!r}: a partition name (or a comma-separated list)")
    if mem is not None and not MEM.match(mem.strip()):
        bad(f"--mem {mem!r}: a size such as 4000 (MB), 500M, 4G or 1T")
    if account is not None and not re.match(r"^[A-Za-z0-9_.+-]+$", account):
        bad(f"--account {account!r}: a Slurm account name (letters, digits and _.+-)")
    if not re.match(r"^[A-Za-z0-9_.+-]+$", job_name):
        bad(f"--job-name {job_name!r}: use letters, digits and _.+-")
    extra = list(sbatch_arg or [])
    token = os.environ.get("WETDEM_WORKER_TOKEN")
    if token is not None and not token.strip():
        bad("WETDEM_WORKER_TOKEN is blank (empty or whitespace only): set the service's "
            "worker token, or unset it for a service that needs none")
    check_secrets(url, extra, token, os.environ.get("WETDEM_API_TOKEN"))
    where = directory.expanduser().absolute()
    if re.search(r"[\s'\"\\%]", str(where)):
        bad(f"--dir {str(where)!r}: choose a path without spaces, quotes, backslashes or % "
            f"(sbatch directives and file patterns cannot hold them)")
    kw = dict(python=os.path.abspath(sys.executable), cpus_per_task=cpus_per_task,
              time_limit=time_limit.strip(), stop_before_s=stop, url=url.strip(),
              partition=partition, job_name=job_name, extra_args=extra,
              data_dir=data_dir.expanduser().absolute() if data_dir else None,
              export=exports(os.environ), pythonpath=source_root(),
              mem=mem.strip() if mem else None, account=account, throttle=throttle)
    probe = render_script(directory=where / "<submission>", workers=1, **kw)
    for secret in (token, os.environ.get("WETDEM_API_TOKEN")):
        if secret and secret.strip() and secret.strip() in probe:
            bad("a token would be written into the script (in --dir, --data-dir or "
                "--job-name): choose names that do not hold it")
    return {**kw, "where": where, "token": token}


def launch(plan, workers, burst, comment=None):
    """Write the script into a fresh private directory and sbatch it (with --comment if
    given: no token is in it); (array job ID, the directory)."""
    kw = {k: v for k, v in plan.items() if k not in ("where", "token")}
    d = private_dir(plan["where"])
    script = d / "worker.sbatch"
    write_private(script, render_script(directory=d, workers=workers, burst=burst, **kw))
    # --export on the command line too: it wins over an SBATCH_EXPORT of the shell
    args = ["sbatch", "--parsable", f"--export={kw['export']}"]
    if comment:
        args.append(f"--comment={comment}")
    out = slurm([*args, *kw["extra_args"], str(script)], "submit")
    job_id = out.strip().split(";")[0]
    (d / "job_id").write_text(job_id + "\n")
    return job_id, d


@app.command("submit")
def submit(
    workers: Annotated[int, typer.Option(min=1, max=100_000,
                                         help="array tasks, one worker each")],
    cpus_per_task: Annotated[int, typer.Option(min=1, help="CPUs of each task; its worker "
                                               "runs that many jobs at once")],
    time_limit: Annotated[str, typer.Option("--time", help="walltime of each task, "
                                            "HH:MM:SS or D-HH:MM:SS")],
    partition: Annotated[str | None, typer.Option(help="Slurm partition (default: the "
                                                  "cluster's default)")] = None,
    mem: Annotated[str | None, typer.Option(help="memory of each task (sbatch --mem: "
                                            "4000 MB, 500M, 4G)")] = None,
    account: Annotated[str | None, typer.Option(help="the Slurm account to charge")] = None,
    throttle: Annotated[int | None, typer.Option(
        min=1, help="at most this many tasks of the array run at once (--array=…%K)")]
        = None,
    sbatch_arg: Annotated[list[str] | None, typer.Option(
        "--sbatch-arg", help="one more argument for sbatch, e.g. --sbatch-arg=--qos=long "
                             "(repeatable; overrides the script's directives)")] = None,
    burst: Annotated[bool, typer.Option("--burst/--no-burst", help="each worker exits "
                                        "when the queue is empty")] = True,
    stop_before: Annotated[int | None, typer.Option(
        min=1, max=65535, help="seconds before the walltime at which Slurm sends SIGTERM "
                               f"(default {DEFAULT_STOP_S}, or half the walltime if "
                               "shorter)")] = None,
    url: Annotated[str | None, typer.Option(
        "--url", help="the service as the compute nodes reach it (default: WETDEM_URL)",
        show_default=False)] = None,
    directory: Annotated[Path, typer.Option(
        "--dir", help="where the script and the task logs go, one private directory per "
                      "submission (on a file system the compute nodes see)")] = DEFAULT_DIR,
    data_dir: Annotated[Path | None, typer.Option(
        help="the workers' WETDEM_DATA_DIR (default: a fresh directory per task under "
             "$TMPDIR, removed when the task ends)")] = None,
    job_name: Annotated[str, typer.Option(help="the array's Slurm job name")] = JOB_NAME,
    dry_run: Annotated[bool, typer.Option("--dry-run", help="print the script, submit "
                                          "nothing")] = False,
    as_json: JsonOption = False,
):
    """Submit N workers as a Slurm job array; print the array's job ID."""
    plan = prepare(cpus_per_task=cpus_per_task, time_limit=time_limit,
                   partition=partition, mem=mem, account=account, throttle=throttle,
                   sbatch_arg=sbatch_arg, stop_before=stop_before, url=url,
                   directory=directory, data_dir=data_dir, job_name=job_name)
    if dry_run:
        kw = {k: v for k, v in plan.items() if k not in ("where", "token")}
        typer.echo(render_script(directory=plan["where"] / "<submission>",
                                 workers=workers, burst=burst, **kw), nl=False)
        return
    if not plan["token"]:
        err("warning: WETDEM_WORKER_TOKEN is not set: the workers will send no token "
            "(only a service on a loopback bind without one accepts that)")
    url, stop = plan["url"], plan["stop_before_s"]
    reachable(url)
    job_id, d = launch(plan, workers, burst)
    if as_json:
        print_json({"job_id": job_id, "tasks": workers, "script": str(d / "worker.sbatch"),
                    "logs": str(d / f"task-{job_id}_%a.out"), "url": url,
                    "stop_before_s": stop})
        return
    err(f"submitted array {job_id}: {workers} task(s) of {cpus_per_task} CPU(s), "
        f"{time_limit} each, SIGTERM {stop} s before the limit; workers against "
        f"{url}; script {d / 'worker.sbatch'}, logs {d}/task-{job_id}_<task>.out")
    typer.echo(job_id)


def matches(row, job_id):
    """Is the task row that job ID: the array's, the task's, or the task's own number?"""
    return job_id is None or job_id in (row["job_id"], row["array_job_id"],
                                        row["raw_job_id"])


def squeue_tasks(job_name, job_id=None):
    """The tasks squeue still knows of (pending, running, and recently ended ones)."""
    args = ["squeue", "--noheader", "--array", "--states=all", f"--name={job_name}",
            "--me", f"--format={SQUEUE_FORMAT}"]
    rows = []
    for line in slurm(args, "ls").splitlines():
        parts = line.split("|", len(SQUEUE_FIELDS) - 1)
        if len(parts) == len(SQUEUE_FIELDS):
            row = dict(zip(SQUEUE_FIELDS, (p.strip() for p in parts)))
            row["comment"] = "" if row["comment"] == "(null)" else row["comment"]
            rows.append(row)
    return [r for r in rows if matches(r, job_id)]


def sacct_tasks(job_name):
    """Finished tasks from Slurm's accounting, or (None, reason) where it is off."""
    if shutil.which("sacct") is None:
        return [], "sacct is not on PATH"
    proc = subprocess.run(["sacct", "--noheader", "--parsable2", "--allocations",
                           f"--name={job_name}", "--starttime=now-7days",
                           "--format=JobID,JobIDRaw,State,Elapsed,Timelimit,NodeList"],
                          capture_output=True, text=True)
    if proc.returncode != 0:
        return [], (proc.stderr or proc.stdout).strip().splitlines()[0:1] or ["failed"]
    rows = []
    for line in proc.stdout.splitlines():
        p = line.split("|")
        if len(p) != 6:
            continue
        array, _, task = p[0].partition("_")
        rows.append({"job_id": p[0], "raw_job_id": p[1], "array_job_id": array,
                     "task_id": task or None, "state": p[2].split()[0] if p[2] else "",
                     "elapsed": p[3], "time_limit": p[4], "node": p[5], "reason": "",
                     "name": job_name, "comment": ""})
    return rows, None


def tasks(job_name, job_id=None):
    """squeue's tasks, then sacct's that squeue no longer has; (rows, sacct's excuse)."""
    live = squeue_tasks(job_name, job_id)
    old, excuse = sacct_tasks(job_name)
    seen = {r["job_id"] for r in live}
    rows = live + [r for r in old if r["job_id"] not in seen]
    rows = [r for r in rows if matches(r, job_id)]
    for r in rows:
        r["task_id"] = int(r["task_id"]) if (r["task_id"] or "").isdigit() else None
        r["autoscale"] = autoscale_tag(r["comment"])
    rows.sort(key=lambda r: (-int(r["array_job_id"]) if r["array_job_id"].isdigit()
                             else 0, r["task_id"] if r["task_id"] is not None else -1))
    return rows, excuse


@app.command("ls")
def ls(job_id: Annotated[str | None, typer.Argument(
        help="an array's job ID (12) or one task (12_0); default: every array")] = None,
       job_name: Annotated[str, typer.Option(help="the arrays' Slurm job name")] = JOB_NAME,
       as_json: JsonOption = False):
    """The worker arrays' tasks and their states (squeue, then sacct for older ones)."""
    if job_id is not None and not JOB_ID.match(job_id):
        bad(f"{job_id!r} is not a Slurm job ID (12, or 12_0 for one task)")
    rows, excuse = tasks(job_name, job_id)
    if as_json:
        print_json(rows)
        return
    if excuse and not rows:
        err(f"(sacct: {excuse[0]}; tasks that ended long ago are not shown)")
    table(["job", "state", "elapsed", "limit", "node", "reason", "why"],
          [[r["job_id"], r["state"], r["elapsed"], r["time_limit"], r["node"],
            r["reason"] if r["reason"] not in ("None", "") else None,
            why_of(r["autoscale"])] for r in rows],
          title=f"{job_name} tasks")


@app.command("cancel")
def cancel(job_id: Annotated[str | None, typer.Argument(
        help="an array's job ID (12) or one task (12_0); default: every array")] = None,
           job_name: Annotated[str, typer.Option(help="the arrays' Slurm job name")]
           = JOB_NAME):
    """Cancel worker tasks (scancel: SIGTERM, the workers release their jobs)."""
    if job_id is not None and not JOB_ID.match(job_id):
        bad(f"{job_id!r} is not a Slurm job ID (12, or 12_0 for one task)")
    active = [r for r in squeue_tasks(job_name, job_id) if r["state"] in ACTIVE]
    if not active:
        if job_id is None:
            typer.echo("no active worker tasks")
            return
        err(f"error: no pending or running {job_name} task {job_id}")
        raise typer.Exit(EXIT_NOT_FOUND)
    if job_id is None:
        slurm(["scancel", "--me", f"--name={job_name}"], "cancel")
    else:
        # the ID is one of ours (checked above); scancel's --name would widen a task's
        # ID to its whole array while the array is pending
        slurm(["scancel", job_id], "cancel")
    names = ", ".join(r["job_id"] for r in active)
    typer.echo(f"cancelled {len(active)} task(s): {names}")

