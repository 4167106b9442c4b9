"""The spec's `[output]` section: what a run records beyond its results (snapshots).

Output fields never change the physics: recording a snapshot only reads the state at an
equilibrium check. They are part of a spec's identity only when they make a run record
something (`records()`), so a spec with snapshots off keeps the canonical JSON and hash
it had before this section existed. For a cache of stage states keyed by spec fields,
`stage_key(output, kind)` is the output part of the key of one stage: empty for every
stage that records no snapshots.
"""

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

__all__ = ["Output", "SNAPSHOT_STAGES", "stage_key"]

# the stages that can record snapshots, in the order the protocol runs them
SNAPSHOT_STAGES = ("compress", "wet", "reference")


class Output(BaseModel):
    """snapshot_every_checks: keep the particle state at every n-th equilibrium check of
    the stages named in snapshot_stages (0 = off, the default); each recording stage
    also keeps its first and last state."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, validate_default=True,
                              frozen=True)

    snapshot_every_checks: Annotated[int, Field(ge=0, le=1_000_000, strict=True)] = 0
    snapshot_stages: list[Literal["compress", "wet", "reference"]] = ["wet"]

    @field_validator("snapshot_stages")
    @classmethod
    def _distinct(cls, v):
        if len(set(v)) != len(v):
            raise ValueError("snapshot_stages must not repeat a stage")
        return sorted(v, key=SNAPSHOT_STAGES.index)

    def records(self):
        """True if a run with this output records anything (then it is hashed)."""
        return self.snapshot_every_checks > 0 and bool(self.snapshot_stages)

    def records_stage(self, kind):
        return self.records() and kind in self.snapshot_stages


def stage_key(output, kind):
    """The output fields that change what stage `kind` (a protocol stage kind: generate,
    compress, wet, reference_start, reference) produces: {} unless it records
    snapshots."""
    if output is None or not output.records_stage(kind):
        return {}
    return {"snapshot_every_checks": output.snapshot_every_checks}
