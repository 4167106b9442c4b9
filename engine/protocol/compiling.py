"""Compiling the kernels before a run's first stage: `kernels_compiled` says whether this
process has them, `warm_up` compiles them (or loads them from numba's disk cache) on two
disks, so that the phase "compiling kernels" is what takes the time, not the first stage's
first step. With threads > 1 they include the parallel step, which a one-thread run
never compiles or loads.
"""


def kernels_compiled(threads=1):
    from ..physics.kernels import stepper

    if threads > 1:
        from ..physics.kernels import parallel

        if not parallel.run_steps_parallel.signatures:
            return False
    return bool(stepper.run_steps.signatures)


def warm_up(spec, threads=1):
    """Compile (or load from numba's disk cache) the kernels on two disks, so that the
    phase "compiling kernels" is what takes the time, not the first stage's first step;
    threads > 1: the parallel step's too."""
    from ..physics.dynamics import advance
    from ..physics.material import Servo
    from .stages import dry_material
    from ..physics.scene import Scene

    s = Scene([0.01, 0.0205], [0.01, 0.01], [0.005, 0.005], box=(0, 0.04, 0, 0.04))
    advance(s, dry_material(spec), 2, servo=Servo(1e5))
    if threads > 1:
        advance(s, dry_material(spec), 2, servo=Servo(1e5), threads=threads)
