"""The sbatch script of a worker array (`wetdem slurm submit`): a pure rendering of the
options, and the few facts of this installation it needs.

The tasks get only what a worker needs: `--export=WETDEM_URL,WETDEM_WORKER_TOKEN,PATH,
HOME` (plus VIRTUAL_ENV where set), never the submitter's whole environment, so the API
token, a database URL or any other secret of the submitting shell stays there. No token
is ever written into the script.
"""

import re
import shlex
import site
import sysconfig
from pathlib import Path

JOB_NAME = "wetdem-worker"
DEFAULT_STOP_S = 120
EXPORTS = ("WETDEM_URL", "WETDEM_WORKER_TOKEN", "PATH", "HOME")
WALLTIME = re.compile(r"^(?:([0-9]+)-)?([0-9]{1,3}):([0-5][0-9]):([0-5][0-9])$")

HEADER = """\
# wetdem workers on Slurm, written by `wetdem slurm submit`. The tasks get only
# WETDEM_URL, WETDEM_WORKER_TOKEN, PATH and HOME (and VIRTUAL_ENV where set) from the
# submitting environment (--export below); the worker token is not in this file.
# Before the walltime Slurm sends SIGTERM to this shell, which hands it to the worker:
# it releases its jobs, which resume elsewhere from their checkpoints.""".splitlines()
TAIL = """\
pid=$!
stop() {
    signalled=1
    echo "$(date -u +%FT%TZ) SIG$1: stopping the worker; it releases its jobs" >&2
    kill -TERM "$pid" 2>/dev/null
}
trap 'stop TERM' TERM
trap 'stop INT' INT
while :; do  # a trapped signal ends `wait` early: then wait on for the worker's status
    signalled=0
    wait "$pid"; rc=$?
    [ "$signalled" = 1 ] || break
done
[ -n "$scratch" ] && rm -rf "$scratch"
exit $rc""".splitlines()


def exports(environ) -> str:
    """The --export value: EXPORTS, plus VIRTUAL_ENV where the submitter has it."""
    names = EXPORTS + (("VIRTUAL_ENV",) if environ.get("VIRTUAL_ENV") else ())
    return ",".join(names)


def source_root():
    """The directory that holds this wetdem's `service` package when the interpreter
    would not find it on its own (a checkout on PYTHONPATH, an editable install), so
    that the tasks run this same code; None for a package in site-packages."""
    import service

    root = Path(service.__file__).resolve().parent.parent
    paths = sysconfig.get_paths()
    sites = {Path(p).resolve() for p in (*site.getsitepackages(), site.getusersitepackages(),
                                          paths["purelib"], paths["platlib"])}
    return None if root in sites else root


def walltime_seconds(text):
    """[D-]HH:MM:SS as seconds; ValueError naming the form otherwise."""
    m = WALLTIME.match(text.strip())
    if not m:
        raise ValueError(f"--time must be HH:MM:SS or D-HH:MM:SS, got {text!r}")
    days, h, mi, s = (int(g) if g else 0 for g in m.groups())
    total = ((days * 24 + h) * 60 + mi) * 60 + s
    if total < 60:
        raise ValueError(f"--time {text!r} is under a minute (Slurm counts minutes)")
    return total


def default_stop_before(walltime_s):
    """The SIGTERM margin: DEFAULT_STOP_S, or half the walltime if that is shorter."""
    return min(DEFAULT_STOP_S, walltime_s // 2)


def render_script(*, python, workers, cpus_per_task, time_limit, stop_before_s, url,
                  directory, partition=None, burst=True, data_dir=None,
                  job_name=JOB_NAME, extra_args=(), export=",".join(EXPORTS),
                  pythonpath=None, mem=None, account=None, throttle=None):
    """The sbatch script of a worker array, as text. Pure: names no secret (the worker
    token reaches the tasks through the variables `export` lists), reads nothing.

    python: the interpreter whose `-m service.cli worker` the tasks run; directory: where
    the tasks start and write their logs (task-<array>_<task>.out); data_dir: the
    workers' WETDEM_DATA_DIR (default: a fresh directory per task under $TMPDIR,
    removed when the task ends); extra_args: the sbatch arguments given on its command
    line too, recorded in a comment; export: the --export list (exports());
    pythonpath: source_root(), set as the tasks' PYTHONPATH when not None; mem: each
    task's memory (sbatch --mem, e.g. 4G); account: the Slurm account to charge;
    throttle: at most that many of the array's tasks run at once (--array=…%K).
    """
    q = shlex.quote
    array = f"0-{workers - 1}" + (f"%{throttle}" if throttle else "")
    directives = [f"--job-name={job_name}", f"--array={array}", "--nodes=1",
                  "--ntasks=1", f"--cpus-per-task={cpus_per_task}", f"--time={time_limit}",
                  f"--signal=B:TERM@{stop_before_s}", f"--export={export}",
                  f"--chdir={directory}", f"--output={directory}/task-%A_%a.out"]
    if partition:
        directives.append(f"--partition={partition}")
    if mem:
        directives.append(f"--mem={mem}")
    if account:
        directives.append(f"--account={account}")
    worker = [python, "-m", "service.cli", "worker", "--concurrency", str(cpus_per_task)]
    if burst:
        worker.append("--burst")
    lines = ["#!/bin/bash", *HEADER, *(f"#SBATCH {d}" for d in directives)]
    if extra_args:
        lines.append("# also given to sbatch: " + shlex.join(extra_args).replace("\n", " "))
    lines += ["set -u", f"export WETDEM_URL={q(url)}"]
    if pythonpath is not None:
        lines.append(f"export PYTHONPATH={q(str(pythonpath))}")
    if data_dir is None:
        lines += ['tmp="${TMPDIR:-/tmp}"',
                  'scratch=$(mktemp -d "$tmp/wetdem-worker-$SLURM_JOB_ID.XXXXXX")',
                  'export WETDEM_DATA_DIR="$scratch"']
    else:
        lines += ["scratch=", f"export WETDEM_DATA_DIR={q(str(data_dir))}"]
    lines += [f"{shlex.join(worker)} &", *TAIL]
    return "\n".join(lines) + "\n"


# The Slurm comment that marks a task of `wetdem slurm autoscale` (its engine identity,
# its role, and why it was submitted): the autoscaler finds its own tasks by it in
# squeue, so a restart of the autoscaler submits nothing twice.
TAG = "wetdem-autoscale"
TAG_RE = re.compile(r"^wetdem-autoscale engine=(\S+) role=(floor|burst)(?:: (.*))?$", re.S)


def autoscale_comment(engine, role, why):
    """The --comment of an autoscaled array ("|" would break squeue's fields)."""
    return f"{TAG} engine={engine} role={role}: {why}".replace("|", "/")


def autoscale_tag(comment):
    """{"engine", "role", "why"} of an autoscaled task's comment, else None."""
    m = TAG_RE.match(comment or "")
    return None if m is None else {"engine": m[1], "role": m[2], "why": m[3] or ""}


def why_of(tag):
    """The `why` column of `wetdem slurm ls`."""
    return None if tag is None else f"autoscale {tag['role']}: {tag['why']}"
