"""The data directory as the storage backend: keys are paths under it. The worker
routes write these files themselves (streamed uploads, service/http/uploads.py); this
class answers the rest of the service: where a key's file is, storing a rendered output
(export, movie) and its error record, and removing keys."""

import contextlib
import os
import shutil
from pathlib import Path


class LocalStorage:
    kind = "local"
    presigned = False     # workers stream their uploads through the service

    def __init__(self, data_dir):
        self.root = Path(data_dir)

    def local_file(self, key):
        """The file of `key` on this machine (an absolute recorded path as it is)."""
        p = Path(key)
        return str(p if p.is_absolute() else (self.root / p).resolve())

    def pinned(self, key):
        """The file of `key`, as a context (nothing evicts it here)."""
        return contextlib.nullcontext(self.local_file(key))

    def exists(self, key):
        return Path(self.local_file(key)).exists()

    def delete(self, key):
        Path(self.local_file(key)).unlink(missing_ok=True)

    def local_path(self, key):
        """Where the file of `key` is written on this machine."""
        return self.root / key

    def store_output(self, path, key):
        """The finished file `path` becomes the object `key` (moved there)."""
        dest = self.local_path(key)
        if Path(path) != dest:
            dest.parent.mkdir(parents=True, exist_ok=True)
            os.replace(path, dest)

    def put_text(self, key, text):
        dest = self.local_path(key)
        dest.parent.mkdir(parents=True, exist_ok=True)
        dest.write_text(text)

    def take_text(self, key):
        """The text stored at `key`, removed; None if there is none."""
        p = self.local_path(key)
        try:
            text = p.read_text()
        except OSError:
            return None
        p.unlink(missing_ok=True)
        return text

    def delete_tree(self, prefix):
        """Every key under the folder `prefix`."""
        shutil.rmtree(self.root / prefix, ignore_errors=True)

    def delete_files(self, results, job_ids):
        """A deleted sweep's: the results files no job uses any more, its jobs'
        checkpoints."""
        for key in results:
            self.delete(key)
        for jid in job_ids:
            self.delete(f"checkpoints/{jid}.ckpt")
