import numpy as np
import pytest

import engine

# the paper's Table 1 (physics.md §0), friction as needed
PAPER = dict(kn=3e8, kt=1e8, density=2.7e6, damping=5.0)


def paper_material(friction=0.5, **kw):
    return engine.Material(**{**PAPER, "friction": friction, **kw})


def random_disks(n, seed, width=0.05, rmin=1e-3, rmax=3e-3, overlap=0.0):
    """Non-overlapping random disks (then optionally pushed together by `overlap`)."""
    rng = np.random.default_rng(seed)
    xs, ys, rs = [], [], []
    while len(xs) < n:
        r = rng.uniform(rmin, rmax)
        x, y = rng.uniform(r, width - r, 2)
        if all((x - a) ** 2 + (y - b) ** 2 >= (r + c) ** 2 for a, b, c in zip(xs, ys, rs)):
            xs.append(x)
            ys.append(y)
            rs.append(r)
    r = np.array(rs) * (1.0 + overlap)
    return np.array(xs), np.array(ys), r


@pytest.fixture(scope="session")
def packing_400():
    """A small seeded dense packing held at 0.2 MPa (built once per session)."""
    mat = paper_material(0.5)
    scene = engine.dense_packing([4e-3, 3e-3, 2e-3], [1, 1, 1], 400, 0.15, mat, seed=3,
                                 sigma_v=2e5, tolerance=1e-2)
    return scene, mat
