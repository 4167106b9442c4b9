"""The bytes a spec takes when stored (the rule of service/queue/spec_store.py, pure
arithmetic, so that a sweep can be checked without the database): an inline
`specimen.particles_csv` of MIN_TEXT_BYTES or more is stored once, by its SHA-256, and
the spec holds a reference of REF_BYTES in its place."""

import json

REF_BYTES = len('{"sha256":""}') + 64
MIN_TEXT_BYTES = 1024                # shorter CSVs stay inline


def stored_bytes(spec_json, csv, seen):
    """The bytes a canonical spec JSON adds when stored: its JSON with `csv` (its
    particles_csv, or None) by reference, plus the text itself unless it is in `seen`
    (text → its JSON-escaped length; updated here)."""
    if csv is None or len(csv) < MIN_TEXT_BYTES:
        return len(spec_json)
    escaped = seen.get(csv)
    extra = 0
    if escaped is None:
        escaped = seen[csv] = len(json.dumps(csv))
        extra = len(csv.encode())
    return len(spec_json) - escaped + REF_BYTES + extra
