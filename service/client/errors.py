"""The errors the client raises (re-exported by service.client): `Unreachable`, `BadURL`,
`StillRendering`, `APIError` (with its 422 details as (field, message) pairs), all
`ClientError`s, and how a 422 loc reads as the field the user wrote."""


class ClientError(Exception):
    pass


class Unreachable(ClientError):
    """Nothing (or nothing that answers HTTP) at the URL (.url)."""

    def __init__(self, url, reason):
        self.url, self.reason = url, reason
        super().__init__(f"cannot reach the wetdem service at {url}: {reason}")


class BadURL(ClientError):
    pass


class StillRendering(ClientError):
    """An export or movie was still being written when the caller's timeout passed."""


class APIError(ClientError):
    """The service answered with an error. `detail` is FastAPI's: a string, or for 422 a
    list of {loc, msg, type}."""

    def __init__(self, status, detail):
        self.status, self.detail = status, detail
        super().__init__(f"HTTP {status}: {detail}")

    @property
    def errors(self):
        """(dotted loc, msg) pairs of a validation error, else one ('', detail) pair."""
        if isinstance(self.detail, list):
            out = []
            for e in self.detail:
                if isinstance(e, dict):
                    out.append((loc_text(e.get("loc", [])), str(e.get("msg", e))))
                else:
                    out.append(("", str(e)))
            return out
        return [("", str(self.detail))]


def loc_text(loc):
    """A 422 loc as the user wrote the field: dotted, the request body's "body" left off,
    a part holding a dot quoted (a sweep's axis: grid."specimen.seed")."""
    parts = list(loc)
    if parts and parts[0] == "body" and len(parts) > 1:
        parts = parts[1:]
    return ".".join(f'"{p}"' if isinstance(p, str) and "." in p else str(p) for p in parts)
