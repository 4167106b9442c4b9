"""Compiling the kernels before a run's first stage: `kernels_compiled` says whether this
process has them, `warm_up` compiles them (or loads them from numba's disk cache) on two
disks, so that the phase "compiling kernels" is what takes the time, not the first stage's
first step.
"""


def kernels_compiled():
    from ..physics.kernels import stepper

    return bool(stepper.run_steps.signatures)


def warm_up(spec):
    """Compile (or load from numba's disk cache) the kernels on two disks, so that the
    phase "compiling kernels" is what takes the time, not the first stage's first step."""
    from ..physics.dynamics import advance
    from ..physics.material import Servo
    from .stages import dry_material
    from ..physics.scene import Scene

    s = Scene([0.01, 0.0205], [0.01, 0.01], [0.005, 0.005], box=(0, 0.04, 0, 0.04))
    advance(s, dry_material(spec), 2, servo=Servo(1e5))
