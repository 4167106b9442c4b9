"""Extending a stored sweep: new values of its grid axes (or new tuples of its zip
axes) make new state points; the extended body is expanded whole (so the budget and
WETDEM_MAX_SWEEP_JOBS apply to the extended total) and only the points no job of the
sweep has yet become new jobs.

Refused, as SweepError on the extension's own path (["body", "grid", PATH, i]): a path
that is not an axis of the sweep (a new axis would leave the existing jobs without a
value of it), a value the axis has already (numbers compare numerically: 0.2 == 0.20),
the same value twice, a zip extension that does not give every zip path with equally
many values, and an extension that adds nothing.
"""

import json
import numbers

from .expansion import SweepError, expand


def _same(a, b):
    if isinstance(a, bool) or isinstance(b, bool):
        return a is b
    if isinstance(a, numbers.Number) and isinstance(b, numbers.Number):
        return a == b
    return type(a) is type(b) and a == b


def _new_values(name, path, old, added, errors):
    if not isinstance(added, list) or not added:
        errors.append((["body", name, path], "must be a non-empty list of values"))
        return
    for i, v in enumerate(added):
        if any(_same(v, o) for o in old):
            errors.append((["body", name, path, i],
                           f"{path} = {v!r} is in the sweep already"))
        elif any(_same(v, w) for w in added[:i]):
            errors.append((["body", name, path, i], f"{path} = {v!r} is given twice"))


def extended_body(body, grid=None, zip_=None):
    """The stored sweep body (base, grid, zip, overrides) with the added values
    appended, or SweepError naming every bad field."""
    grid, zip_ = grid or {}, zip_ or {}
    old_grid, old_zip = body.get("grid") or {}, body.get("zip") or {}
    errors = []
    if not grid and not zip_:
        raise SweepError([(["body"], "nothing to add: give new values under grid "
                                     "(or zip) of a path the sweep varies")])
    axes = ", ".join(list(old_grid) + list(old_zip)) or "none"
    for path, added in grid.items():
        if path not in old_grid:
            errors.append((["body", "grid", path], (
                f"{path} is a zip axis of this sweep: give its new values under zip"
                if path in old_zip else
                f"{path} is not a grid axis of this sweep (its axes: {axes}); an extension "
                f"adds values to the sweep's axes, not new axes")))
            continue
        _new_values("grid", path, old_grid[path], added, errors)
    if zip_:
        for path in zip_:
            if path not in old_zip:
                errors.append((["body", "zip", path],
                               f"{path} is not a zip axis of this sweep (its axes: {axes})"))
        missing = [p for p in old_zip if p not in zip_]
        if missing:
            errors.append((["body", "zip"], f"give new values for every zip path of the "
                                            f"sweep (missing: {', '.join(missing)})"))
        lengths = {p: len(v) for p, v in zip_.items() if isinstance(v, list)}
        if len(set(lengths.values())) > 1:
            errors.append((["body", "zip"],
                           f"zip lists must have equal lengths, got {lengths}"))
        if not errors:
            old_tuples = list(zip(*(old_zip[p] for p in old_zip)))
            for i, t in enumerate(zip(*(zip_[p] for p in old_zip))):
                if any(all(_same(a, b) for a, b in zip(t, o)) for o in old_tuples):
                    errors.append((["body", "zip", next(iter(old_zip)), i],
                                   f"the zip tuple {t!r} is in the sweep already"))
    if errors:
        raise SweepError(errors)
    out = dict(body)
    out["grid"] = {p: list(v) + list(grid.get(p, [])) for p, v in old_grid.items()}
    out["zip"] = {p: list(v) + list(zip_.get(p, [])) for p, v in old_zip.items()}
    return out


def params_key(params):
    return json.dumps(params, sort_keys=True)


def new_jobs(body, old_params, grid=None, zip_=None, **limits):
    """(the extended body, the expanded jobs that are new: (params, Experiment, JSON,
    hash), the extended total). `old_params`: the params dicts of the sweep's jobs.
    `limits`: expand's max_jobs, max_particles, budget, max_spec_bytes."""
    ext = extended_body(body, grid, zip_)
    try:
        jobs = expand(ext["base"], ext["grid"], ext["zip"], ext["overrides"], **limits)
    except SweepError as exc:
        raise SweepError(_relocated(exc.errors, body)) from None
    have = {params_key(p) for p in old_params}
    return ext, [j for j in jobs if params_key(j[0]) not in have], len(jobs)


def _relocated(errors, body):
    """Errors on an axis value's index in the extended axis → on its index in the
    extension (the old values come first)."""
    out = []
    for loc, msg in errors:
        if len(loc) == 4 and loc[1] in ("grid", "zip") and isinstance(loc[3], int):
            n_old = len((body.get(loc[1]) or {}).get(loc[2], []))
            if loc[3] >= n_old:
                loc = [*loc[:3], loc[3] - n_old]
        elif loc == ["body"]:
            msg = f"with the extension {msg}"
        out.append((loc, msg))
    return out
