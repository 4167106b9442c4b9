"""Pictures and exports: the figures of a results file (plots/, the kinds of the paper's
figures, including the wetting figure, plots/wetting.py), the figures across a sweep from
its tidy rows (sweep_plots.py: trends, maps, overlays), movies of snapshots (movie.py) and
ParaView/OVITO exports (export.py).

The top layer: it may import io, analysis and physics; nothing in physics, protocol,
analysis or io imports it. It does not count in the engine identity: a change here changes
no number.
"""
