"""A worker's transfers to and from object storage, by the presigned POSTs and GETs the
service grants (service/routes/worker_objects.py): plain HTTP, none of the worker's
headers (its token stays with the service), no storage credential on the worker."""

import functools

import httpx

TIMEOUT = httpx.Timeout(300.0, connect=10.0)


@functools.lru_cache(maxsize=1)
def tls_context():
    """One TLS context per process (as httpx makes it: certifi, SSL_CERT_FILE/DIR),
    shared by every client: loading the certificates costs ~40 ms a client, and a job
    process forked from the worker's fork server inherits it loaded."""
    return httpx.create_ssl_context()


def post_file(grant, f, filename):
    """Upload the open file `f` by the grant's presigned POST form. Returns None, or
    (status, the storage's answer) when it refuses."""
    with httpx.Client(timeout=TIMEOUT, verify=tls_context()) as http:
        resp = http.post(grant["url"], data=grant["fields"],
                         files={"file": (filename, f, "application/octet-stream")})
    if resp.status_code >= 300:
        return resp.status_code, resp.text[:500]
    return None


def stream_get(url):
    """A context manager: the streamed response of a presigned GET."""
    client = httpx.Client(timeout=TIMEOUT, verify=tls_context())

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
