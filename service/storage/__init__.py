"""Where the service keeps the files workers produce (results, checkpoints): its data
directory (the default, service/storage/local.py) or S3-compatible object storage
(`WETDEM_STORAGE_URL=s3://bucket/prefix`, service/storage/s3.py; endpoint and
credentials from the standard AWS variables). Keys are the relative paths the database
records (`results/<job>.h5`, `checkpoints/<job>.ckpt`), and the rendered outputs' (`exports/…`,
`movies/…`, service/routes/exports.py), the same in both backends.

`of(settings)` gives the settings' backend (one per data directory and URL).
"""

import threading

from .local import LocalStorage

_OPEN, _LOCK = {}, threading.Lock()


def of(settings):
    url = getattr(settings, "storage_url", None) or ""
    key = (str(settings.data_dir.resolve()), url)
    with _LOCK:
        if key not in _OPEN:
            if url.startswith("s3://"):
                try:
                    import boto3  # noqa: F401
                except ImportError:
                    raise RuntimeError("WETDEM_STORAGE_URL=s3://… needs boto3: install "
                                       "wetdem[service]") from None
                from .s3 import S3Storage

                _OPEN[key] = S3Storage(url, settings.data_dir,
                                       getattr(settings, "object_cache_bytes", 2 * 1024 ** 3))
            else:
                _OPEN[key] = LocalStorage(settings.data_dir)
        return _OPEN[key]
