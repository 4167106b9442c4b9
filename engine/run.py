"""engine.run: one experiment from spec to results file, resumable from a checkpoint."""

import os

from . import budget as work_budget
from . import results, snapshots
from .protocol import Context, run_stages
from .spec import Experiment, canonical_json, load_spec, spec_hash
from .state_io import CheckpointError, set_aside
from .state_io import load as load_checkpoint


def run(experiment, out_path, progress=None, checkpoint=None, on_event=None,
        budget=None):
    """Run `experiment` (an Experiment, a dict, JSON/TOML text or a spec file path) and
    write its HDF5 results to out_path atomically; return the summary (a JSON-ready
    dict).

    progress(fraction, phase, message) is called at stage boundaries and about twice a
    second; raising protocol.Interrupted from it stops the run. checkpoint: a file path;
    the run saves its whole state there at stage boundaries and every
    numerics.checkpoint_every_s wall seconds, resumes from it if it exists, and deletes
    it once the results are written. A resumed run gives bitwise the same numbers. A
    checkpoint that cannot be read (empty, truncated, garbage) is moved to
    `<checkpoint>.corrupt` and the run starts from the beginning; progress is told (phase
    "checkpoint") and so is on_event("checkpoint_corrupt", {"path", "moved_to", "error"})
    if given. A readable checkpoint of another spec is an error (ValueError).
    budget: an engine.budget.Budget; None = Budget.from_env() (the service's WETDEM_*
    limits). A spec past it raises SpecError naming the field and the limit, before any
    work.
    """
    spec = experiment if isinstance(experiment, Experiment) else load_spec(experiment)
    work_budget.enforce(spec, budget)
    canon = canonical_json(spec)
    digest = spec_hash(spec)
    ctx = Context(spec, progress, checkpoint)
    if checkpoint is not None and os.path.exists(checkpoint):
        ctx = _resume(ctx, canon, checkpoint, on_event)
    resumed = checkpoint is not None and os.path.exists(checkpoint)  # unreadable: set aside
    snapshots.prepare(ctx, snapshots.directory(out_path, checkpoint), resumed)
    run_stages(ctx)
    analyses = {label: results.analyze_state(st) for label, st in ctx.states.items()}
    timing = {"wall_seconds": ctx.elapsed(), "steps": int(ctx.records["steps"])}
    summary = results.build_summary(digest, ctx.records, analyses, timing,
                                    spec.protocol.reference_curve)
    results.write(out_path, canon, summary, results.provenance(spec, digest, timing),
                  ctx.records, ctx.states, analyses, extend=snapshots.copy_into(ctx))
    snapshots.cleanup(ctx)
    if checkpoint is not None and os.path.exists(checkpoint):
        os.remove(checkpoint)
    if progress is not None:
        progress(1.0, "done", f"results in {out_path}")
    return summary


def _resume(ctx, canon, checkpoint, on_event):
    """ctx restored from the checkpoint, or a fresh one if the file is unreadable."""
    try:
        tree = load_checkpoint(checkpoint)
        if not isinstance(tree.get("spec"), str):
            raise CheckpointError(f"{checkpoint} has no spec: not a wetdem checkpoint")
        if tree["spec"] != canon:
            raise ValueError(f"checkpoint {checkpoint} belongs to another spec")
        try:
            ctx.restore(tree)
        except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
            raise CheckpointError(f"{checkpoint} is incomplete: "
                                  f"{type(exc).__name__}: {exc}") from exc
        return ctx
    except CheckpointError as exc:
        moved = set_aside(checkpoint)
        detail = {"path": os.fspath(checkpoint), "moved_to": moved, "error": str(exc)}
        if on_event is not None:
            on_event("checkpoint_corrupt", detail)
        if ctx.progress is not None:
            ctx.progress(0.0, "checkpoint", f"unreadable checkpoint moved to {moved}; "
                                            f"starting from the beginning ({exc})")
        return Context(ctx.spec, ctx.progress, checkpoint)
