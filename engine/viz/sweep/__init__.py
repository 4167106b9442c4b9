"""The sweep figures by role (engine.viz.sweep_plots names and renders them): common.py
(records, names and units, the fold over replicates, the axes), trend.py, overlay.py,
maps.py."""
