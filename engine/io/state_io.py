"""Exact saving and loading of run state: scenes with their contact state, nested records.

Arrays go to HDF5 datasets bit for bit; everything else (numbers, strings, lists, dicts
of those) to JSON, whose float repr round-trips exactly. Files are written to
`<path>.tmp` and renamed, so a reader never sees half a file.
"""

import json
import os

import h5py
import numpy as np

from ..physics.scene import ContactState, Scene

_SCENE_ARRAYS = ("x", "y", "r", "vx", "vy", "omega", "fx", "fy", "torque")
_CONTACT_ARRAYS = ("row_start", "pair_i", "pair_j", "pair_ft", "wc_p", "wc_w", "wall_ft",
                   "x_build", "y_build", "r_build", "box_build", "wall_fn", "wall_nc",
                   "counters", "energy")
# rolling moments: stored only when some is non-zero, so states without rolling
# resistance are written byte for byte as before
_ROLLING_ARRAYS = ("pair_mr", "wall_mr")


def scene_to_dict(scene):
    """Everything needed to continue a scene bitwise (arrays copied)."""
    d = {name: getattr(scene, name).copy() for name in _SCENE_ARRAYS}
    d["meta"] = {"box": scene.box, "t": scene.t, "steps": scene.steps, "skin": scene.skin}
    st = scene._contacts
    if st is not None:
        d["contacts"] = {name: getattr(st, name).copy() for name in _CONTACT_ARRAYS}
        if st.pair_mr.any() or st.wall_mr.any():
            d["contacts"].update({name: getattr(st, name).copy() for name in _ROLLING_ARRAYS})
        d["contacts"]["meta"] = {"n": st.n, "skin": st.skin, "built": st.built, "dt": st.dt}
    return d


def scene_from_dict(d):
    meta = d["meta"]
    s = Scene(d["x"], d["y"], d["r"], d["vx"], d["vy"], d["omega"], box=meta["box"])
    s.fx[:] = d["fx"]
    s.fy[:] = d["fy"]
    s.torque[:] = d["torque"]
    s.t = meta["t"]
    s.steps = meta["steps"]
    s.skin = meta["skin"]
    if "contacts" in d:
        c = d["contacts"]
        cm = c["meta"]
        st = ContactState(cm["n"], cm["skin"])
        for name in _CONTACT_ARRAYS:
            setattr(st, name, np.array(c[name], copy=True))
        st.pair_mr = np.zeros(st.pair_j.shape[0])
        st.wall_mr = np.zeros_like(st.wall_ft)
        for name in _ROLLING_ARRAYS:
            if name in c:
                setattr(st, name, np.array(c[name], copy=True))
        st._alloc_tmp(st.pair_j.shape[0])
        st.built = cm["built"]
        st.dt = cm["dt"]
        s._contacts = st
    return s


def write_tree(group, tree):
    """Write a nested dict: arrays as datasets, the rest as JSON in attrs."""
    plain = {}
    for key, value in tree.items():
        if isinstance(value, np.ndarray):
            group.create_dataset(key, data=value)
        elif isinstance(value, dict) and _has_arrays(value):
            write_tree(group.create_group(key), value)
        else:
            plain[key] = value
    if plain:
        group.attrs["json"] = json.dumps(plain, allow_nan=True)


def _has_arrays(tree):
    return any(isinstance(v, np.ndarray) or (isinstance(v, dict) and _has_arrays(v))
               for v in tree.values())


def read_tree(group):
    tree = json.loads(group.attrs["json"]) if "json" in group.attrs else {}
    for key, item in group.items():
        tree[key] = read_tree(item) if isinstance(item, h5py.Group) else item[()]
    return tree


def save_atomic(path, tree):
    """Write `tree` to an HDF5 file at path via path.tmp and a rename."""
    path = os.fspath(path)
    tmp = path + ".tmp"
    with h5py.File(tmp, "w") as f:
        write_tree(f, tree)
    os.replace(tmp, path)


class CheckpointError(ValueError):
    """A checkpoint file that cannot be read (empty, truncated, not HDF5, incomplete)."""


class OtherCheckpoint(CheckpointError):
    """A readable checkpoint of another spec or another job."""


def checkpoint_mismatch(tree, spec_json, spec_hash, job=None):
    """Why a checkpoint's tree is not the one of this spec and job (its `spec` canonical
    JSON, `spec_hash` and `job`, the latter absent for a local run), or None. A tree
    without `spec_hash` (an older layout) is judged by its spec alone."""
    if spec_json is not None and tree.get("spec") != spec_json:
        return "it belongs to another spec"
    if tree.get("spec_hash", spec_hash) != spec_hash:
        return (f"it belongs to spec {str(tree.get('spec_hash'))[:16]}…, "
                f"not {spec_hash[:16]}…")
    if tree.get("job") != job:
        return (f"it belongs to job {tree.get('job')}" if tree.get("job") else
                "it carries no job") + (f", not {job}" if job else ", not a local run")
    return None


def checkpoint_identity(source):
    """The plain top-level values of a checkpoint that came over the network (`job`,
    `spec_hash`, `spec`, …), read once the HDF5 gate passed it (h5gate.UnsafeHDF5 if
    not); CheckpointError if they cannot be read."""
    from .h5gate import open_checked

    with open_checked(source) as f:
        try:
            tree = json.loads(f.attrs["json"])
        except (KeyError, TypeError, ValueError) as exc:
            raise CheckpointError(f"no checkpoint fields ({type(exc).__name__})") from None
    if not isinstance(tree, dict):
        raise CheckpointError("the checkpoint fields are not an object")
    return tree


def load(path):
    """Read a whole file written by save_atomic; CheckpointError if it cannot be read."""
    try:
        with h5py.File(os.fspath(path), "r") as f:
            tree = read_tree(f)
    except (OSError, KeyError, ValueError, TypeError, RuntimeError) as exc:
        raise CheckpointError(f"cannot read {os.fspath(path)}: "
                              f"{type(exc).__name__}: {exc}") from exc
    return tree


def set_aside(path, suffix=".corrupt"):
    """Move an unreadable checkpoint (or one of another spec: suffix ".other-spec") to
    `<path><suffix>` (replacing an older one, kept for inspection); return the new path."""
    aside = os.fspath(path) + suffix
    os.replace(os.fspath(path), aside)
    return aside
