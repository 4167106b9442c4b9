"""Local engine commands: `pack`, `run`, the local half of `plot`, `version`."""

import json
import signal
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer

from .common import EXIT_BAD_INPUT, EXIT_FAILED, floats, load_file
from .progress import progress_printer
from .tables import print_summary

app = typer.Typer()


@app.command()
def pack(
    out: Annotated[Path, typer.Option("-o", "--out", help="write the specimen CSV here")],
    radii_mm: Annotated[str, typer.Option(help="disk radii [mm], comma-separated")] = "4,3,2",
    fractions: Annotated[str, typer.Option(help="number fractions, comma-separated")] = "1,1,1",
    count: Annotated[int, typer.Option(help="number of disks")] = 400,
    width_mm: Annotated[float, typer.Option(help="box width [mm]")] = 150.0,
    seed: Annotated[int, typer.Option(help="random seed")] = 1,
    friction: Annotated[float, typer.Option(help="inter-particle friction μ")] = 1.482,
    sigma_v_mpa: Annotated[float, typer.Option(help="vertical stress to compact to [MPa]")] = 0.4,
    kn_n_per_m: Annotated[float, typer.Option(help="normal contact stiffness [N/m]")] = 3e8,
    kt_n_per_m: Annotated[float, typer.Option(help="tangential contact stiffness [N/m]")] = 1e8,
    density_kg_m3: Annotated[float, typer.Option(help="density (mass-scaled) [kg/m³]")] = 2.7e6,
    damping_per_s: Annotated[float, typer.Option(help="global damping α [1/s]")] = 5.0,
    tolerance: Annotated[float, typer.Option(
        help="equilibrium tolerance (docs/model.md §7)")] = 1e-3,
    as_json: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
):
    """Generate a seeded dense specimen, compacted by the servo platen to σv, as CSV."""
    import engine
    from engine.analysis import coordination, void_ratio, wall_stresses

    try:
        mat = engine.Material(kn=kn_n_per_m, kt=kt_n_per_m, friction=friction,
                              density=density_kg_m3, damping=damping_per_s)
        radii = [r * 1e-3 for r in floats(radii_mm, "radii-mm")]
        fr = floats(fractions, "fractions")
        t0 = time.perf_counter()
        typer.echo(f"packing {count} disks in a {width_mm:g} mm wide box, compacting to "
                   f"{sigma_v_mpa:g} MPa ...", err=True)
        scene = engine.dense_packing(radii, fr, count, width_mm * 1e-3, mat, seed=seed,
                                     sigma_v=sigma_v_mpa * 1e6, tolerance=tolerance)
    except ValueError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(EXIT_BAD_INPUT)
    seconds = time.perf_counter() - t0
    out.parent.mkdir(parents=True, exist_ok=True)
    engine.save_csv(scene, out)
    sv, sh, k0 = wall_stresses(engine.wall_forces(scene, mat), scene.width, scene.height)
    c = engine.contacts(scene, mat)
    w = engine.wall_contacts(scene, mat)
    result = {
        "out": str(out), "n_particles": scene.n, "width_mm": scene.width * 1e3,
        "height_mm": scene.height * 1e3, "e": void_ratio(scene.r, scene.width, scene.height),
        "sigma_v_mpa": sv / 1e6, "sigma_h_mpa": sh / 1e6, "k0": k0,
        "coordination": coordination(c["i"], c["j"], scene.n, w["p"]),
        "steps": scene.steps, "simulated_s": scene.t, "wall_s": seconds,
    }
    if as_json:
        typer.echo(json.dumps(result, indent=2))
    else:
        for k, v in result.items():
            typer.echo(f"{k:>14}  {v:.6g}" if isinstance(v, float) else f"{k:>14}  {v}")


@app.command()
def run(
    spec: Annotated[Path, typer.Argument(help="experiment spec, TOML or JSON")],
    out: Annotated[Path, typer.Option("-o", "--out", help="HDF5 results file")],
    checkpoint: Annotated[Path | None, typer.Option(
        help="checkpoint file: resume from it if present (default: OUT.ckpt)")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print the summary as JSON")] = False,
    cache: Annotated[Path | None, typer.Option(
        "--cache", help="stage cache directory: reuse the stage states stored there, "
                        "store every stage computed")] = None,
    cache_bytes: Annotated[int, typer.Option(
        "--cache-bytes", min=1, help="size cap of --cache (least recently used entries "
                                     "go first)")] = 10 * 1024 ** 3,
    branches: Annotated[int, typer.Option(
        "--branches", min=1, help="processes for the independent branches (wetting "
                                  "stresses, reference curve)")] = 1,
):
    """Run one experiment locally: compression, wetting, analysis; write OUT (HDF5)."""
    import engine
    from engine.io.spec import SpecError, load_spec

    data = load_file(spec, missing="no such spec file")
    try:
        experiment = load_spec(data)
    except SpecError as exc:
        typer.echo(f"error: bad spec {spec}:", err=True)
        for path, msg in exc.errors:
            typer.echo(f"  {path or '(spec)'}: {msg}", err=True)
        raise typer.Exit(EXIT_BAD_INPUT)
    out.parent.mkdir(parents=True, exist_ok=True)
    ckpt = checkpoint if checkpoint is not None else out.with_name(out.name + ".ckpt")
    try:
        store = None
        if cache is not None:
            from engine.protocol.stage_cache import DirStageStore

            store = DirStageStore(cache, max_bytes=cache_bytes)
        with _sigterm_as_sigint():
            summary = engine.run(experiment, out, progress=progress_printer(),
                                 checkpoint=ckpt, stage_cache=store,
                                 branch_workers=branches)
    except ValueError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(EXIT_BAD_INPUT)
    except KeyboardInterrupt:
        if ckpt.exists():
            typer.echo(f"interrupted; resume with the same command (checkpoint {ckpt})",
                       err=True)
        else:
            typer.echo("interrupted before the first checkpoint; the same command starts "
                       "over", err=True)
        raise typer.Exit(EXIT_FAILED)
    if as_json:
        typer.echo(json.dumps(summary, indent=2))
    else:
        print_summary(summary)


@contextmanager
def _sigterm_as_sigint():
    """Batch schedulers stop a job with SIGTERM: treat it as Ctrl-C (KeyboardInterrupt;
    the run stops, its checkpoint stays resumable)."""
    def interrupt(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def plot_local(results_file: Path, out: Path, formats=("png",), style=None):
    """`wetdem plot FILE`: the figures of a local results file."""
    from engine.io import results
    from engine.viz import plots

    if not results_file.is_file():
        typer.echo(f"error: no such results file: {results_file}", err=True)
        raise typer.Exit(EXIT_BAD_INPUT)
    try:
        res = results.load(results_file)
    except (OSError, KeyError) as exc:
        typer.echo(f"error: {results_file} is not a wetdem results file ({exc})", err=True)
        raise typer.Exit(EXIT_BAD_INPUT)
    for path in plots.write_all(res, out, formats, **(style or {})):
        typer.echo(str(path))


@app.command()
def version():
    """Print the wetdem version."""
    import engine

    typer.echo(engine.__version__)
