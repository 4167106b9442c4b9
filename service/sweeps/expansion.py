"""Sweep expansion: a base spec plus axes, validated whole before anything is stored.

jobs = every combination override × grid point × zip tuple; each spec = base
deep-merged with the override, then the grid point's values, then the zip tuple's, set
at their dotted paths. An error is reported once, on the sweep's own path that set the
field: ["body", "grid", "specimen.seed"] (every value of the axis) or with the index of
the values it is about (["body", "grid", "material.friction", 1]), ["body", "overrides",
k, ...] or ["body", "base", ...] — never once per expanded job.
"""

import copy
import dataclasses
import hashlib
import itertools
import json

from engine.protocol import budget as work_budget
from engine.physics import particles_csv
from engine.io.spec import SpecError, canonical_json, load_spec

from ..contract.spec_bytes import MIN_TEXT_BYTES, stored_bytes


class SweepError(ValueError):
    """(loc, message) pairs; loc is a list of path parts, as FastAPI reports them."""

    def __init__(self, errors):
        self.errors = errors
        super().__init__("; ".join(f"{'.'.join(map(str, loc))}: {m}" for loc, m in errors))


def deep_merge(base, override):
    out = copy.deepcopy(base)
    for k, v in override.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def set_path(tree, path, value):
    node = tree
    keys = path.split(".")
    for k in keys[:-1]:
        nxt = node.get(k)
        if nxt is None:
            nxt = node[k] = {}
        elif not isinstance(nxt, dict):
            raise SweepError([(["body", path], f"{k} is not a table, cannot set {path}")])
        node = nxt
    node[keys[-1]] = copy.deepcopy(value)


def _check_axes(grid, zip_):
    errors = []
    for name, axes in (("grid", grid), ("zip", zip_)):
        for path, values in axes.items():
            if not isinstance(values, list) or not values:
                errors.append((["body", name, path], "must be a non-empty list of values"))
    both = sorted(set(grid) & set(zip_))
    for path in both:
        errors.append((["body", "zip", path], "this path is in grid too; give it once"))
    if zip_:
        lengths = {p: len(v) for p, v in zip_.items() if isinstance(v, list)}
        if len(set(lengths.values())) > 1:
            errors.append((["body", "zip"],
                           f"zip lists must have equal lengths, got {lengths}"))
    if errors:
        raise SweepError(errors)


def expand(base, grid=None, zip_=None, overrides=None, max_jobs=10_000, max_particles=None,
           budget=None, max_spec_bytes=None):
    """Every job of a sweep as (params, Experiment, canonical JSON, hash), or SweepError
    naming every bad field (with the job index) before anything is stored.

    Every job is checked against the work budget: `budget` (an
    engine.protocol.budget.Budget, e.g. service.sweeps.budget_check.budget_of(settings));
    None = Budget.from_env(), the WETDEM_* limits the settings read. max_particles, if
    given, overrides its max_particles. max_spec_bytes (WETDEM_MAX_SWEEP_SPEC_BYTES) bounds
    what the sweep's distinct specs would store (a shared particles_csv counted once). Each
    distinct particles_csv is parsed once, whatever the number of jobs sharing it."""
    with particles_csv.parse_once():
        return _expand(base, grid, zip_, overrides, max_jobs, max_particles, budget,
                       max_spec_bytes)


def _expand(base, grid, zip_, overrides, max_jobs, max_particles, budget, max_spec_bytes):
    if budget is None:
        budget = work_budget.Budget.from_env()
    if max_particles is not None:
        budget = dataclasses.replace(budget, max_particles=max_particles)
    grid = grid or {}
    zip_ = zip_ or {}
    overrides = overrides if overrides is not None else []
    if not isinstance(base, dict):
        raise SweepError([(["body", "base"], "must be a spec (a table)")])
    _check_axes(grid, zip_)
    n_over = max(len(overrides), 1)
    n_grid = 1
    for v in grid.values():
        n_grid *= len(v)
    n_zip = len(next(iter(zip_.values()))) if zip_ else 1
    total = n_over * n_grid * n_zip
    if total > max_jobs:
        raise SweepError([(["body"], f"the sweep expands to {total} jobs, more than the "
                                     f"limit of {max_jobs}")])
    grid_paths = list(grid)
    zip_paths = list(zip_)
    out, errors = [], []
    k = 0
    labels = set()
    spec_bytes, hashes, texts, digests = 0, set(), {}, {}
    for oi, over in enumerate(overrides or [{}]):
        if not isinstance(over, dict):
            raise SweepError([(["body", "overrides", oi], "must be a partial spec (a table)")])
        over, label = split_label(over, oi)
        if label is not None:
            if label in labels:
                raise SweepError([(["body", "overrides", oi, "label"],
                                   f"label {label!r} is given to another override too")])
            labels.add(label)
        merged = deep_merge(base, over)
        for point in itertools.product(*(grid[p] for p in grid_paths)):
            for zi in range(n_zip):
                spec = copy.deepcopy(merged)
                params = {}
                if overrides:
                    params["override"] = oi if label is None else label
                for p, v in zip(grid_paths, point):
                    set_path(spec, p, v)
                    params[p] = _param(p, v, digests)
                for p in zip_paths:
                    set_path(spec, p, zip_[p][zi])
                    params[p] = _param(p, zip_[p][zi], digests)
                try:
                    exp = load_spec(spec)
                    work_budget.enforce(exp, budget)
                except SpecError as exc:
                    where = {p: point[i] for i, p in enumerate(grid_paths)}
                    where.update({p: zip_[p][zi] for p in zip_paths})
                    for path, msg in exc.errors:
                        _note(errors, _sweep_loc(path, where, over, oi), msg)
                else:
                    js = canonical_json(exp)
                    h = hashlib.sha256(js.encode()).hexdigest()   # engine.io.spec.spec_hash
                    out.append((params, exp, js, h))
                    if h not in hashes:
                        hashes.add(h)
                        spec_bytes += stored_bytes(js, exp.specimen.particles_csv, texts)
                    if max_spec_bytes is not None and spec_bytes > max_spec_bytes:
                        raise SweepError([(["body"], _too_many_bytes(
                            spec_bytes, k + 1, total, max_spec_bytes))])
                k += 1
                if len(errors) > 50:
                    raise SweepError(_located(errors, grid, zip_))
    if errors:
        raise SweepError(_located(errors, grid, zip_))
    return out


def _sweep_loc(path, where, over, oi):
    """(the sweep's loc of a job's error at dotted `path`, the axis value or None): the
    axis that set the field (or a table above it), else the override, else the base."""
    for axis_path, value in where.items():
        if path == axis_path or path.startswith(axis_path + ".") or \
                axis_path.startswith(path + "."):
            return ("axis", axis_path), value
    parts = path.split(".") if path else []
    node = over
    for p in parts:
        if not isinstance(node, dict) or p not in node:
            break
        node = node[p]
    else:
        if parts:
            return ("body", "overrides", oi, *parts), None
    return ("body", "base", *parts), None


def _note(errors, loc_value, msg):
    """Collect an error once per (loc, message), with the axis values it came with."""
    loc, value = loc_value
    for e in errors:
        if e[0] == loc and e[1] == msg:
            if value is not None and not any(v == value for v in e[2]):
                e[2].append(value)
            return
    errors.append((loc, msg, [] if value is None else [value]))


def _located(errors, grid, zip_):
    """The collected errors as (loc, message) pairs: an axis error on the axis itself
    when every value of it fails so, else on each value's index."""
    out = []
    for loc, msg, values in errors:
        if loc[0] != "axis":
            out.append((list(loc), msg))
            continue
        path = loc[1]
        name, axis = ("grid", grid) if path in grid else ("zip", zip_)
        hit = [i for i, v in enumerate(axis[path]) if any(v == x for x in values)]
        if len(hit) == len(axis[path]):
            out.append((["body", name, path], msg))
        else:
            out += [(["body", name, path, i], f"{msg} (for {path} = {axis[path][i]!r})")
                    for i in hit]
    return out


def _param(path, value, digests):
    """A varied value as the job's params keep it: a particles_csv text (as long as a
    stored one, spec_bytes.MIN_TEXT_BYTES) by its SHA-256, "sha256:<hex>", not once more
    per job."""
    if not (path.endswith("particles_csv") and isinstance(value, str)
            and len(value) >= MIN_TEXT_BYTES):
        return value
    if value not in digests:
        digests[value] = "sha256:" + hashlib.sha256(value.encode()).hexdigest()
    return digests[value]


def _too_many_bytes(spec_bytes, k, total, limit):
    upto = "its" if k == total else f"the first {k} of its"
    return (f"the sweep's specs would store {spec_bytes} bytes ({upto} {total} jobs, a "
            f"shared particles_csv counted once), more than WETDEM_MAX_SWEEP_SPEC_BYTES = "
            f"{limit}")


def split_label(over, oi):
    """(the override without its optional `label`, the label or None): the label names
    the override in the `override` column; it is not part of the spec."""
    if "label" not in over:
        return over, None
    label = over["label"]
    if not isinstance(label, str) or not label.strip() or len(label) > 200:
        raise SweepError([(["body", "overrides", oi, "label"],
                           "must be a non-empty string of at most 200 characters")])
    return {k: v for k, v in over.items() if k != "label"}, label


def varied_paths(grid=None, zip_=None, overrides=None):
    paths = list(grid or {}) + list(zip_ or {})
    if overrides:
        paths = ["override"] + paths
    return paths


def body_json(base, grid, zip_, overrides):
    return json.dumps({"base": base, "grid": grid or {}, "zip": zip_ or {},
                       "overrides": overrides or []}, sort_keys=True)
