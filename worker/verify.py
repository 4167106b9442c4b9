"""Verification on a worker: recompute a stage state another worker stored, compare
bitwise, report the verdict (service/routes/verify.py).

The supervisor asks for verification work only when a slot is free and no job is
waiting for it (`Verifier.claim`, from its claim loop); the service hands out only
stages this worker did not store (another name and client address, the same engine
identity). Each task runs in a child process, like a job (`verify_child`): it fetches
the stored blob and the nearest cached state of the stage's ancestors (every blob
through engine.protocol.stage_cache.decode: the HDF5 gate, its key and identity), computes
the stages from there with engine.protocol.stage_runner.compute_stage, and compares the two
states (stage_cache.differences: every array's bytes and every JSON value). The supervisor
renews the task's lease meanwhile and sends the verdict — match, mismatch (with the
first difference), gone (the entry is not stored any more) or error — retrying while the
service does not answer. A stopping worker ends its verification children and gives
their tasks back as errors (they are handed out again).
"""

import logging
import os
import shutil
import tempfile
import time
import traceback
from dataclasses import dataclass, field

from service.client import verify as vclient
from service.client.worker import WorkerClient

from .child import _die_with_parent

log = logging.getLogger("wetdem.worker")
EMPTY_POLL_S = 5.0   # after a claim that found no verification work, ask again this late


def recompute(client, task, workdir):
    """(verdict, detail) for one task, fetching through `client`."""
    from engine.protocol.stages import plan
    from engine.io.spec import load_spec
    from engine.protocol.stage_cache import StageRefused, decode, differences, encode
    from engine.protocol.stage_keys import parents, stage_keys
    from engine.protocol.stage_runner import compute_stage

    vid, token, key, identity = task["id"], task["lease_token"], task["key"], task["engine"]
    spec = load_spec(task["spec_json"])
    keys = stage_keys(spec, identity=identity)
    par = parents(plan(spec))
    blob = vclient.get_stage(client, vid, token, key)
    if blob is None:
        return "gone", f"stage {key} is not stored any more"
    try:
        stored = decode(blob, key, identity)
    except StageRefused as exc:
        return "mismatch", f"the stored blob is refused: {exc}"
    path, base, p = [keys.index(key)], None, par[keys.index(key)]
    while p is not None:            # the nearest ancestor the cache holds
        data = vclient.get_stage(client, vid, token, keys[p])
        if data is not None:
            try:
                base = decode(data, keys[p], identity)
                break
            except StageRefused:
                pass
        path.append(p)
        p = par[p]
    out = base
    for k in reversed(path):
        out = compute_stage(spec, k, out, snapshot_dir=os.path.join(workdir, f"s{k}"))
    mine = decode(encode(out, key, identity), key, identity)
    diff = differences(stored, mine)
    computed = ", ".join(str(k) for k in reversed(path))
    if diff is None:
        return "match", f"recomputed stage(s) {computed}: bitwise equal"
    return "mismatch", f"recomputed stage(s) {computed}; first difference at {diff}"


def verify_child(url, token, worker, engine, task, pipe, parent_pid, nice, workdir):
    """One task in its own process: sends (verdict, detail) through `pipe`."""
    _die_with_parent(parent_pid)
    if nice > 0:
        os.nice(nice)
    client = WorkerClient(url, token, worker, engine)
    try:
        verdict = recompute(client, task, workdir)
    except BaseException as exc:  # report everything: the task is handed out again
        verdict = ("error", f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"[-4000:])
    pipe.send(verdict)
    client.close()


@dataclass
class Running:
    task: dict
    process: object
    pipe: object
    workdir: str
    last_beat: float = field(default_factory=time.monotonic)
    verdict: tuple | None = None


class Verifier:
    """The verification tasks of one supervisor (`sup`): it lends its client, its call
    wrapper with retries (`sup._call`, whose answers `down` and `lost` mean no answer
    and a lost lease), its settings and its process context."""

    def __init__(self, sup, down, lost):
        self.sup, self.down, self.lost = sup, down, lost
        self.tasks: dict[int, Running] = {}
        self.next_claim = 0.0

    def used(self):
        return len(self.tasks)

    def claim(self, free):
        """Take up to `free` tasks; returns how many. After a claim that found none it
        waits EMPTY_POLL_S before asking again (idle workers poll jobs often)."""
        claimed = 0
        sup = self.sup
        while claimed < free and not sup.stopping and time.monotonic() >= self.next_claim:
            answer = sup._call("verification claim", lambda: vclient.claim(sup.client))
            if not isinstance(answer, dict) or not answer.get("task"):
                if isinstance(answer, dict):
                    self.next_claim = time.monotonic() + EMPTY_POLL_S
                break
            self._start(answer["task"])
            claimed += 1
        return claimed

    def _start(self, task):
        sup = self.sup
        workdir = tempfile.mkdtemp(prefix=f"verify-{task['id']}-", dir=self._dir())
        pipe, child_end = sup.ctx.Pipe(duplex=False)
        proc = sup.ctx.Process(
            target=verify_child, name=f"wetdem-verify-{task['id']}",
            args=(sup.settings.url, sup.client_token, sup.name, sup.engine, task, child_end,
                  os.getpid(), sup.settings.worker_nice, workdir))
        try:
            proc.start()
        except OSError as exc:
            log.warning("verification %s: cannot start its process: %s", task["id"], exc)
            shutil.rmtree(workdir, ignore_errors=True)
            return
        finally:
            child_end.close()
        self.tasks[task["id"]] = Running(task, proc, pipe, workdir)
        log.info("verification %s: recomputing stage %s", task["id"], task["key"])

    def _dir(self):
        d = self.sup.settings.data_dir / "verify"
        d.mkdir(parents=True, exist_ok=True)
        return d

    def tend(self):
        for vid, run in list(self.tasks.items()):
            if run.verdict is None:
                try:
                    if run.pipe.poll():
                        run.verdict = tuple(run.pipe.recv())
                except (EOFError, OSError):
                    pass
            if run.verdict is None and run.process.is_alive():
                if time.monotonic() - run.last_beat >= self.sup.heartbeat_seconds:
                    self._beat(vid, run)
                continue
            run.process.join()
            if run.verdict is None:
                run.verdict = ("error", f"the verification process died with exit code "
                                        f"{run.process.exitcode}")
            self._send(vid, run)

    def _beat(self, vid, run):
        t0 = time.monotonic()
        ok = self.sup._call(f"verification {vid}: heartbeat",
                            lambda: vclient.heartbeat(self.sup.client, vid,
                                                      run.task["lease_token"]))
        if ok is self.down:
            return
        run.last_beat = t0
        if ok is self.lost:
            log.info("verification %s: lease lost; ending its process", vid)
            self._end(run)
            self._drop(vid, run)

    def _send(self, vid, run):
        verdict, detail = run.verdict
        said = self.sup._call(f"verification {vid}: result", lambda: vclient.result(
            self.sup.client, vid, run.task["lease_token"], verdict, detail))
        if said is self.down:
            return
        if said is self.lost:
            log.info("verification %s: %s refused (the task is not ours any more)", vid,
                     verdict)
        else:
            log.info("verification %s: stage %s %s%s", vid, run.task["key"], verdict,
                     f" ({(detail or '').splitlines()[0][:300]})" if detail else "")
        self._drop(vid, run)

    def _end(self, run):
        if run.process.is_alive():
            run.process.terminate()
            run.process.join(2.0)
            if run.process.is_alive():
                run.process.kill()
                run.process.join()

    def _drop(self, vid, run):
        shutil.rmtree(run.workdir, ignore_errors=True)
        self.tasks.pop(vid, None)

    def stop(self):
        """End the children; give their tasks back (one attempt, no retries)."""
        for vid, run in list(self.tasks.items()):
            self._end(run)
            verdict, detail = run.verdict or ("error", "the worker stopped")
            try:
                vclient.result(self.sup.client, vid, run.task["lease_token"], verdict,
                               detail)
            except Exception:  # noqa: BLE001 - its lease expires anyway
                pass
            self._drop(vid, run)
