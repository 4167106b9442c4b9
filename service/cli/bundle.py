"""`wetdem bundle SWEEP --out study.zip` (a sweep's specs, engine identity and
versions, results files, tidy table, study table, figures and a README as one RO-Crate
zip, service/client/crate.py) and `wetdem unbundle study.zip --out DIR` (unpack, verify
every hash, draw the figures again from the bundle's own files, without a service)."""

import datetime as dt
import json
import shutil
import tempfile
import zipfile
from pathlib import Path
from typing import Annotated

import typer

from .common import EXIT_BAD_INPUT, EXIT_FAILED, UrlOption, connect, err

app = typer.Typer()

FIGURE_FORMATS = ("png", "svg")
_EPOCH = (1980, 1, 1, 0, 0, 0)     # zip members' dates: the same files, the same zip


def _json(obj):
    return (json.dumps(obj, indent=1, sort_keys=True, ensure_ascii=False) + "\n").encode()


def readme(sweep, jobs, figures, provenance, created):
    study = sweep.get("study") or {}
    lines = [f"# wetdem sweep {sweep['name']} ({sweep['id']})", ""]
    if study.get("notes"):
        lines += [study["notes"], ""]
    ok = sum(1 for j in jobs if j["state"] == "succeeded")
    lines += [
        f"Bundled {created} by `wetdem bundle`: {len(jobs)} jobs ({ok} succeeded) varying "
        f"{', '.join(sweep['varied']) or 'nothing'}; engine wetdem "
        f"{provenance.get('wetdem', '?')}, identity {provenance.get('engine_identity', '?')}"
        f" (numpy {provenance.get('numpy', '?')}, numba {provenance.get('numba', '?')}, "
        f"Python {provenance.get('python', '?')}).", "",
        "- `ro-crate-metadata.json`: the RO-Crate 1.1 description of every file "
        "(sizes, SHA-256)",
        "- `specs/<job>.json`: each job's canonical spec (its SHA-256 is the spec hash)",
        "- `results/<sha256>.h5`: the results files (HDF5; jobs sharing a result share a "
        "file); `jobs.json` maps jobs to specs and results",
        "- `tidy.csv`, `tidy.json`: one row per job and wetting stress",
        "- `sweep.json`, `study.json`: the sweep and its study table",
        "- `figures/`: " + ", ".join(f["name"] for f in figures) +
        " (PNG and SVG, as the service drew them; `figures/recipe.json` their options)",
        "", "Verify and draw the figures again from these files (no service needed; the "
        "same bytes with the same matplotlib):", "",
        "    wetdem unbundle THIS.zip --out DIR", "",
        "Any RO-Crate reader opens `ro-crate-metadata.json`.", ""]
    return "\n".join(lines).encode()


@app.command()
def bundle(
    sweep: Annotated[str, typer.Argument(metavar="SWEEP", help="the sweep's ID (s…)")],
    out: Annotated[Path, typer.Option("--out", help="the zip to write, e.g. study.zip")],
    url: UrlOption = None,
):
    """Write a sweep as one RO-Crate zip: every spec, the engine identity and versions,
    the results files, the tidy CSV, the study table, the sweep figures and a README."""
    from ..client.crate import metadata

    files = {}        # name → bytes, or the Path of a downloaded results file
    with connect(url) as c, tempfile.TemporaryDirectory() as tmp:
        s = c.sweep(sweep)
        rows = c.sweep_rows(sweep)
        order = {jid: k for k, jid in enumerate(dict.fromkeys(r["job_id"] for r in rows))}
        jobs = sorted(c.jobs(sweep=sweep, limit=100_000),
                      key=lambda j: (order.get(j["id"], len(order)), j["created_at"] or "",
                                     j["id"]))
        listed, provenance = [], {}
        for j in jobs:
            spec_name = f"specs/{j['id']}.json"
            files[spec_name] = _json(c.job(j["id"])["spec"])
            entry = {k: j.get(k) for k in ("id", "state", "params", "spec_hash",
                                           "engine_version", "reused_from")}
            entry["spec"] = spec_name
            if j["state"] == "succeeded":
                path, digest, _n = c.download(j["id"], Path(tmp) / f"{j['id']}.h5")
                name = f"results/{digest}.h5"
                if name not in files:
                    files[name] = path
                    provenance = provenance or _provenance(path)
                entry["results"] = name
            listed.append(entry)
        files["jobs.json"] = _json(listed)
        files["sweep.json"] = _json({k: s.get(k) for k in (
            "id", "name", "n_jobs", "varied", "replicates", "counts", "created_at")})
        if s.get("study") is not None:
            files["study.json"] = _json(s["study"])
        files["tidy.json"] = _json(rows)
        files["tidy.csv"] = c.sweep_results_csv(sweep).encode()
        figures = []
        for name in c.sweep_plot_index(sweep)["main"]:
            for fmt in FIGURE_FORMATS:
                files[f"figures/{name}.{fmt}"] = c.sweep_plot(sweep, name, fmt)
            figures.append({"name": name, "x": "sigma_v_mpa", "by": None,
                            "formats": list(FIGURE_FORMATS)})
        files["figures/recipe.json"] = _json({"figures": figures, "size": None,
                                              "dpi": None, "style": None})
        created = dt.datetime.now(dt.timezone.utc).date().isoformat()
        files["README.md"] = readme(s, listed, figures, provenance, created)
        meta = metadata(files, s, provenance, created)
        size = _write_zip(out, {"ro-crate-metadata.json": _json(meta), **files})
    err(f"wrote {out}: {len(listed)} jobs, {sum(n.startswith('results/') for n in files)} "
        f"results files, {len(figures)} figures ({size / 1e6:.1f} MB)")
    typer.echo(str(out))


def _write_zip(out, files):
    """Write the zip whole or not at all (out.tmp, then renamed); returns its size."""
    out = Path(out)
    tmp = out.with_name(out.name + ".tmp")
    try:
        with zipfile.ZipFile(tmp, "w") as z:
            for name, data in files.items():
                info = zipfile.ZipInfo(name, _EPOCH)
                info.compress_type = zipfile.ZIP_DEFLATED
                with z.open(info, "w") as dst:
                    if isinstance(data, Path):
                        with open(data, "rb") as src:
                            shutil.copyfileobj(src, dst, 1 << 20)
                    else:
                        dst.write(data)
        tmp.replace(out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return out.stat().st_size


def _provenance(path):
    import h5py

    with h5py.File(path, "r") as f:
        return {k: (v.decode() if isinstance(v, bytes) else
                    v.item() if hasattr(v, "item") else v)
                for k, v in f["provenance"].attrs.items()}


@app.command()
def unbundle(
    file: Annotated[Path, typer.Argument(help="a bundle written by `wetdem bundle`")],
    out: Annotated[Path, typer.Option("--out", help="the directory to unpack into")],
):
    """Unpack a bundle, verify every file's SHA-256 and draw its figures again from its
    own files (no service); exit 1 if anything differs."""
    from ..client.crate import BundleError, reproduce, safe_name, verify

    try:
        with zipfile.ZipFile(file) as z:
            names = [safe_name(n) for n in z.namelist()]
            out.mkdir(parents=True, exist_ok=True)
            for n in names:
                target = out / n
                target.parent.mkdir(parents=True, exist_ok=True)
                target.write_bytes(z.read(n))
        verify(out)
    except (zipfile.BadZipFile, OSError) as exc:
        err(f"error: {file} is not a readable bundle: {exc}")
        raise typer.Exit(EXIT_BAD_INPUT)
    except BundleError as exc:
        err(f"error: {file}: {exc}")
        raise typer.Exit(EXIT_FAILED)
    report = reproduce(out, out / "reproduced")
    for target, same in report:
        typer.echo(f"{'same' if same else 'DIFFERENT'}\t{target}")
    bad = [t for t, same in report if not same]
    if bad:
        err(f"error: {len(bad)} of {len(report)} figures drawn again differ from the "
            f"bundled ones (another matplotlib or font?): {', '.join(bad)}")
        raise typer.Exit(EXIT_FAILED)
    err(f"unpacked {file} into {out}: every hash verified, {len(report)} figures drawn "
        f"again from its files into {out / 'reproduced'}, byte for byte the same")
