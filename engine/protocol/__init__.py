"""The oedometer protocol and its stage machinery: the stages (specimen, compression ramp,
wetting by lubrication or breakage, reference curve) and the plan they form (stages.py), the
stages' content keys (stage_keys.py), the runner that takes each stage from its input state
or from a stage cache (stage_runner.py, stage_cache.py), independent branches in parallel
processes (branches.py), the work budget (budget.py), progress (progress.py), a stop
asked for from outside (stopping.py: checkpoint at the next check, then stop) and
`engine.run` (run.py).

It may import physics, analysis and io (specs, state files, snapshots, results files), never
viz. Everything in it counts in the engine identity.
"""
