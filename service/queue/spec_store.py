"""How specs are stored: an inline `specimen.particles_csv` is kept once, by its SHA-256,
in spec_texts, and experiments.spec_json holds `{"sha256": "<hex>"}` in its place (a
real spec's particles_csv is always a string, so the reference cannot be mistaken for
one). `expand` puts the text back wherever a spec is read (spec_of, a claim's answer),
so a reader gets the canonical JSON as submitted, byte for byte, and its hash is the
spec hash. A
sweep's stored body (sweeps.body_json, kept for the record) refers to its texts the
same way (pack_body).

The 20 jobs of a sweep over one 4 MB CSV store the CSV once, not 20 times. A CSV under
1 KiB stays inline (a reference would not be much shorter).
"""

import hashlib
import json

from sqlalchemy import text

from ..contract.spec_bytes import MIN_TEXT_BYTES, REF_BYTES, stored_bytes  # noqa: F401
from .common import _in_chunks, db_now

_KEY = '"particles_csv":'
_FIELD = _KEY + '"'                  # a CSV inline in canonical JSON (no spaces)
_REF = _KEY + '{"sha256":"'          # a reference in a stored spec
# In JSON text a quote inside a string is escaped, so `"particles_csv":"` and the
# reference can only be the key itself, never part of a value: replacing one by the
# other is exact both ways.


def map_particles_csv(node, fn):
    """The body with fn applied to every particles_csv text (a spec's, or a sweep axis's
    values under a key ending in .particles_csv)."""
    if isinstance(node, list):
        return [map_particles_csv(v, fn) for v in node]
    if not isinstance(node, dict):
        return node
    out = {}
    for k, v in node.items():
        if k == "particles_csv" or (isinstance(k, str) and k.endswith(".particles_csv")):
            out[k] = [fn(x) for x in v] if isinstance(v, list) else fn(v)
        else:
            out[k] = map_particles_csv(v, fn)
    return out


def pack(spec_json, seen=None):
    """(the stored form of a canonical spec JSON, {sha256: CSV text} it refers to).
    `seen`: a list of (escaped CSV, digest, CSV) this caller met already (a sweep's
    jobs share one CSV: it is read and hashed once), extended here."""
    i = spec_json.find(_FIELD)
    if i < 0 or spec_json.find(_FIELD, i + 1) >= 0:
        return spec_json, {}
    start = i + len(_KEY)
    for escaped, digest, csv in seen or ():
        end = start + len(escaped)
        if spec_json.startswith(escaped, start) and spec_json[end:end + 1] in (",", "}"):
            break
    else:
        try:
            csv, end = json.decoder.scanstring(spec_json, start + 1)
        except ValueError:
            return spec_json, {}
        escaped = json.dumps(csv)
        if spec_json[start:end] != escaped or len(escaped) < MIN_TEXT_BYTES:
            return spec_json, {}      # not as expand would write it back, or small
        digest = hashlib.sha256(csv.encode()).hexdigest()
        if seen is not None:
            seen.append((escaped, digest, csv))
    return f'{spec_json[:i]}{_REF}{digest}"}}{spec_json[end:]}', {digest: csv}


def _store_texts(conn, texts, now):
    if texts:
        conn.execute(text(
            "INSERT OR IGNORE INTO spec_texts (sha256, text, created_at) VALUES (:h, :x, :t)"
            if conn.dialect.name == "sqlite" else
            "INSERT INTO spec_texts (sha256, text, created_at) VALUES (:h, :x, :t) "
            "ON CONFLICT (sha256) DO NOTHING"),
            [{"h": h, "x": x, "t": now} for h, x in texts.items()])


def pack_body(conn, body_json):
    """A sweep's body JSON with every particles_csv text in it (base, overrides, grid
    and zip values of `….particles_csv`) replaced by its reference, the texts stored."""
    texts = {}

    def ref(v):
        if not isinstance(v, str):
            return v
        digest = hashlib.sha256(v.encode()).hexdigest()
        texts[digest] = v
        return {"sha256": digest}

    if "particles_csv" not in body_json:
        return body_json
    packed = json.dumps(map_particles_csv(json.loads(body_json), ref), sort_keys=True)
    _store_texts(conn, texts, db_now(conn))
    return packed


def store_experiments(conn, specs):
    """Insert (spec_hash, canonical JSON) pairs that are not stored yet, each CSV text
    once."""
    wanted = dict(specs)
    if not wanted:
        return
    have = set()
    hashes = list(wanted)
    for marks, args in _in_chunks(hashes, 500):
        have.update(conn.execute(text(
            f"SELECT spec_hash FROM experiments WHERE spec_hash IN ({marks})"),
            args).scalars())
    now = db_now(conn)
    rows, texts, seen = [], {}, []
    for h in hashes:
        if h in have:
            continue
        stored, refs = pack(wanted[h], seen)
        texts.update(refs)
        rows.append({"h": h, "s": stored, "t": now})
    if not rows:
        return
    _store_texts(conn, texts, now)
    conn.execute(text(
        "INSERT OR IGNORE INTO experiments (spec_hash, spec_json, created_at) "
        "VALUES (:h, :s, :t)" if conn.dialect.name == "sqlite" else
        "INSERT INTO experiments (spec_hash, spec_json, created_at) "
        "VALUES (:h, :s, :t) ON CONFLICT (spec_hash) DO NOTHING"), rows)


def expand(conn, stored):
    """The canonical spec JSON of a stored one (its CSV text back in place)."""
    i = -1 if stored is None else stored.find(_REF)
    if i < 0:
        return stored
    start = i + len(_REF)
    digest, end = stored[start:start + 64], start + 64 + len('"}')
    csv = conn.execute(text("SELECT text FROM spec_texts WHERE sha256 = :h"),
                       {"h": digest}).scalar()
    if csv is None or stored[start + 64:end] != '"}':
        raise LookupError(f"stored spec refers to a missing spec text {digest!r}")
    return f"{stored[:i]}{_KEY}{json.dumps(csv)}{stored[end:]}"


def spec_of(conn, spec_hash):
    """The canonical JSON of a stored spec, or None."""
    return expand(conn, conn.execute(
        text("SELECT spec_json FROM experiments WHERE spec_hash = :h"),
        {"h": spec_hash}).scalar())


def unpack_body(conn, stored):
    """A sweep's stored body JSON as a dict with its particles_csv texts back in place
    (the inverse of pack_body)."""
    body = json.loads(stored)
    if "particles_csv" not in stored:
        return body

    def text_of(v):
        if not (isinstance(v, dict) and set(v) == {"sha256"}):
            return v
        csv = conn.execute(text("SELECT text FROM spec_texts WHERE sha256 = :h"),
                           {"h": v["sha256"]}).scalar()
        if csv is None:
            raise LookupError(f"stored sweep refers to a missing spec text {v['sha256']!r}")
        return csv

    return map_particles_csv(body, text_of)
