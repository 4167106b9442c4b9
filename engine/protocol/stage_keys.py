"""Content addresses of protocol stages: a chain of keys over the stage graph.

The plan (protocol.plan) is a tree: the specimen, then the dry ramp level by level;
each wetting stage branches off the ramp level at its stress; the reference curve
branches off the specimen and climbs its own ramp. A stage's key hashes the engine
identity, the spec fields that stage depends on (`stage_fields`) and its input state's
key (its parent's), so two jobs share exactly the longest common prefix of their plans:
jobs that differ only in `protocol.wetting.*` share the specimen and the dry ramp (the
reference curve runs with the wetted parameters, so it is not shared).

Output-only options (the `[output]` section) are part of a stage's key only when that
stage records something extra (`output_spec.stage_key`); such a stage is not cacheable
(its snapshots go beside the stage state, so it is always computed and records them
again), see `cacheable`. The chain runs over the state keys (without the output part):
recording only reads the state, so the stages after a recording one keep their keys.
"""

import hashlib
import json

from ..io.spec import prune_defaults
from .stages import (GENERATION_STRESS_FRACTION, PREPARATION_STRESS,
                     PREPARATION_TOLERANCE, plan, ramp_levels)

KEY_VERSION = 1   # bump when the meaning of a stage state changes without a code change


def parents(stages):
    """Index of each stage's input stage (None for the specimen), for a plan()."""
    out, last = [], {}
    for k, (kind, sigma, _) in enumerate(stages):
        if kind == "generate":
            out.append(None)
        elif kind == "compress":
            out.append(last.get("compress", last.get("generate")))
        elif kind == "wet":
            out.append(next(i for i, (kd, s, _) in enumerate(stages)
                            if kd == "compress" and round(s, 3) == round(sigma, 3)))
        elif kind == "reference_start":
            out.append(last["generate"])
        elif kind == "reference":
            out.append(last.get("reference", last.get("reference_start")))
        last[kind] = k
    return out


def _dump(model, prefix=None):
    """The model's JSON dump; with `prefix` (its place in the spec) the optional fields
    at their defaults left out, as in the canonical JSON, so older keys hold."""
    data = model.model_dump(mode="json")
    if prefix is not None:
        prune_defaults(data, prefix)
    return data


def _output_part(spec, kind):
    output = getattr(spec, "output", None)
    if output is None:
        return {}
    try:
        from ..io.output_spec import stage_key
    except ImportError:  # pragma: no cover - the [output] section is not in this build
        return {"output": _dump(output)}
    part = stage_key(output, kind)
    return {"output": part} if part else {}


def stage_fields(spec, stage):
    """The spec fields (dotted path → JSON value) that stage `stage` = (kind, σ [Pa],
    label) of plan(spec) depends on, beyond its input state. Anything not named here
    (other stages' stresses, `numerics.checkpoint_every_s` and `numerics.threads`,
    output options of stages that record nothing) does not change what the stage
    computes."""
    kind, sigma, label = stage
    m, eq, num = spec.material, spec.protocol.equilibrium, spec.numerics
    if kind == "generate":
        dry = {k: v for k, v in _dump(m, ("material",)).items() if k != "breakage"}
        fields = {"specimen": _dump(spec.specimen), "material": dry,
                  "numerics.mass_floor_radius_mm": num.mass_floor_radius_mm,
                  "protocol.equilibrium.max_steps": eq.max_steps,
                  # what protocol.make_specimen passes to the preparation
                  "generation_sigma_v_pa": min(PREPARATION_STRESS, GENERATION_STRESS_FRACTION
                                               * ramp_levels(spec)[0]),
                  "generation_tolerance": max(eq.tolerance, PREPARATION_TOLERANCE)}
    elif kind == "reference_start":
        fields = {}
    else:
        equilibrium = _dump(eq, ("protocol", "equilibrium"))
        if kind != "wet":
            equilibrium.pop("relax_steps", None)  # only the wetting stages relax
        fields = {"sigma_v_pa": sigma, "label": label, "material": _dump(m, ("material",)),
                  "protocol.equilibrium": equilibrium,
                  "numerics.dt_safety": num.dt_safety,
                  "numerics.mass_floor_radius_mm": num.mass_floor_radius_mm}
        servo = _dump(num, ("numerics",))
        fields.update({f"numerics.{k}": servo[k] for k in ("servo_gain", "servo_speed_cap")
                       if k in servo})
        if kind in ("wet", "reference"):
            fields["protocol.wetting"] = _dump(spec.protocol.wetting)
    return fields


def cacheable(spec, stage):
    """A stage whose output options make it record extra data is always computed."""
    return not _output_part(spec, stage[0])


def stage_keys(spec, identity=None):
    """The key (64 hex digits) of every stage of plan(spec), in plan order."""
    if identity is None:
        from ..identity import ENGINE_IDENTITY as identity
    stages = plan(spec)
    state_keys, keys = [], []
    for stage, parent in zip(stages, parents(stages)):
        doc = {"v": KEY_VERSION, "engine": identity, "kind": stage[0],
               "fields": stage_fields(spec, stage),
               "input": None if parent is None else state_keys[parent]}
        state_keys.append(_digest(doc))
        output = _output_part(spec, stage[0])
        keys.append(_digest(dict(doc, **output)) if output else state_keys[-1])
    return keys


def _digest(doc):
    blob = json.dumps(doc, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(blob.encode()).hexdigest()


__all__ = ["cacheable", "parents", "stage_fields", "stage_keys"]
