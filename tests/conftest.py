import numpy as np
import pytest

import engine

# the paper's Table 1 (docs/model.md §2), friction as needed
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


# ---------------------------------------------------------------- database backends
# The integration suite runs on SQLite and on a real PostgreSQL server: .ci/run installs
# and starts one and sets WETDEM_REQUIRE_POSTGRES=1, so there it can never be skipped.

import contextlib
import os
import secrets

POSTGRES_ADMIN_URL = os.environ.get(
    "WETDEM_TEST_POSTGRES_URL", "postgresql+psycopg://wetdem:wetdem@127.0.0.1:5432/wetdem")


@contextlib.contextmanager
def postgres_database():
    """A fresh PostgreSQL database for one test (or module), dropped afterwards."""
    import sqlalchemy as sa

    try:
        admin = sa.create_engine(POSTGRES_ADMIN_URL, isolation_level="AUTOCOMMIT")
        with admin.connect() as conn:
            conn.exec_driver_sql("SELECT 1")
    except Exception as exc:  # no server here
        if os.environ.get("WETDEM_REQUIRE_POSTGRES") == "1":
            raise
        pytest.skip(f"no PostgreSQL server at {POSTGRES_ADMIN_URL}: {exc.__class__.__name__}")
    name = "wetdem_test_" + secrets.token_hex(4)
    with admin.connect() as conn:
        conn.exec_driver_sql(f"CREATE DATABASE {name}")
    url = sa.engine.make_url(POSTGRES_ADMIN_URL).set(database=name)
    try:
        yield url.render_as_string(hide_password=False)
    finally:
        with admin.connect() as conn:
            conn.exec_driver_sql(f"DROP DATABASE IF EXISTS {name} WITH (FORCE)")
        admin.dispose()


@pytest.fixture(params=["sqlite", "postgresql"])
def database_url(request):
    """None (SQLite in the data directory) or the URL of a fresh PostgreSQL database."""
    if request.param == "sqlite":
        yield None
    else:
        with postgres_database() as url:
            yield url


@pytest.fixture
def db(tmp_path, database_url):
    """A migrated queue database of each kind: SQLite in tmp_path, or fresh PostgreSQL."""
    from service.db import Database

    d = Database(database_url or f"sqlite:///{tmp_path / 'q.db'}")
    d.upgrade()
    yield d
    d.dispose()


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def module_database_url(request):
    if request.param == "sqlite":
        yield None
    else:
        with postgres_database() as url:
            yield url


def pytest_report_header(config):
    from service_harness import TIMEOUT_SCALE

    return (f"deadlines x{TIMEOUT_SCALE:.1f} (WETDEM_TEST_TIMEOUT_SCALE, else 2 x the load "
            f"per core)")
