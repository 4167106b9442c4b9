"""A worker's transfers to and from object storage, by the presigned POSTs and GETs the
service grants (service/routes/worker_objects.py): plain HTTP, none of the worker's
headers (its token stays with the service), no storage credential on the worker."""

import httpx

TIMEOUT = httpx.Timeout(300.0, connect=10.0)


def post_file(grant, f, filename):
    """Upload the open file `f` by the grant's presigned POST form. Returns None, or
    (status, the storage's answer) when it refuses."""
    with httpx.Client(timeout=TIMEOUT) as http:
        resp = http.post(grant["url"], data=grant["fields"],
                         files={"file": (filename, f, "application/octet-stream")})
    if resp.status_code >= 300:
        return resp.status_code, resp.text[:500]
    return None


def stream_get(url):
    """A context manager: the streamed response of a presigned GET."""
    client = httpx.Client(timeout=TIMEOUT)

    class _Stream:
        def __enter__(self):
            self.cm = client.stream("GET", url)
            return self.cm.__enter__()

        def __exit__(self, *exc):
            try:
                return self.cm.__exit__(*exc)
            finally:
                client.close()

    return _Stream()
