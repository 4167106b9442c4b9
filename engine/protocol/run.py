"""engine.run: one experiment from spec to results file, resumable from a checkpoint,
reusing the stage states of a stage cache, its branches optionally in parallel."""

import types

from . import budget as work_budget
from ..io import results, snapshots
from ..physics.threads import count as thread_count, using_threads
from .progress import Tracker
from ..io.spec import Experiment, load_spec, spec_hash
from .compiling import kernels_compiled, warm_up
from .stage_runner import PlanRun, run_serial


def run(experiment, out_path, progress=None, checkpoint=None, on_event=None,
        budget=None, stage_cache=None, branch_workers=1, job_id=None, threads=None):
    """Run `experiment` (an Experiment, a dict, JSON/TOML text or a spec file path) and
    write its HDF5 results to out_path atomically; return the summary (a JSON-ready
    dict).

    progress(fraction, phase, message) is called at stage boundaries and about twice a
    second with the fraction of the estimated work done (engine/protocol/progress.py);
    raising protocol.Interrupted from it stops the run. checkpoint: a file path; the run
    saves its state there at stage boundaries and every numerics.checkpoint_every_s wall
    seconds, resumes from it if it exists, and deletes it once the results are written.
    A checkpoint that cannot be read (empty, truncated, garbage) is moved to
    `<checkpoint>.corrupt` and the run starts from the beginning; progress is told (phase
    "checkpoint") and so is on_event("checkpoint_corrupt", {"path", "moved_to", "error"})
    if given. The checkpoint carries the spec's hash and `job_id` (a worker's job; None
    for a local run): a readable one of another spec or job is moved to
    `<checkpoint>.other-spec` the same way (on_event("checkpoint_other_spec", ...)).
    A cached stage blob that is refused (stage_cache.decode) is recomputed and reported:
    on_event("stage_refused", {"key", "stage", "error"}).
    budget: an engine.protocol.budget.Budget; None = Budget.from_env() (the service's
    WETDEM_* limits). A spec past it raises SpecError naming the field and the limit, before
    any work.
    stage_cache: a StageStore (engine/protocol/stage_cache.py); the run takes every stage
    state it holds for this plan and stores every stage it computes. branch_workers > 1 runs
    the independent branches (wetting stresses, reference curve) in that many processes.
    threads: numba threads for the stages run in this process (None: the spec's
    numerics.threads); branch processes take one each.
    Resumed, cached and parallel runs give bitwise the same results (all but `timing`),
    `[output]` snapshots included (engine/io/snapshots.py; kept beside the checkpoint while
    the run goes on).
    """
    spec = experiment if isinstance(experiment, Experiment) else load_spec(experiment)
    work_budget.enforce(spec, budget)
    digest = spec_hash(spec)

    def on_corrupt(detail):
        other = detail.pop("reason") == "other spec"
        if on_event is not None:
            on_event("checkpoint_other_spec" if other else "checkpoint_corrupt", detail)
        if progress is not None:
            what = "checkpoint of another spec or job" if other else "unreadable checkpoint"
            progress(0.0, "checkpoint", f"{what} moved to {detail['moved_to']}; starting "
                                        f"from the beginning ({detail['error']})")

    plan_run = PlanRun(spec, checkpoint=checkpoint, stage_cache=stage_cache,
                       on_corrupt=on_corrupt, job_id=job_id, on_event=on_event)
    plan_run.prepare_snapshots(snapshots.directory(out_path, checkpoint))
    todo = plan_run.todo()
    tracker = Tracker(spec, plan_run.stages, todo, progress)
    if todo and branch_workers > 1 and len(todo) > 1:
        from .branches import run_parallel

        run_parallel(plan_run, tracker, int(branch_workers))
    elif todo:
        threads = thread_count(spec.numerics.threads if threads is None else threads)
        if not kernels_compiled(threads):
            tracker.emit("compiling kernels", "compiling kernels", force=True)
            warm_up(spec, threads)
        with using_threads(threads):
            run_serial(plan_run, tracker)
    records, states = plan_run.merged()
    recorded = types.SimpleNamespace(records=records, snapshot_dir=plan_run.snapshot_dir)
    analyses = results.drop_unbroken_fractals(
        {label: results.analyze_state(st) for label, st in states.items()})
    timing = {"wall_seconds": plan_run.elapsed(), "steps": int(records["steps"]),
              "steps_computed": int(plan_run.steps_computed()),
              "reused_stages": list(plan_run.reused)}
    summary = results.build_summary(digest, records, analyses, timing,
                                    spec.protocol.reference_curve)
    results.write(out_path, plan_run.canon, summary,
                  results.provenance(spec, digest, timing), records, states, analyses,
                  extend=snapshots.copy_into(recorded))
    snapshots.cleanup(recorded)
    plan_run.cleanup()
    tracker.done(f"results in {out_path}")
    return summary
