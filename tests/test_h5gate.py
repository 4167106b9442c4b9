"""The HDF5 gate (engine/io/h5gate.py): every way an HDF5 file can make its reader open
another file or allocate without bound is refused, and wetdem's own files pass."""

import io

import h5py
import numpy as np
import pytest

from engine.io import h5gate
from engine.io.h5gate import UnsafeHDF5, check, open_checked
from engine.protocol.stage_cache import encode
from engine.io.state_io import save_atomic


def _bytes(build):
    buf = io.BytesIO()
    with h5py.File(buf, "w") as f:
        build(f)
    return buf.getvalue()


def test_wetdem_files_pass(tmp_path):
    tree = {"x": np.arange(10.0), "meta": {"n": 3}, "sub": {"a": np.ones((4, 2))}}
    check(encode(tree))
    save_atomic(tmp_path / "c.ckpt", tree)
    with open_checked(tmp_path / "c.ckpt") as f:
        assert f["sub/a"].shape == (4, 2)


def test_external_storage_refused(tmp_path):
    data = _bytes(lambda f: f.create_dataset("gsd", shape=(16,), dtype="u1",
                                             external=[("/proc/self/environ", 0, 16)]))
    with pytest.raises(UnsafeHDF5, match=r"/gsd: a dataset with external storage"):
        check(data)


def test_external_and_soft_links_refused(tmp_path):
    def ext(f):
        f.create_group("states")["x"] = h5py.ExternalLink("/etc/passwd", "/x")

    with pytest.raises(UnsafeHDF5, match=r"/states/x: a ExternalLink"):
        check(_bytes(ext))

    def soft(f):
        f["a"] = np.zeros(3)
        f["b"] = h5py.SoftLink("/a")

    with pytest.raises(UnsafeHDF5, match=r"/b: a SoftLink"):
        check(_bytes(soft))


def test_virtual_dataset_refused(tmp_path):
    def vds(f):
        layout = h5py.VirtualLayout(shape=(4,), dtype="f8")
        layout[:] = h5py.VirtualSource("/etc/hostname", "x", shape=(4,))
        f.create_virtual_dataset("v", layout)

    with pytest.raises(UnsafeHDF5, match=r"/v: a virtual dataset"):
        check(_bytes(vds))


def test_declared_size_bomb_refused():
    # 1 GiB declared, a few KiB stored: refused before anything is read
    data = _bytes(lambda f: f.create_dataset("summary", shape=(1 << 27,), dtype="f8",
                                             compression="gzip", chunks=(1 << 20,)))
    assert len(data) < 100_000
    with pytest.raises(UnsafeHDF5, match=r"/summary: declares 1073741824 bytes"):
        check(data)
    check(data, max_dataset_bytes=2 << 30)              # a limit above it passes
    with pytest.raises(UnsafeHDF5, match="in all"):
        check(data, max_dataset_bytes=2 << 30, max_total_bytes=1 << 20)


def test_limit_from_the_environment(monkeypatch):
    data = _bytes(lambda f: f.create_dataset("x", data=np.zeros(1000)))   # 8000 bytes
    monkeypatch.setenv("WETDEM_MAX_DATASET_BYTES", "7999")
    with pytest.raises(UnsafeHDF5, match="more than the limit of 7999"):
        check(data)
    monkeypatch.setenv("WETDEM_MAX_DATASET_BYTES", "8000")
    check(data)


def test_many_links_to_one_object_are_counted():
    def links(f):
        f["a"] = np.zeros(1)
        for k in range(50):
            f[f"l{k}"] = f["a"]      # hard links to one dataset

    with pytest.raises(UnsafeHDF5, match="more than 20"):
        check(_bytes(links), max_objects=20)


def test_not_hdf5_refused(tmp_path):
    with pytest.raises(UnsafeHDF5, match="not a readable HDF5 file"):
        check(b"\x89HDF\r\n\x1a\n" + b"\0" * 100)
    with pytest.raises(UnsafeHDF5, match="not a readable HDF5 file"):
        check(tmp_path / "missing.h5")


def test_relative_external_paths_resolve_nowhere(tmp_path, monkeypatch):
    # defence in depth: were a relative external file to slip past the check, the
    # confined prefix of gate.dataset makes HDF5 look for it where nothing can exist
    monkeypatch.chdir(tmp_path)
    (tmp_path / "secret.bin").write_bytes(b"S" * 8)
    with h5py.File(tmp_path / "f.h5", "w") as f:
        f.create_dataset("x", shape=(8,), dtype="u1", external=[("secret.bin", 0, 8)])
        f.create_dataset("y", data=np.arange(3.0))
    with h5py.File(tmp_path / "f.h5", "r") as f:
        assert f["x"][()].tobytes() == b"S" * 8          # h5py's own open follows it
        with pytest.raises(OSError, match="external raw data file"):
            h5gate.dataset(f, "x")[()]
        assert h5gate.dataset(f, "y")[()].tolist() == [0.0, 1.0, 2.0]


def test_check_beside_an_open_reader(tmp_path):
    # HDF5 refuses a second handle on a dataset whose external-file prefix differs from
    # the first one's: the walk opens datasets as readers do (gate.dataset), so a check
    # of a file that a route is reading at the same moment passes
    with h5py.File(tmp_path / "r.h5", "w") as f:
        f["x"] = np.arange(3.0)
    with h5py.File(tmp_path / "r.h5", "r") as f:
        held = h5gate.dataset(f, "x")
        check(tmp_path / "r.h5")
        assert held[()].tolist() == [0.0, 1.0, 2.0]


def test_export_and_movie_commands_refuse_an_unsafe_file(tmp_path, capsys):
    # the service renders exports and movies with these commands from stored files
    from engine.viz import export, movie

    bad = tmp_path / "bad.h5"
    with h5py.File(bad, "w") as f:
        f.create_dataset("spec", shape=(16,), dtype="u1",
                         external=[("/proc/self/environ", 0, 16)])
    assert export.main([str(bad), "--out", str(tmp_path / "x")]) == 1
    assert "external storage" in capsys.readouterr().err
    err = tmp_path / "err.txt"
    assert movie.main([str(bad), "--out", str(tmp_path / "m.gif"),
                       "--error-file", str(err)]) == 1
    assert "external storage" in err.read_text()
    assert not (tmp_path / "x").exists() and not (tmp_path / "m.gif").exists()
