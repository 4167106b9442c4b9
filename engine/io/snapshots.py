"""Snapshots: particle states at equilibrium checks, for exports and movies (`[output]`).

A stage that records (output.snapshot_stages: compress, wet, reference) keeps the state at
its checks 1, 1 + n, 1 + 2n, … (n = snapshot_every_checks, counted over the whole group)
and at the last check of every settling (each stable state, e.g. before each breakage
round). Groups: `compress`, `reference`, `wet_<σ>MPa` (`wet_1.200MPa`); a snapshot is
`/snapshots/<group>/<k>` of the results file, k = 0, 1, … in time order, holding three
tables (HDF5 compound datasets, one row per disk or contact; h5py reads a column as
`g["particles"]["x"]`): `particles` (x, y, r, vx, vy, omega [SI]), `contacts` (i, j,
fn, ft [N]) and `wall_contacts` (p, wall, fn, ft) — normals follow from the centres —
and attributes box, t, steps, check, round, stable, sigma_v_mpa, e, n_particles. Three
tables rather than a dataset per column, uncompressed (gzip saved 16 % of the size of the
breakage example's snapshots at four times the writing time), keep a snapshot's cost low.

While the run goes on, snapshots are buffered and written out (`flush`) before every
checkpoint and when the buffer is full: one HDF5 file per flush and group, `<k0>-<k1>.h5`,
written atomically, in a directory beside the checkpoint (`<checkpoint>.snapshots/`, or
`<out>.snapshots.tmp/` without one). The checkpoint holds only the counters
(records["snapshots"]). On resume the files past those counters (written after the last
checkpoint) are dropped and recorded again, identically, so a resumed run's snapshots
equal an uninterrupted run's bitwise.
Recording only reads the state: the physics is the same with snapshots on or off.
"""

import os
import shutil
from pathlib import Path

import h5py
import numpy as np

from ..analysis import void_ratio
from ..physics.dynamics import contacts, wall_contacts, wall_forces
MPA = 1e6
ARRAYS = ("x", "y", "r", "vx", "vy", "omega")
PARTICLES = np.dtype([(k, "<f8") for k in ARRAYS])
CONTACTS = np.dtype([("i", "<i4"), ("j", "<i4"), ("fn", "<f8"), ("ft", "<f8")])
WALL_CONTACTS = np.dtype([("p", "<i4"), ("wall", "i1"), ("fn", "<f8"), ("ft", "<f8")])
TABLES = {"particles": PARTICLES, "contacts": CONTACTS, "wall_contacts": WALL_CONTACTS}
FLUSH_BYTES = 64 * 2**20  # buffered snapshots written out beyond this


def group_name(kind, sigma):
    """`compress`, `reference` or `wet_<σ>MPa` (σ [Pa])."""
    return f"wet_{sigma / MPA:.3f}MPa" if kind == "wet" else kind


def resolve(stage, sigma_mpa=None):
    """The group of a stage given as the CLI and the API name it: ("wet", 1.2) →
    wet_1.200MPa; ("compress" | "reference", None) → itself. ValueError otherwise."""
    if stage == "wet":
        if sigma_mpa is None:
            raise ValueError("stage 'wet' needs sigma (the wetting stress in MPa)")
        return group_name("wet", float(sigma_mpa) * MPA)
    if stage in ("compress", "reference"):
        if sigma_mpa is not None:
            raise ValueError(f"stage {stage!r} takes no sigma (one group for the ramp)")
        return stage
    raise ValueError(f"stage must be compress, wet or reference, not {stage!r}")


def directory(out_path, checkpoint_path):
    if checkpoint_path is not None:
        return Path(os.fspath(checkpoint_path) + ".snapshots")
    return Path(os.fspath(out_path) + ".snapshots.tmp")


def prepare(ctx, directory_path, resumed):
    """Point ctx at its snapshot directory: emptied for a fresh run; for a resumed one,
    the files the checkpoint's counters do not cover are removed."""
    ctx.snapshot_dir = Path(directory_path)
    ctx.snapshot_buffer = []
    if not ctx.spec.output.records():
        return
    if not resumed:
        shutil.rmtree(ctx.snapshot_dir, ignore_errors=True)
        return
    taken = {g: c["taken"] for g, c in ctx.records.get("snapshots", {}).items()}
    kept = dict.fromkeys(taken, 0)
    if ctx.snapshot_dir.is_dir():
        for sub in ctx.snapshot_dir.iterdir():
            for f in sub.iterdir():
                k0, k1 = _span(f)
                if k1 is None or k1 > taken.get(sub.name, 0):
                    f.unlink()          # written after the checkpoint (or half written)
                else:
                    kept[sub.name] += k1 - k0
    missing = {g: n for g, n in taken.items() if kept[g] != n}
    if missing:
        raise FileNotFoundError(f"the checkpoint's snapshots {missing} are not all in "
                                f"{ctx.snapshot_dir}")


def _span(path):
    """(k0, k1) of a flushed file `<k0>-<k1>.h5` (snapshots k0 … k1 - 1)."""
    try:
        k0, k1 = path.stem.split("-")
        return (int(k0), int(k1)) if path.suffix == ".h5" else (None, None)
    except ValueError:
        return None, None


def _table(dtype, columns):
    n = len(next(iter(columns.values())))
    t = np.empty(n, dtype=dtype)
    for k, v in columns.items():
        t[k] = v
    return t


def frame(scene, material):
    """One snapshot: its three tables (particles, contacts, wall_contacts) and its
    attributes (box and macroscopic measures)."""
    c = contacts(scene, material)
    w = wall_contacts(scene, material)
    return {
        "particles": _table(PARTICLES, {k: getattr(scene, k) for k in ARRAYS}),
        "contacts": _table(CONTACTS, {k: c[k] for k in ("i", "j", "fn", "ft")}),
        "wall_contacts": _table(WALL_CONTACTS, {k: w[k] for k in ("p", "wall", "fn", "ft")}),
        "meta": {"box": np.array(scene.box, dtype=float), "t": float(scene.t),
                 "steps": int(scene.steps),
                 "sigma_v_mpa": wall_forces(scene, material)[3] / scene.width / MPA,
                 "e": float(void_ratio(scene.r, scene.width, scene.height)),
                 "n_particles": int(scene.n)}}


def at_check(ctx, material, round_, last):
    """Called at every equilibrium check (`last`: the check that ends a settling)."""
    output = ctx.spec.output
    kind, sigma, _ = ctx.stage
    if not output.records_stage(kind):
        return
    group = group_name(kind, sigma)
    counters = ctx.records.setdefault("snapshots", {}).setdefault(
        group, {"checks": 0, "taken": 0})
    counters["checks"] += 1
    if (counters["checks"] - 1) % output.snapshot_every_checks != 0 and not last:
        return
    tree = frame(ctx.scene, material)
    tree["meta"].update(check=counters["checks"], round=int(round_), stable=bool(last))
    ctx.snapshot_buffer.append((group, counters["taken"], tree))
    counters["taken"] += 1
    ctx.snapshot_buffer_bytes = getattr(ctx, "snapshot_buffer_bytes", 0) + sum(
        tree[t].nbytes for t in TABLES)
    if ctx.snapshot_buffer_bytes > FLUSH_BYTES:
        flush(ctx)


def flush(ctx):
    """Write the buffered snapshots, one file per group (`<k0>-<k1>.h5`, written to .tmp
    and renamed). Called before every checkpoint is saved, so that a checkpoint's
    counters never count a snapshot that is not on disk, and when the buffer is full."""
    buf = getattr(ctx, "snapshot_buffer", None)
    if not buf:
        return
    by_group = {}
    for group, k, tree in buf:
        by_group.setdefault(group, []).append((k, tree))
    for group, items in by_group.items():
        folder = ctx.snapshot_dir / group
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"{items[0][0]}-{items[-1][0] + 1}.h5"
        tmp = path.with_suffix(".tmp")
        with h5py.File(tmp, "w") as f:
            for k, tree in items:
                g = f.create_group(str(k))
                for name in TABLES:
                    _dataset(g, name, tree[name])
                for key, v in tree["meta"].items():
                    g.attrs[key] = v
        os.replace(tmp, path)
    buf.clear()
    ctx.snapshot_buffer_bytes = 0


def _dataset(group, name, data):
    group.create_dataset(name, data=data)


def copy_into(ctx):
    """A results.write hook: copy the recorded snapshots into `/snapshots` of the file."""
    counters = ctx.records.get("snapshots", {})

    def extend(f):
        flush(ctx)
        if not counters:
            return
        top = f.create_group("snapshots")
        for group, c in counters.items():
            g = top.create_group(group)
            files = sorted((_span(p), p) for p in (ctx.snapshot_dir / group).glob("*.h5"))
            for (k0, k1), p in files:
                with h5py.File(p, "r") as src:
                    for k in range(k0, k1):
                        g.copy(src[str(k)], g, name=str(k))
            if len(g) != c["taken"]:
                raise RuntimeError(f"snapshots {group}: {len(g)} on disk, {c['taken']} "
                                   f"recorded")
    return extend


def cleanup(ctx):
    if ctx.snapshot_dir is not None:
        shutil.rmtree(ctx.snapshot_dir, ignore_errors=True)


# ---------------------------------------------------------------- reading


def groups(path):
    """{group: number of snapshots} of a results file ({} without snapshots)."""
    with h5py.File(os.fspath(path), "r") as f:
        if "snapshots" not in f:
            return {}
        return {g: len(f["snapshots"][g]) for g in f["snapshots"]}


def read(path, group):
    """The snapshots of one group in time order: a list of dicts with x, y, r, vx, vy,
    omega, box, contacts{i, j, fn, ft}, wall_contacts{p, wall, fn, ft} and the
    attributes (t, steps, check, round, stable, sigma_v_mpa, e, n_particles)."""
    return list(iterate(path, group))


def iterate(path, group, fields=None):
    """The same, one snapshot at a time (only `fields` of them, if given)."""
    with h5py.File(os.fspath(path), "r") as f:
        if "snapshots" not in f or group not in f["snapshots"]:
            raise KeyError(f"no snapshots {group!r} in {path}")
        g = f["snapshots"][group]
        for k in range(len(g)):
            yield _read_frame(g[str(k)], fields)


def _read_frame(g, fields=None):
    d = {}
    if fields is None or set(fields) & set(ARRAYS):
        p = g["particles"][()]
        d.update({k: np.ascontiguousarray(p[k]) for k in ARRAYS
                  if fields is None or k in fields})
    for sub in ("contacts", "wall_contacts"):
        if fields is None or sub in fields:
            t = g[sub][()]
            d[sub] = {k: np.ascontiguousarray(t[k]) for k in t.dtype.names}
    d.update({k: (v.item() if np.ndim(v) == 0 and hasattr(v, "item") else v)
              for k, v in g.attrs.items()})
    return d
