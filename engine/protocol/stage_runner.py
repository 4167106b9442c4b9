"""Running a plan stage by stage: each stage from its input state, from a stage cache, or
in parallel branches (engine/protocol/branches.py); the outputs merged in plan order.

A stage's output is {"scene": the state it leaves (not for wetting stages, which nothing
continues), "records": what it added to the run's records, "states": the named states it
recorded}. Merged in plan order these give exactly the records and states of one run
through the stages, so a run that takes some outputs from the cache, or computes its
branches in other processes, writes the same results.

Checkpoints: the run's checkpoint file holds the finished stages' outputs ("done") and,
while a stage runs in this process, that stage's own position (the Context tree, with
its cursor); a stage running in a branch process keeps its position in `<checkpoint>.s<k>`.
Each carries its spec (JSON and hash) and its job id (a worker's): one of another spec or
job is moved to `<checkpoint>.other-spec` and the run starts over. A cached blob refused
by stage_cache.decode (HDF5 gate, embedded key and identity) is a miss, reported.

Snapshots (`[output]`, engine/io/snapshots.py): a stage that records them is never taken
from the cache (stage_keys.cacheable); it continues its group's counters from its input
stage (the ramp levels and the reference levels are one group each), writes its files
into the run's snapshot directory (one sub-directory per group, so parallel branches
never share a file) and flushes them before its output is handed on, so that a
checkpoint counts no snapshot that is not on disk.
"""

import copy
import os
import shutil
import time
from pathlib import Path

from ..io import snapshots
from .stages import Context, plan, run_stage
from .stopping import StageWait, wait_target
from ..identity import ENGINE_IDENTITY
from ..io.spec import canonical_json, spec_hash
from .stage_cache import StageRefused, decode, encode
from .stage_keys import cacheable, parents, stage_keys
from ..io.state_io import (CheckpointError, OtherCheckpoint, checkpoint_mismatch,
                           save_atomic, scene_from_dict, scene_to_dict, set_aside)
from ..io.state_io import load as load_tree

LEASE_POLL_S = 1.0
EMPTY_RECORDS = ("compression", "reference_compression", "wetting", "warnings")


class StageContext(Context):
    """A Context that runs one stage and reports to a callback (index, steps, n, ...)."""

    def __init__(self, spec, index, on_progress, checkpoint_path, outer=None,
                 snapshot_dir=None):
        super().__init__(spec, None, checkpoint_path)
        self.cursor = {"stage": index, "sub": {}}
        self.snapshot_dir = None if snapshot_dir is None else Path(snapshot_dir)
        self.snapshot_buffer = []
        self.on_progress = on_progress
        self.outer = outer
        self._announced = False

    def report(self, message, force=False):
        if self.on_progress is None:
            return
        kind, _, label = self.stage
        if not self._announced:
            self._announced = True
            message = "generating specimen" if kind == "generate" else f"{label}: starting"
        scene, steps = self.scene, self.records["steps"]
        if scene is None and getattr(self, "generating", None) is not None:
            scene = self.generating
            steps = scene.steps
        n = scene.n if scene is not None else 0
        self.on_progress(self.cursor["stage"], int(steps), int(n), label, message, force)

    def to_tree(self):
        tree = super().to_tree()
        if self.outer is not None:
            tree.update(self.outer())
        return tree


def start_stage(ctx, parent_out):
    """Put a stage's input state (its parent's output) into a fresh stage context."""
    kind, sigma, _ = ctx.stage
    if parent_out is None:
        return
    if ctx.spec.output.records_stage(kind):   # the group's counters go on
        group = snapshots.group_name(kind, sigma)
        counters = parent_out["records"].get("snapshots", {}).get(group)
        if counters is not None:
            ctx.records["snapshots"] = {group: copy.deepcopy(counters)}
    if kind in ("compress", "reference"):
        ctx.scene = scene_from_dict(parent_out["scene"])
    elif kind == "wet":
        from .stages import _label

        ctx.snapshots[_label(sigma)] = parent_out["scene"]
    elif kind == "reference_start":
        ctx.snapshots["initial"] = parent_out["scene"]


def compute_stage(spec, index, parent_out, on_progress=None, checkpoint_path=None,
                  resume=None, outer=None, snapshot_dir=None):
    """Run stage `index` of plan(spec) from its parent's output (or from `resume`, a
    checkpointed position in it); return its output. Its snapshots (if it records any)
    are in snapshot_dir when it returns."""
    ctx = StageContext(spec, index, on_progress, checkpoint_path, outer, snapshot_dir)
    if resume is not None:
        ctx.restore(resume)
    else:
        start_stage(ctx, parent_out)
    run_stage(ctx)
    snapshots.flush(ctx)
    out = {"records": ctx.records, "states": ctx.states}
    if ctx.stage[0] != "wet":
        out["scene"] = scene_to_dict(ctx.scene)
    if ctx.on_progress is not None:
        ctx.on_progress(index, int(ctx.records["steps"]), int(ctx.scene.n), ctx.stage[2],
                        None, True)
    return out


def merge(outputs):
    """The run's records and states from its stage outputs in plan order."""
    records = {k: [] for k in EMPTY_RECORDS}
    records.update(quasi_static={}, steps=0)
    states = {}
    for out in outputs:
        r = out["records"]
        for k in EMPTY_RECORDS:
            records[k] += list(r.get(k, []))
        for key, q in r.get("quasi_static", {}).items():
            m = records["quasi_static"].setdefault(key, {})
            for f, v in q.items():
                m[f] = max(m[f], v) if f in m else v
        records["steps"] += int(r.get("steps", 0))
        for group, c in r.get("snapshots", {}).items():   # a group's last stage counts
            records.setdefault("snapshots", {})[group] = dict(c)
        states.update(out.get("states", {}))
    return records, states


class PlanRun:
    """One run of plan(spec): what is done, what comes from the cache, what is left."""

    def __init__(self, spec, checkpoint=None, stage_cache=None, on_corrupt=None,
                 job_id=None, on_event=None):
        self.spec = spec
        self.canon, self.digest, self.job_id = canonical_json(spec), spec_hash(spec), job_id
        self.stages = plan(spec)
        self.parents = parents(self.stages)
        self.children = {}
        for c, p in enumerate(self.parents):
            self.children.setdefault(p, []).append(c)
        self._mine = set()        # stage keys this run holds the lease of
        self.waited = None        # (key, holder) of the last stage it waited for
        self._refused = set()     # ... whose blob in the store it refused
        self.identity = ENGINE_IDENTITY
        self.keys = stage_keys(spec, self.identity)
        self.store = stage_cache
        self.checkpoint = None if checkpoint is None else os.fspath(checkpoint)
        self.outputs = {}
        self.reused = []
        self.computed = []
        self.resume = {}          # stage index -> checkpointed position inside it
        self.wall_before = 0.0
        self._t0 = time.perf_counter()
        self.on_corrupt, self.on_event = on_corrupt, on_event
        self.snapshot_dir = None
        try:
            self._load_checkpoint()
        except OtherCheckpoint as exc:   # another spec's or job's: set aside, start over
            self._set_aside(self.checkpoint, exc, ".other-spec")
        except CheckpointError as exc:   # unreadable: set aside, start from the beginning
            self._set_aside(self.checkpoint, exc)
        self._load_cache()

    # -- where we start
    def _set_aside(self, path, exc, suffix=".corrupt"):
        self.outputs, self.computed, self.reused, self.resume = {}, [], [], {}
        self.wall_before = 0.0
        moved = set_aside(path, suffix)
        if self.on_corrupt is not None:
            self.on_corrupt({"path": os.fspath(path), "moved_to": moved, "error": str(exc),
                             "reason": "other spec" if suffix != ".corrupt" else "corrupt"})

    def _load_checkpoint(self):
        if self.checkpoint is None or not os.path.exists(self.checkpoint):
            return
        tree = load_tree(self.checkpoint)
        if not isinstance(tree.get("spec"), str):
            raise CheckpointError(f"{self.checkpoint} has no spec: not a wetdem checkpoint")
        why = checkpoint_mismatch(tree, self.canon, self.digest, self.job_id)
        if why is not None:
            raise OtherCheckpoint(f"checkpoint {self.checkpoint}: {why}")
        if "done" not in tree:
            return  # a checkpoint of an older layout: start over
        try:
            self.wall_before = float(tree.get("run_wall_seconds", 0.0))
            self.outputs = {int(k): v for k, v in tree["done"].items()}
            self.computed = [int(k) for k in tree.get("computed", [])]
            self.reused = list(tree.get("reused", []))
            if "cursor" in tree and tree["cursor"]["stage"] not in self.outputs:
                self.resume[int(tree["cursor"]["stage"])] = tree
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise CheckpointError(f"{self.checkpoint} is incomplete: "
                                  f"{type(exc).__name__}: {exc}") from exc
        for k in range(len(self.stages)):
            part = self.branch_checkpoint(k)
            if part is not None and k not in self.outputs and os.path.exists(part):
                try:
                    tree = load_tree(part)
                    if tree.get("spec") != self.canon:   # (a branch's own file: no job)
                        raise OtherCheckpoint(part)
                    self.resume[k] = tree
                except CheckpointError:
                    set_aside(part)   # that branch starts its stage again

    def _load_cache(self):
        for k in range(len(self.stages)):
            if k not in self.outputs and self.take_cached(k):
                self.resume.pop(k, None)   # another job finished what we had begun

    def _cached(self, k):
        """Stage k's output from the store, or None: a missing entry, or a blob refused
        (by the HDF5 gate, its embedded key or identity, or its content), reported once
        and not fetched again."""
        try:
            data = None if self.keys[k] in self._refused else self.store.get(self.keys[k])
        except OSError:
            data = None
        if data is None:
            return None
        try:
            out = decode(data, self.keys[k], self.identity)
            if "records" not in out or (self.stages[k][0] != "wet" and "scene" not in out):
                raise StageRefused("not a stage output (no records or scene)")
        except StageRefused as exc:
            self._refused.add(self.keys[k])
            if self.on_event is not None:
                self.on_event("stage_refused", {"key": self.keys[k], "error": str(exc)[:2000],
                                                "stage": self.stages[k][2]})
            return None
        return out

    def prepare_snapshots(self, directory):
        """The run's snapshot directory: emptied unless the run resumes; then the files
        past the counters of the checkpointed stages and positions are removed (they are
        recorded again, identically)."""
        self.snapshot_dir = Path(directory)
        if not self.spec.output.records():
            return
        trees = [out["records"] for out in self.outputs.values()]
        trees += [tree.get("records", {}) for tree in self.resume.values()]
        if not trees:
            shutil.rmtree(self.snapshot_dir, ignore_errors=True)
            return
        taken = {}
        for records in trees:
            for group, c in records.get("snapshots", {}).items():
                taken[group] = max(taken.get(group, 0), int(c["taken"]))
        ctx = Context(self.spec, None, None)
        ctx.records["snapshots"] = {g: {"taken": n} for g, n in taken.items()}
        snapshots.prepare(ctx, self.snapshot_dir, resumed=True)

    def todo(self):
        return [k for k in range(len(self.stages)) if k not in self.outputs]

    # -- stages other jobs compute (a store with leases: StageLeases)
    def take_cached(self, k):
        """Stage k's output from the store, if it is there now (another job put it)."""
        if self.store is None or not cacheable(self.spec, self.stages[k]):
            return False
        out = self._cached(k)
        if out is None:
            return False
        self.outputs[k] = out
        self.reused.append(self.keys[k])
        return True

    def held_by_others(self):
        """key → holder for the stages left that another job is computing now; leases
        every other stage left for this run (a store without leases: {})."""
        lease = getattr(self.store, "lease", None)
        if lease is None:
            return {}
        keys = [self.keys[k] for k in self.todo() if cacheable(self.spec, self.stages[k])]
        try:
            held = dict(lease(keys)) if keys else {}
        except Exception:  # noqa: BLE001 - leases unreachable: compute rather than wait
            return {}
        self._mine.update(key for key in keys if key not in held)
        return held

    def leased(self, k):
        """True if this run holds the lease of stage k."""
        return self.keys[k] in self._mine

    def lease_or_wait(self, k, tracker, block=True):
        """Before computing stage k: "compute" (this run holds its lease, or the store
        has no leases), "done" (another job's output for it arrived in the store), or,
        unless block, "wait" (another job is computing it)."""
        if getattr(self.store, "lease", None) is None or not cacheable(
                self.spec, self.stages[k]) or self.keys[k] in self._mine:
            return "compute"   # (a stage this run leased: nobody else computes it)
        announced = False
        while True:
            held = self.held_by_others()
            if self.take_cached(k):
                tracker.skip(k)
                return "done"
            if self.keys[k] not in held:
                return "compute"
            label = self.stages[k][2]
            tracker.emit(f"waiting for {label}",
                         f"{label} is being computed by {held[self.keys[k]]}",
                         force=not announced)
            self.waited = wait_target(self.keys, self.parents, k, held)
            if getattr(self.store, "gives_back", False) and block:
                self.give_back()
            if not block:
                return "wait"
            announced = True
            time.sleep(LEASE_POLL_S)

    def give_back(self):
        """Stop to wait, queued, for the stage last waited for (StageWait), the stages
        this run has so far in its checkpoint."""
        if self.outputs:
            self.save_checkpoint()
        raise StageWait(*self.waited)

    def branch_checkpoint(self, k):
        return None if self.checkpoint is None else f"{self.checkpoint}.s{k}"

    # -- bookkeeping as stages finish
    def finished(self, k, out):
        self.outputs[k] = out
        self.computed.append(k)
        if self.store is not None and cacheable(self.spec, self.stages[k]):
            try:
                self.store.put(self.keys[k], encode(out, self.keys[k], self.identity))
            except OSError:
                pass   # a cache is best effort: a full disk must not fail the run
        self._drop_unneeded_scenes((k, self.parents[k]))
        self.save_checkpoint()
        part = self.branch_checkpoint(k)
        if part is not None and os.path.exists(part):
            os.remove(part)
        self.resume.pop(k, None)

    def _drop_unneeded_scenes(self, candidates):
        """Forget the scenes that no stage left to compute starts from."""
        for p in candidates:
            out = self.outputs.get(p)
            if out is not None and "scene" in out and all(
                    c in self.outputs for c in self.children.get(p, ())):
                del out["scene"]

    def elapsed(self):
        return self.wall_before + time.perf_counter() - self._t0

    def checkpoint_tree(self):
        tree = {"spec": self.canon, "spec_hash": self.digest,
                "run_wall_seconds": self.elapsed(),
                "done": {str(k): v for k, v in self.outputs.items()},
                "computed": list(self.computed), "reused": list(self.reused)}
        if self.job_id is not None:
            tree["job"] = self.job_id
        return tree

    def save_checkpoint(self):
        if self.checkpoint is not None:
            save_atomic(self.checkpoint, self.checkpoint_tree())

    def cleanup(self):
        if self.checkpoint is None:
            return
        for path in [self.checkpoint] + [self.branch_checkpoint(k)
                                         for k in range(len(self.stages))]:
            if os.path.exists(path):
                os.remove(path)

    # -- the result
    def merged(self):
        return merge(self.outputs[k] for k in range(len(self.stages)))

    def steps_computed(self):
        return sum(int(self.outputs[k]["records"].get("steps", 0)) for k in self.computed)


def run_serial(run, tracker):
    """Compute every stage left, in plan order, in this process."""
    for k in run.todo():
        if k in run.outputs or run.lease_or_wait(k, tracker) == "done":
            continue
        parent = run.parents[k]
        out = compute_stage(run.spec, k, None if parent is None else run.outputs[parent],
                            on_progress=tracker.update_from_stage,
                            checkpoint_path=run.checkpoint, resume=run.resume.get(k),
                            outer=run.checkpoint_tree, snapshot_dir=run.snapshot_dir)
        run.finished(k, out)
