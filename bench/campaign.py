"""Resumable campaigns through the service: each sweep's raw per-job results as JSON.

    run(sweep_files, json_dir, data_dir, workers=2)   run what the JSON files lack
    load(json_path) -> {"sweep", "study", "jobs": [record]}

A campaign JSON (`<json_dir>/<sweep stem>.json`) holds one record per job of the sweep:
its params, spec hash and spec, state, run time, a slim summary (the compression and
reference curves cut to the wetting stresses), and what the results file adds
(`extract.py`). A job whose record is already in any JSON of `json_dir` is not run
again; the rest go to `wetdem up` on `data_dir` (kept, so the results files stay), one
sweep per file, and each record is written as soon as its job finishes, so a campaign
killed half-way resumes where it stopped. A sweep's `study` table (declared margins) is
stripped before submitting and kept in the JSON.
"""

import json
import os
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from extract import results_extras  # noqa: E402
from replicates import Service, _duration  # noqa: E402


def load(path):
    path = Path(path)
    if not path.exists():
        return {"sweep": None, "study": None, "jobs": []}
    return json.loads(path.read_text())


def _write(path, doc):
    """Atomically, one line per job record (small diffs as a campaign accumulates)."""
    jobs = sorted(doc["jobs"], key=lambda r: json.dumps(r["params"], sort_keys=True))
    head = {k: doc[k] for k in ("sweep", "study") if k in doc}
    lines = [json.dumps(r, sort_keys=True, separators=(",", ":")) for r in jobs]
    text = json.dumps(head, indent=1)[:-2] + ',\n "jobs": [\n' + \
        ",\n".join(lines) + "\n ]\n}\n"
    tmp = Path(f"{path}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def expand_file(sweep_file):
    """(body without `study`, study, [(params, spec dict, spec hash)]) of a sweep file,
    expanded as the service expands it (service.sweeps.expansion.expand)."""
    from service.sweeps.expansion import expand

    body = tomllib.loads(Path(sweep_file).read_text())
    study = body.pop("study", None)
    body.setdefault("name", Path(sweep_file).stem)
    jobs = [(params, json.loads(canonical), digest) for params, _, canonical, digest in
            expand(body["base"], body.get("grid"), body.get("zip"), body.get("overrides"))]
    return body, study, jobs


def _label(params):
    return ", ".join(f"{k}={json.dumps(v)}" for k, v in params.items())[:200]


def _slim(summary):
    """The summary without its bulky curves: compression and reference curves only at
    the wetting stresses (plus every level's breakage events), no fractal points."""
    s = json.loads(json.dumps(summary))
    wet = [w["sigma_v_mpa"] for w in s["wetting"]]
    for key in ("compression", "reference_compression"):
        curve = s.get(key)
        if not curve:
            continue
        sv = curve["sigma_v_mpa"]
        keep = [i for i, v in enumerate(sv) if any(abs(v - w) <= 0.02 * w for w in wet)]
        slim = {k: [v[i] for i in keep] for k, v in curve.items() if isinstance(v, list)}
        if key == "compression":
            slim["breakage_events_all_levels"] = curve.get("breakage_events")
        s[key] = slim
    for w in s["wetting"]:
        if w.get("fractal_after"):
            w["fractal_after"] = {k: v for k, v in w["fractal_after"].items() if k != "points"}
    return s


def _record(svc, job, params, spec):
    rec = {"id": job["id"], "state": job["state"], "params": params,
           "spec_hash": job["spec_hash"], "spec": spec, "error": job["error"],
           "reused_from": job["reused_from"]}
    detail = svc.get(f"/v1/jobs/{job['id']}")
    rec["seconds"] = _duration(detail)
    if job["state"] != "succeeded":
        return rec
    summary = svc.get(f"/v1/jobs/{job['id']}/results")
    rec["summary"] = _slim(summary)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "r.h5"
        with svc.client.stream("GET", f"/v1/jobs/{job['id']}/hdf5") as resp:
            resp.raise_for_status()
            with open(path, "wb") as f:
                for chunk in resp.iter_bytes():
                    f.write(chunk)
        rec.update(results_extras(path, summary, spec))
    return rec


def _known(json_dir):
    """{spec hash: succeeded record} over every campaign JSON in json_dir."""
    out = {}
    for p in sorted(Path(json_dir).glob("*.json")):
        for rec in load(p).get("jobs", []):
            if rec.get("state") == "succeeded":
                out.setdefault(rec["spec_hash"], rec)
    return out


def run(sweep_files, json_dir, data_dir, workers=2, poll=30.0, only=None, where=None):
    """Bring every sweep's JSON up to date, running only the jobs no JSON holds yet
    (and, with `only` = "lubrication" or "breakage", only that experiment's; with
    `where` = a predicate of the spec dict, only the jobs it accepts).
    Sweeps are submitted at once, the first file's jobs first (priority), breakage jobs
    before lubrication jobs within a file (the longest first)."""
    json_dir, data_dir = Path(json_dir), Path(data_dir)
    json_dir.mkdir(parents=True, exist_ok=True)
    data_dir.mkdir(parents=True, exist_ok=True)
    known = _known(json_dir)
    docs, todo = {}, []
    for k, f in enumerate(sweep_files):
        body, study, jobs = expand_file(f)
        path = json_dir / f"{Path(f).stem}.json"
        doc = load(path)
        doc.update(sweep=str(Path(f).relative_to(ROOT)) if Path(f).is_relative_to(ROOT)
                   else str(f), study=study)
        have = {r["spec_hash"]: r for r in doc["jobs"] if r.get("state") == "succeeded"}
        doc["jobs"] = []
        for params, spec, digest in jobs:
            rec = have.get(digest) or known.get(digest)
            if rec is not None:
                doc["jobs"].append({**rec, "params": params})
            elif only is not None and spec["protocol"]["wetting"]["kind"] != only:
                continue
            elif where is not None and not where(spec):
                continue
            else:
                todo.append((path, body, params, spec, digest,
                             (len(sweep_files) - k) * 10 +
                             (spec["protocol"]["wetting"]["kind"] == "breakage")))
        docs[path] = doc
        _write(path, doc)
    print(f"{len(todo)} jobs to run; {sum(len(d['jobs']) for d in docs.values())} records "
          f"already in {json_dir}", file=sys.stderr, flush=True)
    if not todo:
        return docs
    svc = Service(data_dir, workers)
    try:
        waiting = {}
        for path in docs:
            mine = [t for t in todo if t[0] == path]
            if not mine:
                continue
            body = mine[0][1]
            overrides = [{"label": _label(p), **spec} for _, _, p, spec, _, _ in mine]
            # one sweep per priority class, so that breakage jobs go first
            for prio in sorted({t[5] for t in mine}, reverse=True):
                sel = [(o, t) for o, t in zip(overrides, mine) if t[5] == prio]
                r = svc.client.post("/v1/sweeps", json={
                    "name": f"{body['name']} (remainder)"[:200], "base": {},
                    "overrides": [o for o, _ in sel], "priority": prio})
                if r.status_code >= 400:
                    raise RuntimeError(f"{path.name}: {r.status_code} {r.text}")
                sweep = r.json()
                print(f"submitted {len(sel)} jobs of {path.name}: sweep {sweep['id']}",
                      file=sys.stderr, flush=True)
                for o, t in sel:
                    waiting[(sweep["id"], o["label"])] = t
        t0 = time.perf_counter()
        sweep_ids = sorted({s for s, _ in waiting})
        last = 0.0
        while waiting:
            try:
                _collect(svc, sweep_ids, waiting, docs, t0)
            except (httpx.HTTPError, OSError, ValueError) as exc:  # try again next poll
                print(f"poll failed ({type(exc).__name__}: {exc}); retrying",
                      file=sys.stderr, flush=True)
            if waiting and time.perf_counter() - last > 600:
                last = time.perf_counter()
                print(f"[{last - t0:7.0f} s] {len(waiting)} jobs left", file=sys.stderr,
                      flush=True)
            if waiting:
                time.sleep(poll)
    finally:
        svc.stop()
    return docs


def _collect(svc, sweep_ids, waiting, docs, t0):
    """Record every finished job still waiting (and drop it from `waiting`)."""
    for sid in sweep_ids:
        for job in svc.get("/v1/jobs", params={"sweep": sid, "limit": 10000}):
            key = (sid, job["params"].get("override"))
            if key not in waiting or job["state"] in ("queued", "running"):
                continue
            path, _, params, spec, digest, _ = waiting[key]
            rec = _record(svc, job, params, spec)
            doc = docs[path]
            doc["jobs"] = [r for r in doc["jobs"] if r["spec_hash"] != digest]
            doc["jobs"].append(rec)
            _write(path, doc)
            del waiting[key]
            print(f"[{time.perf_counter() - t0:7.0f} s] {path.stem}: {_label(params)} "
                  f"{job['state']} ({rec['seconds'] or 0:.0f} s); {len(waiting)} left",
                  file=sys.stderr, flush=True)
