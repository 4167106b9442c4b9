"""S3-compatible object storage as the storage backend (AWS, MinIO, Ceph; moto's server
in CI), through boto3. `WETDEM_STORAGE_URL=s3://bucket/prefix`; the endpoint, region
and credentials are boto3's standard ones (AWS_ENDPOINT_URL, AWS_DEFAULT_REGION,
AWS_ACCESS_KEY_ID, AWS_SECRET_ACCESS_KEY, or a profile / instance role). Only the
service holds them: workers get presigned POSTs (a content-length-range policy) and
presigned GETs. Objects carry their SHA-256 as metadata (`sha256`), written by the
service once it has read and checked them, and how they came (`via`: presigned-post, or
service for a file streamed through it). The service's own reads (plots, tables,
exports) use a local copy under <data_dir>/objects/, fetched once and checked against
that SHA-256, the copies bounded by WETDEM_OBJECT_CACHE_BYTES (service/storage/copies.py).
Rendered exports and movies are objects too (`exports/…`, `movies/…`), stored once by the
replica that rendered them and served to users by presigned GETs.
"""

import hashlib
import os
import secrets
import shutil
from pathlib import Path
from urllib.parse import urlparse

from . import copies

BLOCK = 1 << 20
POST_EXPIRES_S = 3600     # a presigned upload must start within this
GET_EXPIRES_S = 900       # a presigned download


class TooLarge(Exception):
    pass


class S3Storage:
    kind = "s3"
    presigned = True

    def __init__(self, url, data_dir, cache_bytes=2 * 1024 ** 3):
        import boto3
        from botocore.config import Config

        u = urlparse(url)
        if u.scheme != "s3" or not u.netloc:
            raise ValueError(f"WETDEM_STORAGE_URL {url!r}: give s3://bucket[/prefix]")
        self.bucket = u.netloc
        self.prefix = u.path.strip("/") + "/" if u.path.strip("/") else ""
        self.cache = Path(data_dir) / "objects"
        self.cache_bytes = cache_bytes
        self.grace = copies.GRACE_S
        self.s3 = boto3.client("s3", endpoint_url=os.environ.get("AWS_ENDPOINT_URL") or None,
                               config=Config(signature_version="s3v4",
                                             retries={"max_attempts": 4, "mode": "standard"}))

    def name(self, key):
        return self.prefix + str(key).lstrip("/")

    # -- what workers get
    def presign_post(self, key, max_bytes):
        """{"url", "fields"} of a form POST that stores 1 to max_bytes bytes at `key`."""
        return self.s3.generate_presigned_post(
            self.bucket, self.name(key),
            Conditions=[["content-length-range", 1, int(max_bytes)]],
            ExpiresIn=POST_EXPIRES_S)

    def presign_get(self, key, filename=None, expires=GET_EXPIRES_S, media_type=None):
        params = {"Bucket": self.bucket, "Key": self.name(key)}
        if filename:
            params["ResponseContentDisposition"] = f'attachment; filename="{filename}"'
        if media_type:
            params["ResponseContentType"] = media_type
        return self.s3.generate_presigned_url("get_object", Params=params,
                                              ExpiresIn=expires)

    # -- the service's own
    def head(self, key):
        """(bytes, sha256 or None) of the object, None if there is none."""
        from botocore.exceptions import ClientError

        try:
            h = self.s3.head_object(Bucket=self.bucket, Key=self.name(key))
        except ClientError as exc:
            if exc.response.get("Error", {}).get("Code") in ("404", "NoSuchKey", "NotFound"):
                return None
            raise
        return h["ContentLength"], h.get("Metadata", {}).get("sha256")

    def exists(self, key):
        return self.head(key) is not None

    def read_to(self, key, dest, max_bytes):
        """Stream the object into the file `dest`; its SHA-256 and size. TooLarge (and
        dest removed) past max_bytes, read or not."""
        got = self.head(key)
        if got is None:
            raise FileNotFoundError(key)
        if got[0] > max_bytes:
            raise TooLarge(f"{got[0]} bytes, over the limit of {max_bytes} "
                           f"(WETDEM_MAX_UPLOAD_BYTES)")
        body = self.s3.get_object(Bucket=self.bucket, Key=self.name(key))["Body"]
        h, size = hashlib.sha256(), 0
        try:
            with open(dest, "wb") as f:
                for block in body.iter_chunks(BLOCK):
                    size += len(block)
                    if size > max_bytes:
                        raise TooLarge(f"over the limit of {max_bytes} bytes "
                                       f"(WETDEM_MAX_UPLOAD_BYTES)")
                    f.write(block)
                    h.update(block)
        except BaseException:
            Path(dest).unlink(missing_ok=True)
            raise
        finally:
            body.close()
        return h.hexdigest(), size

    def put_file(self, path, key, sha256):
        self.s3.upload_file(str(path), self.bucket, self.name(key),
                            ExtraArgs={"Metadata": {"sha256": sha256, "via": "service"}})

    def copy(self, src, dst, sha256):
        """The object at src also at dst, with its checked SHA-256 as metadata."""
        self.s3.copy_object(Bucket=self.bucket, Key=self.name(dst),
                            CopySource={"Bucket": self.bucket, "Key": self.name(src)},
                            Metadata={"sha256": sha256, "via": "presigned-post"},
                            MetadataDirective="REPLACE")

    def store_output(self, path, key):
        """The finished file `path` (a rendered export or movie) stored at `key` with
        its SHA-256, then removed here."""
        h = hashlib.sha256()
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(BLOCK), b""):
                h.update(block)
        self.put_file(path, key, h.hexdigest())
        Path(path).unlink(missing_ok=True)

    def put_text(self, key, text):
        self.s3.put_object(Bucket=self.bucket, Key=self.name(key), Body=text.encode())

    def take_text(self, key):
        """The text stored at `key`, deleted; None if there is none."""
        from botocore.exceptions import ClientError

        try:
            body = self.s3.get_object(Bucket=self.bucket, Key=self.name(key))["Body"]
        except ClientError as exc:
            if exc.response.get("Error", {}).get("Code") in ("404", "NoSuchKey", "NotFound"):
                return None
            raise
        text = body.read(1 << 16).decode(errors="replace")
        self.s3.delete_object(Bucket=self.bucket, Key=self.name(key))
        return text

    def delete_tree(self, prefix):
        """Every object under the folder `prefix`, and their local copies."""
        self._delete_keys(list(self.keys(prefix.rstrip("/") + "/")))
        shutil.rmtree(self._local(prefix), ignore_errors=True)

    def _delete_keys(self, doomed):
        for i in range(0, len(doomed), 1000):
            self.s3.delete_objects(Bucket=self.bucket, Delete={
                "Objects": [{"Key": self.name(k)} for k in doomed[i:i + 1000]],
                "Quiet": True})

    def delete(self, key):
        self.s3.delete_object(Bucket=self.bucket, Key=self.name(key))
        self._local(key).unlink(missing_ok=True)

    def keys(self, prefix=""):
        """The keys (without the URL's prefix) of the objects under `prefix`."""
        pages = self.s3.get_paginator("list_objects_v2").paginate(
            Bucket=self.bucket, Prefix=self.name(prefix))
        for page in pages:
            for o in page.get("Contents", []):
                yield o["Key"][len(self.prefix):]

    def delete_files(self, results, job_ids):
        """A deleted sweep's objects (and local copies): the results files no job uses
        any more, its jobs' checkpoints and any upload of theirs never finished."""
        jobs = set(job_ids)
        doomed = list(results) + [f"checkpoints/{j}.ckpt" for j in jobs]
        doomed += [k for k in self.keys("uploads/") if k.split("/")[1] in jobs]
        self._delete_keys(doomed)
        for key in doomed:
            self._local(key).unlink(missing_ok=True)

    def _local(self, key):
        return self.cache / str(key).lstrip("/")

    def local_path(self, key):
        """Where the local copy of `key` is kept on this machine."""
        return self._local(key)

    def local_file(self, key):
        """A local copy of the object (fetched once, its SHA-256 checked against the
        object's); a path that does not exist if there is no such object."""
        dest = self._local(key)
        if dest.exists():
            return str(dest)
        got = self.head(key)
        if got is None:
            return str(dest)
        dest.parent.mkdir(parents=True, exist_ok=True)
        tmp = dest.with_name(f".{dest.name}.{secrets.token_hex(4)}.tmp")
        sha, _ = self.read_to(key, tmp, max(got[0], 1))
        if got[1] and sha != got[1]:
            tmp.unlink(missing_ok=True)
            raise OSError(f"object {key}: its bytes' SHA-256 {sha} is not its recorded "
                          f"{got[1]}")
        os.replace(tmp, dest)
        copies.evict(self.cache, self.cache_bytes, keep=[dest], grace=self.grace)
        return str(dest)

    def pinned(self, key):
        """A context holding the local copy of `key` (its path) against eviction."""
        return copies.pinned(lambda: self.local_file(key))
