"""A study as one citable object: the RO-Crate 1.1 (ro-crate-metadata.json, JSON-LD)
of a sweep bundle, its checks and the sweep figures drawn again from the bundle's own
files. `wetdem bundle` (service/cli/bundle.py) gathers the files; nothing here talks
to the service.

The bundle's files: specs/<job>.json (each job's canonical spec), results/<sha256>.h5
(each results file once), jobs.json (every job: state, params, spec, results file),
sweep.json (the sweep: name, varied paths, counts), study.json (its study table, if
any), tidy.csv and tidy.json (the tidy rows, as GET /v1/sweeps/{id}/results gives them),
figures/<name>.png|svg (as the figure routes drew them) with figures/recipe.json (the
options of each), README.md.
"""

import hashlib
import json
import posixpath
from pathlib import Path

CONTEXT = "https://w3id.org/ro/crate/1.1/context"
PROFILE = "https://w3id.org/ro/crate/1.1"
METADATA = "ro-crate-metadata.json"
FORMATS = {".json": "application/json", ".csv": "text/csv", ".h5": "application/x-hdf5",
           ".png": "image/png", ".svg": "image/svg+xml", ".pdf": "application/pdf",
           ".md": "text/markdown"}
ABOUT = {"README.md": "what the bundle holds and how to reproduce its figures",
         "sweep.json": "the sweep: name, varied parameters, job counts",
         "study.json": "the study table: display names and units, replicates, notes",
         "jobs.json": "every job: id, state, varied parameters, spec and results file",
         "tidy.csv": "the tidy table: one row per job and wetting stress",
         "tidy.json": "the tidy rows as JSON (what the figures are drawn from)",
         "figures/recipe.json": "the options each figure was drawn with"}
VERSIONS = ("wetdem", "engine_identity", "git_revision", "numba", "numpy", "h5py", "python")


class BundleError(ValueError):
    pass


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _digest(data):
    """(size, sha256) of bytes or of a file (a Path, read in blocks)."""
    if not isinstance(data, Path):
        return len(data), sha256(data)
    h, n = hashlib.sha256(), 0
    with open(data, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
            n += len(block)
    return n, h.hexdigest()


def _file_entity(name, data, description=None):
    ext = Path(name).suffix
    size, digest = _digest(data)
    e = {"@id": name, "@type": "File", "name": Path(name).name,
         "encodingFormat": FORMATS.get(ext, "application/octet-stream"),
         "contentSize": str(size), "sha256": digest}
    if description or name in ABOUT:
        e["description"] = description or ABOUT[name]
    return e


def metadata(files, sweep, provenance, created, descriptions=None):
    """The ro-crate-metadata.json dict: `files` {name: bytes or Path} (every file of the
    bundle), `sweep` (the sweep record), `provenance` (a results file's provenance
    attributes: engine identity and versions), `created` (ISO 8601 date)."""
    descriptions = descriptions or {}
    engine = {"@id": "#wetdem", "@type": "SoftwareApplication", "name": "wetdem",
              "description": "2D DEM of wetting-induced collapse in an oedometer",
              "version": str(provenance.get("wetdem", "unknown")),
              "identifier": str(provenance.get("engine_identity", "unknown"))}
    if provenance.get("git_revision"):
        engine["softwareVersion"] = str(provenance["git_revision"])
    deps = []
    for name in ("numpy", "numba", "h5py", "python"):
        if provenance.get(name):
            deps.append({"@id": f"#{name}", "@type": "SoftwareApplication", "name": name,
                         "version": str(provenance[name])})
    engine["softwareRequirements"] = [{"@id": d["@id"]} for d in deps]
    entities = [_file_entity(n, files[n], descriptions.get(n)) for n in sorted(files)]
    specs = [{"@id": n} for n in sorted(files) if n.startswith("specs/")]
    results = [{"@id": n} for n in sorted(files) if n.startswith("results/")]
    root = {"@id": "./", "@type": "Dataset", "name": f"wetdem sweep {sweep['name']}",
            "description": (sweep.get("study") or {}).get("notes") or
            f"the specs, results, tidy table and figures of wetdem sweep {sweep['id']} "
            f"({sweep['n_jobs']} jobs varying {', '.join(sweep['varied']) or 'nothing'})",
            "identifier": sweep["id"], "datePublished": created,
            "hasPart": [{"@id": e["@id"]} for e in entities],
            "mentions": [{"@id": "#run"}]}
    run = {"@id": "#run", "@type": "CreateAction", "name": f"the jobs of sweep {sweep['id']}",
           "instrument": {"@id": "#wetdem"}, "object": specs, "result": results}
    descriptor = {"@id": METADATA, "@type": "CreativeWork",
                  "conformsTo": {"@id": PROFILE}, "about": {"@id": "./"}}
    return {"@context": CONTEXT,
            "@graph": [descriptor, root, *entities, engine, *deps, run]}


def check_metadata(meta):
    """Problems (a list of texts) of an RO-Crate 1.1 metadata dict: its context, the
    metadata descriptor and root Dataset, unique @ids, every reference defined, every
    data file in the root's hasPart."""
    problems = []
    if meta.get("@context") != CONTEXT:
        problems.append(f"@context is not {CONTEXT}")
    graph = meta.get("@graph")
    if not isinstance(graph, list):
        return problems + ["no @graph list"]
    ids = [e.get("@id") for e in graph]
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        problems.append(f"@ids given twice: {', '.join(map(str, dup))}")
    by_id = {e.get("@id"): e for e in graph}
    desc = by_id.get(METADATA, {})
    if desc.get("@type") != "CreativeWork" or desc.get("about") != {"@id": "./"} or \
            (desc.get("conformsTo") or {}).get("@id") != PROFILE:
        problems.append("the metadata descriptor must be a CreativeWork about ./ that "
                        "conformsTo " + PROFILE)
    root = by_id.get("./", {})
    if root.get("@type") != "Dataset":
        problems.append("the root ./ must be a Dataset")
    for key in ("name", "description", "datePublished"):
        if not root.get(key):
            problems.append(f"the root Dataset has no {key}")

    def refs(node):
        if isinstance(node, dict):
            if set(node) == {"@id"}:
                yield node["@id"]
            for v in node.values():
                yield from refs(v)
        elif isinstance(node, list):
            for v in node:
                yield from refs(v)

    for e in graph:
        for key, v in e.items():
            if key == "@id":
                continue
            for r in refs(v):
                if r not in by_id and not r.startswith(("http://", "https://")):
                    problems.append(f"{e.get('@id')}.{key} refers to {r}, not in @graph")
    parts = {p.get("@id") for p in root.get("hasPart", [])}
    for e in graph:
        if e.get("@type") == "File":
            if e["@id"] not in parts:
                problems.append(f"{e['@id']} is not in the root's hasPart")
            if not e.get("encodingFormat"):
                problems.append(f"{e['@id']} has no encodingFormat")
    return problems


def safe_name(name):
    """A zip member name that stays inside the directory it is unpacked into."""
    norm = posixpath.normpath(name)
    if name.startswith("/") or norm.startswith("..") or "\\" in name or norm != name:
        raise BundleError(f"refusing the bundle member {name!r} (outside the bundle)")
    return name


def verify(root: Path):
    """Check an unpacked bundle: its metadata (check_metadata) and every File entity's
    size and sha256. Returns the metadata dict; BundleError naming what is wrong."""
    try:
        meta = json.loads((root / METADATA).read_text())
    except (OSError, ValueError) as exc:
        raise BundleError(f"no readable {METADATA}: {exc}") from None
    problems = check_metadata(meta)
    for e in meta.get("@graph", []):
        if e.get("@type") != "File":
            continue
        p = root / safe_name(e["@id"])
        if not p.is_file():
            problems.append(f"{e['@id']} is listed but missing")
            continue
        size, digest = _digest(p)
        if e.get("sha256") and digest != e["sha256"]:
            problems.append(f"{e['@id']}: sha256 {digest} is not the listed {e['sha256']}")
        if e.get("contentSize") and str(size) != e["contentSize"]:
            problems.append(f"{e['@id']}: {size} bytes, not {e['contentSize']}")
    if problems:
        raise BundleError("; ".join(problems))
    return meta


def curves_from_results(root: Path, jobs):
    """{job id: compression curve} from the bundle's results files, in the order of
    the sweep's jobs (what the overlay figure draws)."""
    import h5py

    from ..contract.summary_check import stored

    out = {}
    for j in jobs:
        if not j.get("results"):
            continue
        with h5py.File(root / safe_name(j["results"]), "r") as f:
            raw = f["summary"][()]
        summary = stored(raw.decode() if isinstance(raw, bytes) else str(raw))
        curve = stored({"compression": summary.get("compression")}).get("compression") or {}
        sv, e = curve.get("sigma_v_mpa"), curve.get("e")
        if isinstance(sv, list) and isinstance(e, list) and len(sv) == len(e):
            out[j["id"]] = curve
    return out


def reproduce(root: Path, out: Path):
    """Draw every figure of figures/recipe.json again from the bundle's own files
    (tidy.json, sweep.json, study.json, the results files) into `out`; returns
    [(name, same bytes as the bundled figure?)]."""
    from engine.viz import sweep_plots

    from ..contract.study import replicate_dims

    recipe = json.loads((root / "figures" / "recipe.json").read_text())
    rows = json.loads((root / "tidy.json").read_text())
    sweep = json.loads((root / "sweep.json").read_text())
    jobs = json.loads((root / "jobs.json").read_text())
    study_file = root / "study.json"
    study = json.loads(study_file.read_text()) if study_file.is_file() else None
    varied = sweep["varied"]
    with_results = {j["id"]: None for j in jobs if j.get("results")}
    curves = None
    out.mkdir(parents=True, exist_ok=True)
    report = []
    for item in recipe["figures"]:
        name = item["name"]
        if name == "compression_overlay":
            curves = curves if curves is not None else curves_from_results(root, jobs)
            given = curves
        else:
            given = with_results
        options = {"x": item["x"], "by": item["by"], "size": None, "style": None,
                   "display": (study or {}).get("display"),
                   "replicates": replicate_dims(study, varied)}
        for fmt in item["formats"]:     # a fresh figure per format, as the route draws
            data = sweep_plots.render(name, rows, varied, fmt, given, dpi=None, **options)
            target = f"figures/{name}.{fmt}"
            (out / target).parent.mkdir(parents=True, exist_ok=True)
            (out / target).write_bytes(data)
            report.append((target, (root / target).read_bytes() == data))
    return report
