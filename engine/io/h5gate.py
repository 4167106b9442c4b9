"""The one gate for HDF5 files that arrive over the network (results, checkpoints, stage
blobs), on the service and on a worker alike: nothing is read from such a file before
`check` has passed it.

An HDF5 file can make its reader open other files or allocate without bound: a dataset
may keep its raw data in external files (`external=[("/proc/self/environ", 0, n)]`), a
link may point into another file (external links) or be a soft link, a virtual dataset
maps other files, and a chunked (e.g. gzip) dataset may declare gigabytes that a few
kilobytes encode. wetdem writes none of these: its files hold plain datasets under hard
links, uncompressed. So `check` walks every object reachable from the root and refuses:

* any link that is not a hard link (external, soft or user-defined links);
* any dataset with external storage, and any virtual dataset;
* any dataset whose declared size (elements × item size) exceeds `max_dataset_bytes`
  (`WETDEM_MAX_DATASET_BYTES`, default DEFAULT_MAX_DATASET_BYTES), and declared sizes
  summing past `max_total_bytes` when given;
* more than `max_objects` links, and anything that is not an HDF5 file.

`open_checked` checks and then opens the file read-only; `dataset(parent, path)` opens
one of its datasets with a dataset-access list whose prefixes for external raw data and
virtual-dataset sources name a directory that cannot exist, so that were a relative
path to slip through, it would resolve to nothing (HDF5 2.0 ignores the environment
variables for these prefixes, so they are set on the access list itself).

DEFAULT_MAX_DATASET_BYTES = 256 MiB: the largest table of the largest job the work
budget admits — 200,000 initial particles (WETDEM_MAX_PARTICLES) × 8 (every grain broken
once into its eight fragments) × 20 neighbour-list entries per particle × 8 bytes is
256 MB — with room to spare.
"""

import io
import os

import h5py

DEFAULT_MAX_DATASET_BYTES = 256 * 1024 ** 2
DEFAULT_MAX_OBJECTS = 1_000_000
MAX_DATASET_ENV = "WETDEM_MAX_DATASET_BYTES"
NO_SUCH_DIR = b"/dev/null/wetdem-no-external-files/"   # never a directory


class UnsafeHDF5(ValueError):
    """A file the gate refuses; the message names the object and the reason."""


def max_dataset_bytes_default() -> int:
    raw = os.environ.get(MAX_DATASET_ENV, "").strip()
    if not raw:
        return DEFAULT_MAX_DATASET_BYTES
    try:
        value = int(raw)
    except ValueError:
        raise UnsafeHDF5(f"{MAX_DATASET_ENV}={raw!r} is not a whole number of bytes")
    if value < 1:
        raise UnsafeHDF5(f"{MAX_DATASET_ENV}={raw!r} must be positive")
    return value


def _confined_access():
    dapl = h5py.h5p.create(h5py.h5p.DATASET_ACCESS)
    dapl.set_efile_prefix(NO_SUCH_DIR)
    dapl.set_virtual_prefix(NO_SUCH_DIR)
    return dapl


def dataset(parent, path) -> h5py.Dataset:
    """The dataset at `path` under `parent` (a checked file or one of its groups),
    opened with external-file and virtual-source prefixes that resolve nowhere."""
    oid = h5py.h5d.open(parent.id, path.encode() if isinstance(path, str) else path,
                        dapl=_confined_access())
    return h5py.Dataset(oid)


def _open(source):
    try:
        if isinstance(source, (bytes, bytearray, memoryview)):
            return h5py.File(io.BytesIO(bytes(source)), "r")
        return h5py.File(os.fspath(source), "r")
    except (OSError, ValueError) as exc:
        raise UnsafeHDF5(f"not a readable HDF5 file ({type(exc).__name__})") from None


_LINK_KIND = {h5py.h5l.TYPE_SOFT: "SoftLink", h5py.h5l.TYPE_EXTERNAL: "ExternalLink"}


def _declared_bytes(dsid) -> int:
    """Elements × item size, from the dataspace and the type (no data read)."""
    n = 1
    for d in dsid.get_space().get_simple_extent_dims() or ():
        n *= int(d)
    return n * int(dsid.get_type().get_size())


def _check_open(f, max_dataset_bytes, max_total_bytes, max_objects):
    # on h5py's low-level identifiers: the high-level objects cost ~10× more per link
    seen, total, count = set(), 0, 0
    dapl = _confined_access()
    pending = [("/", f.id)]
    while pending:
        path, gid = pending.pop()
        for raw in gid:
            where = f"{path.rstrip('/')}/{raw.decode('utf-8', 'replace')}"
            count += 1     # links, so that many links to one object count too
            if count > max_objects:
                raise UnsafeHDF5(f"more than {max_objects} objects")
            kind = gid.links.get_info(raw).type
            if kind != h5py.h5l.TYPE_HARD:
                raise UnsafeHDF5(f"{where}: a {_LINK_KIND.get(kind, 'user-defined link')} "
                                 f"(only hard links inside the file are accepted)")
            info = h5py.h5o.get_info(gid, raw)   # no object opened
            if info.addr in seen:
                continue
            seen.add(info.addr)
            if info.type == h5py.h5o.TYPE_GROUP:
                pending.append((where, h5py.h5g.open(gid, raw)))
            elif info.type == h5py.h5o.TYPE_DATASET:
                # opened as every reader opens it (dataset()): HDF5 refuses a second
                # handle on a dataset with other external-file prefixes than the first
                dsid = h5py.h5d.open(gid, raw, dapl=dapl)
                dcpl = dsid.get_create_plist()
                if dcpl.get_external_count():
                    raise UnsafeHDF5(f"{where}: a dataset with external storage")
                if dcpl.get_layout() == h5py.h5d.VIRTUAL:
                    raise UnsafeHDF5(f"{where}: a virtual dataset")
                size = _declared_bytes(dsid)
                if size > max_dataset_bytes:
                    raise UnsafeHDF5(f"{where}: declares {size} bytes, more than the "
                                     f"limit of {max_dataset_bytes} ({MAX_DATASET_ENV})")
                total += size
                if max_total_bytes is not None and total > max_total_bytes:
                    raise UnsafeHDF5(f"the datasets declare more than {max_total_bytes} "
                                     f"bytes in all")


def check(source, max_dataset_bytes=None, max_total_bytes=None,
          max_objects=DEFAULT_MAX_OBJECTS) -> None:
    """Refuse (UnsafeHDF5) a file that could read other files or inflate; see above.
    `source`: a path or the file's bytes."""
    limit = max_dataset_bytes_default() if max_dataset_bytes is None else max_dataset_bytes
    with _open(source) as f:
        try:
            _check_open(f, int(limit), max_total_bytes, max_objects)
        except UnsafeHDF5:
            raise
        except (OSError, KeyError, ValueError, TypeError, RuntimeError) as exc:
            raise UnsafeHDF5(f"cannot be walked ({type(exc).__name__}: {exc})") from None


def open_checked(source, max_dataset_bytes=None, max_total_bytes=None,
                 max_objects=DEFAULT_MAX_OBJECTS) -> h5py.File:
    """check(source), then the file opened read-only (the caller closes it)."""
    check(source, max_dataset_bytes, max_total_bytes, max_objects)
    return _open(source)


__all__ = ["DEFAULT_MAX_DATASET_BYTES", "UnsafeHDF5", "check", "dataset", "open_checked"]
