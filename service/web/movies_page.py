"""The job page's movies: one player per snapshot series of the results file.

Each card holds a <video data-movie="…/movie.mp4?…"> (a GIF <img> where the browser
cannot play H.264); `static/movie.js` asks the movie route for each in turn, shows
"rendering" while it answers 202 and plays the movie once it answers 200, so opening
a page starts at most one render at a time. The "ParaView files" link (data-export)
works the same way: a click asks the export route until it answers 200, then downloads
the zip.
"""

from html import escape
from pathlib import Path
from urllib.parse import quote, urlencode


def _title(group):
    if group.startswith("wet_"):
        return f"Wetting at {float(group[4:-3]):g} MPa"
    return {"compress": "Compression ramp", "reference": "Reference compression"}.get(
        group, group)


def _query(group):
    if group.startswith("wet_"):
        return {"stage": "wet", "sigma": f"{float(group[4:-3]):g}"}
    return {"stage": group}


def movies_section(job_id, result_path, version):
    """The "Movies" section of a job page, or "" when the results hold no snapshots."""
    from engine.io import snapshots

    try:
        groups = snapshots.groups(Path(result_path))
    except (OSError, KeyError):
        return ""
    if not groups:
        return ""
    q = quote(job_id)
    cards = []
    for group, n in groups.items():
        query = urlencode({**_query(group), "force_chains": "true"})
        mp4 = f"/v1/jobs/{q}/movie.mp4?{query}"
        gif = f"/v1/jobs/{q}/movie.gif?{query}"
        cards.append(
            f'<figure class="card movie"><video controls muted loop playsinline '
            f'preload="none" width="640" data-movie="{escape(mp4)}" '
            f'data-gif="{escape(gif)}"></video><figcaption>{escape(_title(group))}: '
            f'{n} snapshots, disks coloured by size, force chains '
            f'<span class="movie-state" data-movie-state>waiting</span> · '
            f'<a href="{escape(mp4)}">MP4</a> · <a href="{escape(gif)}">GIF</a> · '
            f'<a href="/v1/jobs/{q}/export?{urlencode({"format": "vtk", **_query(group)})}"'
            f' data-export>ParaView files</a> <span class="movie-state" data-export-state>'
            f'</span><code>{escape(group)}</code></figcaption></figure>')
    return (f'<h2>Movies</h2><div class="figures movies">{"".join(cards)}</div>'
            f'<script src="/static/movie.js?v={escape(version)}" defer></script>')
