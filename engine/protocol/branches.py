"""Parallel branches: the independent chains of a plan, each in its own process.

The plan is a tree (engine/protocol/stage_keys.py): the dry chain (specimen, ramp levels),
one branch per wetting stress (starting from the ramp level at that stress) and the
reference chain (starting from the specimen). A chain of stages left to compute starts
as soon as its input state exists, in a process of its own, up to `workers` at once;
each finished stage's output comes back to this process, which stores it (cache,
checkpoint) and starts the chains waiting for it. The outputs are merged in plan order,
so the results are bitwise those of the serial run. A stop asked for (stopping.py, a
SIGTERM) ends the branches, each writing its checkpoint at its next check first.
"""

import ctypes
import multiprocessing
import os
import signal
import time
import traceback
from multiprocessing.connection import wait

from .stopping import request_stop, stop_reason

PROGRESS_EVERY_S = 0.25
KILL_GRACE_S = 2.0
GROUPS = {"generate": "dry", "compress": "dry", "reference_start": "ref", "reference": "ref"}


def segments(run):
    """The chains left to compute, as lists of stage indices, in plan order."""
    segs, tail = [], {}
    for k in run.todo():
        p = run.parents[k]
        group = GROUPS.get(run.stages[k][0])
        if group is not None and p in tail and GROUPS.get(run.stages[p][0]) == group:
            seg = tail.pop(p)
        else:
            segs.append([])
            seg = len(segs) - 1
        segs[seg].append(k)
        tail[k] = seg
    return segs


def _die_with_parent(parent_pid):
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent_pid:
        os._exit(1)


def _branch_main(spec_json, seg, parent_out, checkpoints, resume, conn, parent_pid,
                 snapshot_dir=None):
    # SIGTERM (a wall-time stop to the process group): checkpoint at the next check
    signal.signal(signal.SIGTERM, lambda *_: request_stop("the branch got SIGTERM"))
    _die_with_parent(parent_pid)
    from ..io.spec import load_spec
    from .compiling import kernels_compiled, warm_up
    from .stage_runner import compute_stage
    from .stages import Interrupted

    last = [0.0]

    def on_progress(index, steps, n, phase, message, force):
        if os.getppid() != parent_pid:
            os._exit(1)
        now = time.perf_counter()
        if message is None or force or now - last[0] >= PROGRESS_EVERY_S:
            last[0] = now
            conn.send(("progress", index, steps, n, phase, message, force))

    try:
        spec = load_spec(spec_json)
        if not kernels_compiled():
            conn.send(("progress", seg[0], 0, 0, "compiling kernels", "compiling kernels",
                       True))
            warm_up(spec)
        out = parent_out
        for k in seg:
            out = compute_stage(spec, k, out, on_progress=on_progress,
                                checkpoint_path=checkpoints.get(k), resume=resume.get(k),
                                snapshot_dir=snapshot_dir)
            conn.send(("stage", k, out))
        conn.send(("end",))
    except Interrupted as exc:
        conn.send(("interrupted", str(exc)))
    except BaseException as exc:
        conn.send(("error", f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"))
        raise SystemExit(1)


def _end(proc):
    if proc.is_alive():
        proc.terminate()
        proc.join(KILL_GRACE_S)
        if proc.is_alive():
            proc.kill()
    proc.join()


def _ready_part(run, tracker, pending, seg):
    """The part of pending chain `seg` to start now, taken out of `pending`: None while
    its input state is missing or another job computes its first stage; stages another
    job put in the store meanwhile are taken from it, and the chain is cut before the
    first stage another job computes (that part stays pending)."""
    i = pending.index(seg)
    while seg:
        p = run.parents[seg[0]]
        if p is not None and p not in run.outputs:
            return None
        status = run.lease_or_wait(seg[0], tracker, block=False)
        if status == "wait":
            return None
        if status == "compute":
            break
        seg = seg[1:]
        pending[i] = seg
    if not seg:
        pending.pop(i)
        return None
    held = {} if all(run.leased(k) for k in seg) else run.held_by_others()
    cut = next((j for j, k in enumerate(seg) if j and run.keys[k] in held), len(seg))
    pending[i:i + 1] = [seg[cut:]] if cut < len(seg) else []
    return seg[:cut]


def _stop_if_asked():
    """A stop asked for (stopping.py): the finished stages are in the checkpoint, each
    branch's position in its own; stop the run."""
    why = stop_reason()
    if why is not None:
        from .stages import Interrupted

        raise Interrupted(why)


def run_parallel(run, tracker, workers):
    """Compute every stage left with up to `workers` branch processes."""
    mp = multiprocessing.get_context("spawn")
    pending = segments(run)
    running = {}   # connection -> (process, segment)
    try:
        while pending or running:
            _stop_if_asked()
            run.waited = None
            for seg in list(pending):
                if len(running) >= workers:
                    break
                seg = _ready_part(run, tracker, pending, seg)
                if seg is None:
                    continue
                p = run.parents[seg[0]]
                parent_out = None if p is None else run.outputs[p]
                mine, theirs = mp.Pipe(duplex=False)
                ckpts = {k: run.branch_checkpoint(k) for k in seg
                         if run.branch_checkpoint(k) is not None}
                proc = mp.Process(target=_branch_main, daemon=True,
                                  name=f"wetdem-branch-{seg[0]}",
                                  args=(run.canon, seg, parent_out, ckpts,
                                        {k: run.resume[k] for k in seg if k in run.resume},
                                        theirs, os.getpid(),
                                        None if run.snapshot_dir is None
                                        else os.fspath(run.snapshot_dir)))
                proc.start()
                theirs.close()
                running[mine] = (proc, seg)
            if not running:   # every chain left waits for another job's stage
                if getattr(run.store, "gives_back", False) and run.waited:
                    run.give_back()
                time.sleep(0.5)
                continue
            for conn in wait(list(running), timeout=0.5):
                proc, seg = running[conn]
                try:
                    msg = conn.recv()
                except (EOFError, OSError):
                    proc.join()
                    del running[conn]
                    _stop_if_asked()     # a SIGTERM to the group ended it
                    raise RuntimeError(f"the branch process of {run.stages[seg[0]][2]!r} "
                                       f"died with exit code {proc.exitcode}") from None
                if msg[0] == "progress":
                    tracker.update_from_stage(*msg[1:])
                elif msg[0] == "stage":
                    run.finished(msg[1], msg[2])
                elif msg[0] == "end":
                    proc.join()
                    del running[conn]
                elif msg[0] == "interrupted":
                    proc.join()
                    del running[conn]
                    request_stop(msg[1])
                    _stop_if_asked()
                else:
                    proc.join()
                    del running[conn]
                    raise RuntimeError(f"branch {run.stages[seg[0]][2]!r} failed: {msg[1]}")
    finally:
        for proc, _ in running.values():
            _end(proc)
