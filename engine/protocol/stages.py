"""The oedometer protocol (docs/spec.md "What a run does").

    specimen → compression ramp (equilibrium at each level; breakage checked if the
    grains are breakable) → at each wetting stress, from the dry state at that stress:
    lubrication (μ switch, relax) or breakage (breaking–rearranging loop) → optionally
    the reference compression with the wetted parameters from the start.

Protocols decide, they never integrate: everything here calls `advance` in chunks of
`check_interval_steps` and reads the state between them. Every decision is keyed to step
counts and state, never to wall time, so a run resumed from its checkpoint is bitwise
equal to one that never stopped. The whole position in the protocol is the `cursor`: the
stage index and the stage's own small state (equilibrium checks held, steps taken,
breakage round), saved with the scene in the checkpoint.
"""

import math
import time

import numpy as np

from ..physics import breakage as brk
from ..io import snapshots
from ..analysis import coordination, void_ratio, wall_stresses
from ..physics.dynamics import (advance, contacts, critical_dt, energy, wall_contacts,
                                wall_forces)
from ..physics.equilibrium import (NonFiniteState, check_finite, inertial_number,
                                   unbalanced_force_ratio)
from .parameters import MM, MPA, criterion, dry_material, servo, wet_material
from .progress import RELAXING
from ..physics.specimen import dense_packing, load_csv, spatial_sort
from ..io.state_io import scene_from_dict, scene_to_dict
from .stopping import stop_reason

# The specimen is prepared with fixed settings, so that the ramp increment and the
# equilibrium tolerance can be varied on the same specimen (docs/model.md §8): compacted
# to 0.025 MPa (half the first level if that is lower), settled with the protocol's
# tolerance but never tighter than 1e-3.
PREPARATION_STRESS = 25_000.0  # Pa
PREPARATION_TOLERANCE = 1e-3
GENERATION_STRESS_FRACTION = 0.5
MAX_BREAKAGE_ROUNDS = 100_000


class Interrupted(Exception):
    """Raised by a progress callback to stop a run; its checkpoint stays resumable."""

# ---------------------------------------------------------------- plan and parameters


def ramp_levels(spec):
    """Stress levels [Pa] of the compression ramp: fixed increments up to the largest
    wetting stress, with every wetting stress included."""
    p = spec.protocol
    inc = p.ramp_increment_mpa
    top = max(p.wet_at_mpa)
    n = int(math.floor(top / inc + 1e-9))
    levels = {round(k * inc, 12) for k in range(1, n + 1)} | {round(s, 12) for s in p.wet_at_mpa}
    return [s * MPA for s in sorted(levels)]


def plan(spec):
    """The ordered stages: (kind, stress [Pa] or None, label)."""
    stages = [("generate", None, "specimen")]
    stages += [("compress", s, f"compress {s / MPA:.3g} MPa") for s in ramp_levels(spec)]
    stages += [("wet", s * MPA, f"wet {s:.3g} MPa") for s in spec.protocol.wet_at_mpa]
    if spec.protocol.reference_curve:
        stages += [("reference_start", None, "reference specimen")]
        stages += [("reference", s, f"reference {s / MPA:.3g} MPa") for s in ramp_levels(spec)]
    return stages


def make_specimen(spec, material, on_steps=None):
    s = spec.specimen
    first = ramp_levels(spec)[0]
    if s.particles_csv is not None:
        scene = load_csv(s.particles_csv)
        spatial_sort(scene)
        return scene
    return dense_packing([r * MM for r in s.radii_mm], s.fractions, s.count,
                         s.width_mm * MM, material, seed=s.seed,
                         sigma_v=min(PREPARATION_STRESS, GENERATION_STRESS_FRACTION * first),
                         tolerance=max(spec.protocol.equilibrium.tolerance,
                                       PREPARATION_TOLERANCE),
                         max_steps=spec.protocol.equilibrium.max_steps,
                         compaction_friction=s.compaction_friction,
                         on_steps=on_steps)


# ---------------------------------------------------------------- observations


def observe(scene, material):
    """Macroscopic state: σv, σh [MPa], K0, e, coordination, particle count."""
    sv, sh, k0 = wall_stresses(wall_forces(scene, material), scene.width, scene.height)
    c = contacts(scene, material)
    w = wall_contacts(scene, material)
    return {"sigma_v_mpa": sv / MPA, "sigma_h_mpa": sh / MPA, "k0": k0,
            "e": void_ratio(scene.r, scene.width, scene.height),
            "coordination": coordination(c["i"], c["j"], scene.n, w["p"]),
            "n_particles": int(scene.n)}


class Context:
    """The mutable state of one run (plain data; the stage functions act on it)."""

    def __init__(self, spec, progress, checkpoint_path):
        """progress(ctx, message, force) hears from the stage functions."""
        self.spec = spec
        self.progress = progress
        self.checkpoint_path = checkpoint_path
        self.stages = plan(spec)
        self.cursor = {"stage": 0, "sub": {}}
        self.scene = None
        self.snapshots = {}       # label -> scene dict (dry states at wetting stresses)
        self.states = {}          # label -> scene dict (for /states in the results)
        self.snapshot_dir = None  # where engine/io/snapshots.py keeps [output] snapshots
        self.records = {"compression": [], "reference_compression": [], "wetting": [],
                        "quasi_static": {}, "warnings": [], "steps": 0}
        self.wall_seconds = 0.0   # accumulated over earlier sessions of a resumed run
        self._t0 = time.perf_counter()
        self._last_checkpoint = time.perf_counter()

    # -- stage bookkeeping
    @property
    def stage(self):
        return self.stages[self.cursor["stage"]]

    def material(self):
        kind = self.stage[0]
        wet = kind in ("wet", "reference", "reference_start")
        return wet_material(self.spec) if wet else dry_material(self.spec)

    def criterion(self):
        kind = self.stage[0]
        return criterion(self.spec, wet=kind in ("wet", "reference", "reference_start"))

    def dt(self, material):
        return self.spec.numerics.dt_safety * critical_dt(self.scene, material)

    def report(self, message, force=False):
        """Tell the run's progress tracker (engine/protocol/progress.py) where this stage
        is."""
        if self.progress is not None:
            self.progress(self, message, force)

    def report_generation(self, scene):
        """Progress from inside the specimen's generation (scene: the packing so far)."""
        self.generating = scene
        self.report(f"generating specimen: {scene.steps} steps")

    def elapsed(self):
        return self.wall_seconds + time.perf_counter() - self._t0

    # -- checkpoints
    def maybe_checkpoint(self, force=False):
        """Save a checkpoint if due, forced, or a stop is asked (stopping.py)."""
        stop = stop_reason()
        now = time.perf_counter()
        if self.checkpoint_path is not None and (
                force or stop is not None or
                now - self._last_checkpoint >= self.spec.numerics.checkpoint_every_s):
            from ..io.state_io import save_atomic

            snapshots.flush(self)  # what the checkpoint counts is on disk first
            save_atomic(self.checkpoint_path, self.to_tree())
            self._last_checkpoint = time.perf_counter()
        if stop is not None:
            raise Interrupted(stop)

    def to_tree(self):
        from ..io.spec import canonical_json

        return {"spec": canonical_json(self.spec), "cursor": self.cursor,
                "records": self.records, "wall_seconds": self.elapsed(),
                "scene": scene_to_dict(self.scene) if self.scene is not None else {},
                "snapshots": self.snapshots, "states": self.states}

    def restore(self, tree):
        self.cursor = tree["cursor"]
        self.records = tree["records"]
        self.wall_seconds = tree["wall_seconds"]
        self.scene = scene_from_dict(tree["scene"]) if tree.get("scene") else None
        self.snapshots = dict(tree.get("snapshots", {}))
        self.states = dict(tree.get("states", {}))
        self._t0 = time.perf_counter()


# ---------------------------------------------------------------- equilibrium


def _quasi_static(ctx, material, target):
    """Kinetic-to-elastic energy ratio and inertial number at a check (docs/model.md §7):
    I from the disks' own motion at the servo target, so a collapse that leaves the
    platen off contact is counted."""
    s = ctx.scene
    e = energy(s, material)
    ke = e["kinetic"] + e["rotational"]
    ratio = ke / e["elastic"] if e["elastic"] > 0 else 0.0
    inertial = inertial_number(s, material.density, target)
    kind, sigma, _ = ctx.stage
    key = {"compress": "compression", "reference": "reference_compression"}.get(
        kind, f"wetting_{_label(sigma)}" if kind == "wet" else kind)
    qs = ctx.records["quasi_static"].setdefault(
        key, {"max_kinetic_to_elastic": 0.0, "max_inertial_number": 0.0})
    qs["max_kinetic_to_elastic"] = max(qs["max_kinetic_to_elastic"], ratio)
    qs["max_inertial_number"] = max(qs["max_inertial_number"], inertial)


def settle(ctx, sub, material, target, curve=None):
    """Advance until stable at the servo target (docs/model.md §7), resumably: the checks
    held and steps taken live in sub["settle"]. Returns True if it converged."""
    eq = ctx.spec.protocol.equilibrium
    platen = servo(ctx.spec, target)
    st = sub.setdefault("settle", {"held": 0, "taken": 0})
    while st["taken"] < eq.max_steps:
        k = min(eq.check_interval_steps, eq.max_steps - st["taken"])
        dt = ctx.dt(material)
        advance(ctx.scene, material, k, dt=dt, servo=platen)
        check_finite(ctx.scene)
        st["taken"] += k
        ctx.records["steps"] += k
        ratio, _ = unbalanced_force_ratio(ctx.scene, material, eq.trim_fraction)
        sv = wall_forces(ctx.scene, material)[3] / ctx.scene.width
        if not math.isfinite(sv):
            raise NonFiniteState(f"the platen stress is {sv!r} Pa at step "
                                 f"{int(ctx.scene.steps)}")
        ok = ratio < eq.tolerance and abs(sv - target) <= eq.stress_tolerance * target
        st["held"] = st["held"] + 1 if ok else 0
        _quasi_static(ctx, material, target)
        if curve is not None:
            row = observe(ctx.scene, material)
            row.update(step=int(ctx.scene.steps), round=int(sub.get("round", 0)),
                       unbalanced=float(ratio))
            curve.append(row)
        done = st["held"] >= eq.consecutive_checks or st["taken"] >= eq.max_steps
        snapshots.at_check(ctx, material, sub.get("round", 0), last=done)
        if st["held"] >= eq.consecutive_checks:
            break
        ctx.report(f"σv {sv / MPA:.3f} MPa, unbalanced {ratio:.2e}, "
                   f"{ctx.scene.n} particles")
        ctx.maybe_checkpoint()
    converged = st["held"] >= eq.consecutive_checks
    if not converged:
        ctx.records["warnings"].append(
            f"{ctx.stage[2]}: no equilibrium within {eq.max_steps} steps")
    del sub["settle"]
    return converged


def settle_and_break(ctx, sub, material, crit, target, curve=None):
    """The breaking–rearranging loop (docs/model.md §3): at each stable state break every
    disk that meets the criterion at once, re-equilibrate, until a stable state has no
    breakable disk. Without a criterion it only settles. Returns (converged, events)."""
    sub.setdefault("phase", "settle")
    sub.setdefault("round", 0)
    sub.setdefault("events", 0)
    converged = True
    while True:
        if sub["phase"] == "settle":
            sub["converged"] = settle(ctx, sub, material, target, curve)
            sub["phase"] = "check"
        converged = sub.get("converged", True)
        if crit is None or sub["round"] >= MAX_BREAKAGE_ROUNDS:
            return converged, sub["events"]
        mask, e1x, e1y = brk.breakable(ctx.scene, material, crit)
        n_break = int(mask.sum())
        if n_break == 0:
            return converged, sub["events"]
        ctx.scene = brk.break_disks(ctx.scene, mask, e1x, e1y)
        sub["round"] += 1
        sub["events"] += n_break
        sub["phase"] = "settle"
        ctx.report(f"breakage round {sub['round']}: {n_break} disks broke, "
                   f"{ctx.scene.n} particles", force=True)
        ctx.maybe_checkpoint(force=True)


# ---------------------------------------------------------------- stages


def state_record(scene, material):
    """A named state for the results: the disks, the box and the active contacts."""
    c = contacts(scene, material)
    w = wall_contacts(scene, material)
    return {"x": scene.x.copy(), "y": scene.y.copy(), "r": scene.r.copy(),
            "vx": scene.vx.copy(), "vy": scene.vy.copy(), "omega": scene.omega.copy(),
            "box": np.array(scene.box), "contacts": c, "wall_contacts": w,
            "meta": {"t": scene.t, "steps": int(scene.steps), "friction": material.friction}}


def stage_generate(ctx, sub):
    material = dry_material(ctx.spec)
    ctx.scene = make_specimen(ctx.spec, material, on_steps=ctx.report_generation)
    ctx.records["steps"] += int(ctx.scene.steps)
    ctx.snapshots["initial"] = scene_to_dict(ctx.scene)
    ctx.states["initial"] = state_record(ctx.scene, material)


def stage_compress(ctx, sub, sigma, record_key):
    material = ctx.material()
    converged, events = settle_and_break(ctx, sub, material, ctx.criterion(), sigma)
    row = observe(ctx.scene, material)
    row.update(target_mpa=sigma / MPA, steps=int(ctx.scene.steps),
               breakage_events=int(events), converged=bool(converged))
    ctx.records[record_key].append(row)
    wet_at = [round(s, 12) for s in ctx.spec.protocol.wet_at_mpa]
    if record_key == "compression" and round(sigma / MPA, 12) in wet_at:
        ctx.snapshots[_label(sigma)] = scene_to_dict(ctx.scene)


def _label(sigma):
    return f"{sigma / MPA:.3f}MPa"


def stage_wet(ctx, sub, sigma):
    """Wetting at constant σv from the dry state at that stress."""
    label = _label(sigma)
    if not sub.get("started"):
        ctx.scene = scene_from_dict(ctx.snapshots[label])
        dry = dry_material(ctx.spec)
        ctx.states[f"{label}_before"] = state_record(ctx.scene, dry)
        sub["started"] = True
        sub["curve"] = []
        sub["before"] = observe(ctx.scene, dry)
    material = ctx.material()
    relax = ctx.spec.protocol.equilibrium.relax_steps
    if "relax" not in sub:
        # A lubrication switch needs no explicit step: advance() refreshes the forces
        # from the stored history with the new μ first, which caps every stored shear
        # force: Ft ← sgn(Ft)·min(|Ft|, μ_new·Fn) (docs/model.md §8).
        converged, events = settle_and_break(ctx, sub, material, ctx.criterion(), sigma,
                                             curve=sub["curve"])
        ctx.states[f"{label}_after"] = state_record(ctx.scene, material)
        after = observe(ctx.scene, material)
        steps = int(ctx.scene.steps - ctx.snapshots[label]["meta"]["steps"])
        if relax:
            sub["relax"] = {"taken": 0, "after": after, "steps": steps}
    if relax:  # the relaxation check: the same servo, no breakage check, then observe
        converged, events = sub.get("converged", True), sub["events"]
        after, steps = sub["relax"]["after"], sub["relax"]["steps"]
        relax_steps(ctx, sub["relax"], material, sigma, relax)
    record = {
        "sigma_v_mpa": sigma / MPA, "kind": ctx.spec.protocol.wetting.kind,
        "before": sub["before"], "after": after,
        "n_breakage_events": int(events), "breakage_rounds": int(sub.get("round", 0)),
        "converged": bool(converged), "curve": sub["curve"], "steps": steps,
    }
    if relax:
        record["relaxed"] = dict(observe(ctx.scene, material), steps=int(relax))
    ctx.records["wetting"].append(record)


def relax_steps(ctx, st, material, target, total):
    """Advance `total` steps past equilibrium at the servo target, resumably (st["taken"])."""
    platen = servo(ctx.spec, target)
    chunk = ctx.spec.protocol.equilibrium.check_interval_steps
    while st["taken"] < total:
        k = min(chunk, total - st["taken"])
        advance(ctx.scene, material, k, dt=ctx.dt(material), servo=platen)
        check_finite(ctx.scene)
        st["taken"] += k
        ctx.records["steps"] += k
        ctx.report(f"{RELAXING}{st['taken']} of {total} steps past equilibrium")
        ctx.maybe_checkpoint()


def stage_reference_start(ctx, sub):
    ctx.scene = scene_from_dict(ctx.snapshots["initial"])


def run_stage(ctx):
    """Run (or resume) the stage at the cursor; the caller moves the cursor on
    (engine/protocol/stage_runner.py runs the plan: in order, from a stage cache, or in
    parallel
    branches)."""
    kind, sigma, label = ctx.stage
    sub = ctx.cursor["sub"]
    ctx.report(label, force=True)
    try:
        if kind == "generate":
            stage_generate(ctx, sub)
        elif kind == "compress":
            stage_compress(ctx, sub, sigma, "compression")
        elif kind == "wet":
            stage_wet(ctx, sub, sigma)
        elif kind == "reference_start":
            stage_reference_start(ctx, sub)
        elif kind == "reference":
            stage_compress(ctx, sub, sigma, "reference_compression")
    except NonFiniteState as exc:  # fail at once, naming the stage
        raise NonFiniteState(f"stage '{label}': {exc}") from None
