"""A results file read by parts: what it holds once (`index`: its spec, summary and
provenance, and the tree of its curves, states and analysis — attributes, subgroups,
the shapes of the datasets, no table), then each dataset when it is first asked for.
A route that serves one table reads that table only.

`LazyResults(index, read)` is an `engine.io.results.Results` whose `curves`, `states` and
`analysis` are `Group` mappings with the keys and values `engine.io.results.load` gives
(attributes and members in one mapping), `read(path)` returning a dataset's value. The
caller owns the file (opened through engine.io.h5gate, which `read_dataset` uses too) and
may cache the index and the values.
"""

import json
from collections.abc import Mapping

import h5py
import numpy as np

from . import h5gate
from ..analysis.summary import _plain
from .results import Results

PARTS = ("curves", "states", "analysis")


def read_dataset(f, path):
    """A dataset's whole value, opened with prefixes that resolve nowhere."""
    return h5gate.dataset(f, path)[()]


def _json(f, name):
    if not isinstance(f.get(name, getlink=True), h5py.HardLink) or \
            not isinstance(f[name], h5py.Dataset):
        return None
    try:
        return json.loads(read_dataset(f, name))
    except (ValueError, TypeError):
        return None


def _walk(g):
    """{"attrs": {...}, "members": {name: shape tuple | subgroup node}}, in the order
    h5py lists them (as engine.io.results.load reads them)."""
    members = {}
    for name in g:
        item = g[name]
        members[name] = _walk(item) if isinstance(item, h5py.Group) else tuple(item.shape)
    return {"attrs": {k: g.attrs[k] for k in g.attrs}, "members": members}


def index(f):
    """What an open (checked) results file holds, without reading its tables."""
    prov = f.get("provenance")
    return {"spec": _json(f, "spec"), "summary": _json(f, "summary"),
            "provenance": _plain(dict(prov.attrs)) if isinstance(prov, h5py.Group) else {},
            "tree": {p: _walk(f[p]) for p in PARTS if isinstance(f.get(p), h5py.Group)}}


def index_bytes(node):
    """A rough size of an index (its attributes' values and one entry per name)."""
    if isinstance(node, tuple):
        return 64
    n = 64 * (len(node.get("attrs", ())) + len(node.get("members", ())))
    n += sum(int(getattr(v, "nbytes", 0)) for v in node.get("attrs", {}).values())
    return n + sum(index_bytes(m) for m in node.get("members", {}).values())


class Group(Mapping):
    """One group: its attributes, then its members (a subgroup as a Group, a dataset
    read through `read` on first access and kept)."""

    def __init__(self, node, path, read):
        self._node, self._path, self._read, self._values = node, path, read, {}
        self._keys = list(dict.fromkeys([*node["attrs"], *node["members"]]))

    def __getitem__(self, key):
        if key in self._values:
            return self._values[key]
        member = self._node["members"].get(key)
        if member is None:
            return self._node["attrs"][key]
        where = f"{self._path}/{key}"
        value = Group(member, where, self._read) if isinstance(member, dict) \
            else self._read(where)
        self._values[key] = value
        return value

    def __contains__(self, key):
        return key in self._node["members"] or key in self._node["attrs"]

    def __iter__(self):
        return iter(self._keys)

    def __len__(self):
        return len(self._keys)

    def shape(self, key):
        """The shape of a member dataset, without reading it."""
        member = self._node["members"][key]
        if isinstance(member, dict):
            raise KeyError(f"{self._path}/{key} is a group")
        return member


def _empty():
    return {"attrs": {}, "members": {}}


class LazyResults(Results):
    def __init__(self, idx, read):
        tree = idx["tree"]
        super().__init__(spec=idx["spec"], summary=idx["summary"],
                         provenance=idx["provenance"],
                         **{p: Group(tree.get(p) or _empty(), p, read) for p in PARTS})

    def n_particles(self, label):
        st = self.states.get(label)
        if st is None or "r" not in st:
            return None
        return int(np.prod(st.shape("r")))
