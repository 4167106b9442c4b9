"""Parameters built once: the contact material and the servo platen (SI units)."""

import math
from dataclasses import KW_ONLY, dataclass


def _check(name, value, low=None, positive=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if positive and value <= 0.0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    if low is not None and value < low:
        raise ValueError(f"{name} must be >= {low}, got {value!r}")


@dataclass(frozen=True)
class Material:
    """Linear contact material of unit-thickness (L = 1 m) disks.

    kn, kt        normal and tangential contact stiffness [N/m]
    friction      inter-particle friction coefficient μ [-]
    density       disk density ρ [kg/m³] (mass scaling: the paper uses 2.7e6)
    damping       global damping α = β = γ of eq. (1) [1/s]
    wall_friction disk–wall friction coefficient [-] (walls use kn, kt too)
    gravity       gravitational acceleration along −y [m/s²] (docs/model.md §1: off)
    mass_floor_radius  disks smaller than this get the mass and inertia of a disk of
                  this radius [m] (docs/model.md §2); 0 disables the floor

    Keyword-only:
    platen_friction   friction of the bottom and top walls [-]; None = wall_friction
                  (then wall_friction applies to all four walls)
    rolling_friction  rolling resistance μr [-]: a rolling moment from a spring of
                  stiffness kt·R*² on the relative rotation, capped at μr·R*·Fn (R* the
                  contact's effective radius, the disk's own at a wall); 0 = none
    """

    kn: float
    kt: float
    friction: float
    density: float
    damping: float
    wall_friction: float = 0.0
    gravity: float = 0.0
    mass_floor_radius: float = 0.0
    _: KW_ONLY
    platen_friction: float | None = None
    rolling_friction: float = 0.0

    @property
    def platen(self):
        """The friction coefficient of the bottom and top walls."""
        return self.wall_friction if self.platen_friction is None else self.platen_friction

    def __post_init__(self):
        _check("kn", self.kn, positive=True)
        _check("kt", self.kt, positive=True)
        _check("friction", self.friction, low=0.0)
        _check("density", self.density, positive=True)
        _check("damping", self.damping, low=0.0)
        _check("wall_friction", self.wall_friction, low=0.0)
        _check("gravity", self.gravity)
        _check("mass_floor_radius", self.mass_floor_radius, low=0.0)
        if self.platen_friction is not None:
            _check("platen_friction", self.platen_friction, low=0.0)
        _check("rolling_friction", self.rolling_friction, low=0.0)


@dataclass(frozen=True)
class Servo:
    """Stress-controlled top platen: holds σv = F_top / (width · 1 m) at sigma_v [Pa].

    gain       fraction of the force error corrected per step through the stiffness of
               the platen's contacts (docs/model.md §7, PFC's relaxation factor; < 1)
    max_speed  cap on the platen speed [m/s]; None = speed_cap · smallest radius per step
    speed_cap  (keyword-only) that cap in smallest radii per step [-]
    """

    sigma_v: float
    gain: float = 0.5
    max_speed: float | None = None
    _: KW_ONLY
    speed_cap: float = 1e-3

    def __post_init__(self):
        _check("sigma_v", self.sigma_v, low=0.0)
        _check("gain", self.gain, positive=True)
        if self.gain >= 1.0:
            raise ValueError(f"gain must be < 1 for a stable servo, got {self.gain!r}")
        if self.max_speed is not None:
            _check("max_speed", self.max_speed, positive=True)
        _check("speed_cap", self.speed_cap, positive=True)
