"""What a spec sets up for the stages: the dry and wetted contact materials, the platen's
servo and the breakage criterion, in SI units."""

import dataclasses

from ..physics import breakage as brk
from ..physics.material import Material, Servo

MPA = 1e6
MM = 1e-3


def dry_material(spec):
    m = spec.material
    return Material(kn=m.kn_n_per_m, kt=m.kt_n_per_m, friction=m.friction,
                    density=m.density_kg_m3, damping=m.damping_per_s,
                    wall_friction=m.wall_friction,
                    mass_floor_radius=spec.numerics.mass_floor_radius_mm * MM,
                    platen_friction=m.platen_friction, rolling_friction=m.rolling_friction)


def servo(spec, target):
    """The top platen's servo at `target` [Pa] with the spec's gain and speed cap."""
    num = spec.numerics
    return Servo(target, gain=num.servo_gain, speed_cap=num.servo_speed_cap)


def wet_material(spec):
    w = spec.protocol.wetting
    mat = dry_material(spec)
    if w.kind == "lubrication":
        return dataclasses.replace(mat, friction=w.friction)
    return mat


def criterion(spec, wet):
    """The breakage criterion in SI, with the wetted strength if `wet`; None if the
    grains are unbreakable."""
    b = spec.material.breakage
    if b is None:
        return None
    tr = b.ref_strength_mpa
    if wet and spec.protocol.wetting.kind == "breakage":
        tr = spec.protocol.wetting.ref_strength_mpa
    return brk.Criterion(a=b.a, b=b.b, ref_radius=b.ref_radius_mm * MM, strength=tr * MPA,
                         min_radius=b.min_radius_mm * MM)
