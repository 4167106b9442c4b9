"""wetdem's engine: a verified 2D disk DEM (numba) for oedometer wetting studies.

Public scripting API (SI units throughout; see README "Scripting the engine"):
Material, Scene, Servo, advance, contacts, wall_contacts, wall_forces, energy,
safe_dt, sigma_v, settle, unbalanced_force_ratio, dense_packing, load_csv, save_csv,
spatial_sort; and `run` (engine.run), `results`, `ENGINE_IDENTITY`.

By role, each package importing only those below it: physics/ (the state, contact law,
kernels, stepping, equilibrium, specimens, breakage) at the bottom, analysis/ (with the
summary building) beside it, io/ (specs, results and state files, snapshots) above both,
protocol/ (the stages and their machinery, `run`) above io, viz/ (figures, movies,
exports) on top. identity.py digests the code that computes numbers; the other modules
at this level are the old import paths, each the moved module itself.
"""

from .physics.dynamics import (advance, contacts, critical_dt, energy, masses, safe_dt,
                               sigma_v, wall_contacts, wall_forces)
from .physics.equilibrium import Settled, settle, unbalanced_force_ratio
from .physics.material import Material, Servo
from .physics.scene import Scene
from .physics.specimen import (counts_from_fractions, dense_packing, load_csv, save_csv,
                               spatial_sort)

__version__ = "0.1.0"

__all__ = [
    "Material", "Scene", "Servo", "Settled", "advance", "contacts", "counts_from_fractions",
    "critical_dt", "dense_packing", "energy", "load_csv", "masses", "safe_dt", "save_csv",
    "settle", "sigma_v", "spatial_sort", "unbalanced_force_ratio", "wall_contacts",
    "wall_forces",
]

from .protocol.run import run  # noqa: E402  (the protocol entry point, after the core API)
from .io import results  # noqa: E402
from .identity import ENGINE_IDENTITY  # noqa: E402  (version + digest of the engine source)

__all__ += ["ENGINE_IDENTITY", "results", "run"]
