"""Files and specs: the experiment spec (spec.py: validation, defaults, canonical JSON and
hash; spec_limits.py; output_spec.py: the [output] section), the HDF5 results file
(results.py: write, load; lazy_results.py: read by parts) and its pandas views (frames.py),
the one HDF5 gate for files that arrive over the network (h5gate.py), exact run-state files
(state_io.py: checkpoints, stage blobs) and snapshots (snapshots.py).

It may import physics and analysis, never protocol or viz. Of it, the spec (spec.py,
output_spec.py) and the state encoding (state_io.py) count in the engine identity; the
results file's layout and the snapshot format do not.
"""
