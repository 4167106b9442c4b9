"""The data directory as the storage backend: keys are paths under it. The worker
routes write these files themselves (streamed uploads, service/http/uploads.py); this
class answers the rest of the service: where a key's file is, and removing keys."""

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

    def exists(self, key):
        return Path(self.local_file(key)).exists()

    def delete(self, key):
        Path(self.local_file(key)).unlink(missing_ok=True)

    def local_path(self, key):
        """Where the file of `key` is written on this machine."""
        return self.root / key

    def delete_files(self, results, job_ids):
        """A deleted sweep's: the results files no job uses any more, its jobs'
        checkpoints."""
        for key in results:
            self.delete(key)
        for jid in job_ids:
            self.delete(f"checkpoints/{jid}.ckpt")
