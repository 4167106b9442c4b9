"""Snapshots: particle states at equilibrium checks, for exports and movies (`[output]`).

A stage that records (output.snapshot_stages: compress, wet, reference) keeps the state at
its checks 1, 1 + n, 1 + 2n, … (n = snapshot_every_checks, counted over the whole group)
and at the last check of every settling (each stable state, e.g. before each breakage
round). Groups: `compress`, `reference`, `wet_<σ>MPa` (`wet_1.200MPa`); a snapshot is
`/snapshots/<group>/<k>` of the results file, k = 0, 1, … in time order, with the layout
of `/states/<label>` (x, y, r, vx, vy, omega [SI], box) with the contact network
`contacts/{i, j, fn, ft}`, `wall_contacts/{p, wall, fn, ft}` (normals follow from the
centres) and attributes t, steps, check, round, stable, sigma_v_mpa, e, n_particles.
Datasets are gzip-compressed (lossless).

While the run goes on, each snapshot is its own small HDF5 file in a directory beside
the checkpoint (`<checkpoint>.snapshots/`, or `<out>.snapshots.tmp/` without one), written
atomically; the checkpoint holds only the counters (records["snapshots"]). On resume the
files past those counters (written after the last checkpoint) are dropped and recorded
again, identically, so a resumed run's snapshots equal an uninterrupted run's bitwise.
Recording only reads the state: the physics is the same with snapshots on or off.
"""

import os
import shutil
from pathlib import Path

import h5py
import numpy as np

from .analysis import void_ratio
from .dynamics import contacts, wall_contacts, wall_forces
MPA = 1e6
ARRAYS = ("x", "y", "r", "vx", "vy", "omega")
FILTERS = {"compression": "gzip", "compression_opts": 1, "shuffle": True}
COMPRESS_FROM = 2048  # elements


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
    if not ctx.spec.output.records():
        return
    if not resumed:
        shutil.rmtree(ctx.snapshot_dir, ignore_errors=True)
        return
    taken = {g: c["taken"] for g, c in ctx.records.get("snapshots", {}).items()}
    if not ctx.snapshot_dir.is_dir():
        if any(taken.values()):
            raise FileNotFoundError(f"the checkpoint's snapshots are gone: {ctx.snapshot_dir}")
        return
    for sub in ctx.snapshot_dir.iterdir():
        for f in sub.iterdir():
            if not f.name.endswith(".h5") or int(f.stem) >= taken.get(sub.name, 0):
                f.unlink()


def frame(scene, material):
    """One snapshot's tree: the disks, the box, the contact network and macroscopic
    measures (the layout of a results state)."""
    d = {k: getattr(scene, k).copy() for k in ARRAYS}
    d["box"] = np.array(scene.box, dtype=float)
    c = contacts(scene, material)
    w = wall_contacts(scene, material)
    d["contacts"] = {"i": c["i"].astype(np.int32), "j": c["j"].astype(np.int32),
                     "fn": c["fn"], "ft": c["ft"]}
    d["wall_contacts"] = {"p": w["p"].astype(np.int32), "wall": w["wall"].astype(np.int8),
                          "fn": w["fn"], "ft": w["ft"]}
    d["meta"] = {"t": float(scene.t), "steps": int(scene.steps),
                 "sigma_v_mpa": wall_forces(scene, material)[3] / scene.width / MPA,
                 "e": float(void_ratio(scene.r, scene.width, scene.height)),
                 "n_particles": int(scene.n)}
    return d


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
    path = ctx.snapshot_dir / group / f"{counters['taken']}.h5"
    path.parent.mkdir(parents=True, exist_ok=True)
    _write_frame(path, tree)
    counters["taken"] += 1


def _write_frame(path, tree):
    """One snapshot as /frame of its own file, written to path.tmp and renamed."""
    tmp = path.with_suffix(".tmp")
    with h5py.File(tmp, "w") as f:
        g = f.create_group("frame")
        for k in ARRAYS + ("box",):
            _dataset(g, k, tree[k])
        for sub in ("contacts", "wall_contacts"):
            sg = g.create_group(sub)
            for k, v in tree[sub].items():
                _dataset(sg, k, v)
        for k, v in tree["meta"].items():
            g.attrs[k] = v
    os.replace(tmp, path)


def _dataset(group, name, data):
    """Compressed when large; small arrays stay contiguous (a chunk index costs more)."""
    group.create_dataset(name, data=data, **(FILTERS if data.size >= COMPRESS_FROM else {}))


def copy_into(ctx):
    """A results.write hook: copy the recorded snapshots into `/snapshots` of the file."""
    counters = ctx.records.get("snapshots", {})

    def extend(f):
        if not counters:
            return
        top = f.create_group("snapshots")
        for group, c in counters.items():
            g = top.create_group(group)
            for k in range(c["taken"]):
                with h5py.File(ctx.snapshot_dir / group / f"{k}.h5", "r") as src:
                    g.copy(src["frame"], g, name=str(k))  # compressed chunks as they are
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
    d = {k: g[k][()] for k in ARRAYS + ("box",) if fields is None or k in fields}
    for sub in ("contacts", "wall_contacts"):
        if fields is None or sub in fields:
            d[sub] = {k: v[()] for k, v in g[sub].items()}
    d.update({k: (v.item() if hasattr(v, "item") else v) for k, v in g.attrs.items()})
    return d
