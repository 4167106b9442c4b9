"""The work budget of one experiment: limits that bound what a spec may ask the engine
to do, checked at submit (the service) and again in engine.run.

Each limit is a WETDEM_* setting (README "Settings"); `Budget.from_env()` reads the same
variables as service.settings, so a worker's engine.run applies the service's limits.
`check` is pure: a spec and a budget in, (dotted field path, message) pairs out.
"""

import dataclasses
import math
import os

from ..io import spec_hints
from ..io.spec import SpecError

__all__ = ["Budget", "check", "enforce", "ramp_levels_requested"]

_ENV = {"max_particles": "WETDEM_MAX_PARTICLES",
        "max_ramp_levels": "WETDEM_MAX_RAMP_LEVELS",
        "max_wetting_stresses": "WETDEM_MAX_WETTING_STRESSES",
        "max_particle_steps": "WETDEM_MAX_PARTICLE_STEPS"}


@dataclasses.dataclass(frozen=True)
class Budget:
    max_particles: int = 200_000          # initial particles (count, or CSV rows)
    max_ramp_levels: int = 2_000          # largest wetting stress / ramp increment
    max_wetting_stresses: int = 200       # entries of protocol.wet_at_mpa
    max_particle_steps: float = 2e12      # initial particles × equilibrium.max_steps

    @classmethod
    def from_env(cls, environ=None):
        """The budget from WETDEM_* variables (the defaults where unset)."""
        environ = os.environ if environ is None else environ
        values = {}
        for field in dataclasses.fields(cls):
            raw = environ.get(_ENV[field.name])
            if raw is None or not raw.strip():
                continue
            try:
                v = float(raw)
            except ValueError:
                v = float("nan")
            if not (math.isfinite(v) and v >= 1):
                raise ValueError(f"{_ENV[field.name]} must be a number >= 1, got {raw!r}")
            values[field.name] = int(v) if field.type in (int, "int") else v
        return cls(**values)


def ramp_levels_requested(experiment):
    """Ramp levels the protocol asks for: largest wetting stress / increment (a float,
    never built, so 1e12 costs nothing)."""
    p = experiment.protocol
    return max(p.wet_at_mpa) / p.ramp_increment_mpa


def check(experiment, budget=Budget()):
    """(field path, message) for every limit of `budget` the experiment exceeds."""
    out = []
    n = experiment.specimen.n_particles
    field = "specimen.count" if experiment.specimen.count is not None \
        else "specimen.particles_csv"
    if n > budget.max_particles:
        out.append((field, f"{n} particles, more than the limit of {budget.max_particles} "
                           f"({_ENV['max_particles']})"))
    p = experiment.protocol
    levels = ramp_levels_requested(experiment)
    if levels > budget.max_ramp_levels:
        out.append(("protocol.ramp_increment_mpa",
                    f"{max(p.wet_at_mpa):.6g} MPa in steps of {p.ramp_increment_mpa:.6g} MPa "
                    f"is {levels:.4g} ramp levels, more than the limit of "
                    f"{budget.max_ramp_levels} ({_ENV['max_ramp_levels']})"))
    if len(p.wet_at_mpa) > budget.max_wetting_stresses:
        out.append(("protocol.wet_at_mpa",
                    f"{len(p.wet_at_mpa)} wetting stresses, more than the limit of "
                    f"{budget.max_wetting_stresses} ({_ENV['max_wetting_stresses']})"))
    steps = p.equilibrium.max_steps
    if n * steps > budget.max_particle_steps:
        out.append(("protocol.equilibrium.max_steps",
                    f"{n} particles × {steps} steps per stage = {n * steps:.3g} particle "
                    f"steps, more than the limit of {budget.max_particle_steps:.3g} "
                    f"({_ENV['max_particle_steps']})"))
    return out


def enforce(experiment, budget=None):
    """Raise SpecError naming every exceeded limit; budget None = Budget.from_env()."""
    problems = check(experiment, Budget.from_env() if budget is None else budget)
    if problems:
        raise SpecError(spec_hints.explain(experiment.model_dump(), problems))
