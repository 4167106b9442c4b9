"""Help with a spec that does not validate: the field meant by an unknown one
("did you mean 'friction'?", difflib over the names allowed there) and a likely unit
mistake named as such (lengths in metres where the field is in mm, stresses in kPa where
it is in MPa), put first among the errors, so that the one cause is read before what it
broke further down (a geometry or work-budget limit). Only for specs already refused:
a valid spec is never refused for looking odd.
"""

import difflib
import typing

from pydantic import BaseModel

# below these a length "in mm" is most likely metres (a 0.004 mm disk, a 0.3 mm box)
METRES_RADIUS_MM = 0.05
METRES_WIDTH_MM = 1.0
LAB_WIDTH_MM = 1000.0           # radii read as metres only in a box under 1 m
# above these a stress "in MPa" is most likely kPa (the paper ramps to 1.2 MPa)
KPA_STRESS_MPA = 50.0
KPA_INCREMENT_MPA = 5.0


def _model_of(annotation):
    """The pydantic model inside an annotation (X, X | None, Annotated[X, ...])."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in typing.get_args(annotation):
        found = _model_of(arg)
        if found is not None:
            return found
    return None


def fields_at(root, loc):
    """The field names allowed at the table `loc` (a tuple of keys) under model root,
    or None when loc does not lead to a table of the model."""
    model = root
    for part in loc:
        field = model.model_fields.get(str(part))
        model = None if field is None else _model_of(field.annotation)
        if model is None:
            return None
    return list(model.model_fields)


def did_you_mean(root, loc):
    """' (did you mean 'x'?)' for an unknown field at loc, or ''."""
    allowed = fields_at(root, tuple(loc[:-1]))
    if not allowed:
        return ""
    close = difflib.get_close_matches(str(loc[-1]), allowed, n=2, cutoff=0.6)
    if not close:
        return ""
    return " (did you mean " + " or ".join(repr(c) for c in close) + "?)"


def _numbers(value):
    vals = value if isinstance(value, list) else [value]
    return [v for v in vals if isinstance(v, (int, float)) and not isinstance(v, bool)]


def _fmt(v):
    return f"{v:g}"


def unit_hints(data):
    """(dotted path, message) for each value of a spec mapping that looks like the wrong
    unit."""
    out = []
    if not isinstance(data, dict):
        return out
    spec = data.get("specimen") if isinstance(data.get("specimen"), dict) else {}
    radii = [v for v in _numbers(spec.get("radii_mm")) if v > 0]
    width = _numbers(spec.get("width_mm"))
    laboratory = not width or width[0] < LAB_WIDTH_MM   # not a huge box of fine grains
    if radii and max(radii) < METRES_RADIUS_MM and laboratory:
        r = max(radii)
        out.append(("specimen.radii_mm", f"{_fmt(r)} looks like metres; radii_mm is in mm "
                                         f"({_fmt(r)} m = {_fmt(r * 1000)} mm)"))
    if width and 0 < width[0] < METRES_WIDTH_MM:
        w = width[0]
        out.append(("specimen.width_mm", f"{_fmt(w)} looks like metres; width_mm is in mm "
                                         f"({_fmt(w)} m = {_fmt(w * 1000)} mm)"))
    protocol = data.get("protocol") if isinstance(data.get("protocol"), dict) else {}
    wet = _numbers(protocol.get("wet_at_mpa"))
    if wet and max(wet) >= KPA_STRESS_MPA:
        s = max(wet)
        out.append(("protocol.wet_at_mpa", f"{_fmt(s)} looks like kPa; wet_at_mpa is in MPa "
                                           f"({_fmt(s)} kPa = {_fmt(s / 1000)} MPa)"))
    inc = _numbers(protocol.get("ramp_increment_mpa"))
    if inc and inc[0] >= KPA_INCREMENT_MPA:
        s = inc[0]
        out.append(("protocol.ramp_increment_mpa",
                    f"{_fmt(s)} looks like kPa; ramp_increment_mpa is in MPa "
                    f"({_fmt(s)} kPa = {_fmt(s / 1000)} MPa)"))
    return out


def explain(data, errors):
    """errors with the likely unit mistakes of `data` first (none if no error)."""
    if not errors:
        return errors
    hints = [h for h in unit_hints(data) if h not in errors]
    return hints + list(errors)
