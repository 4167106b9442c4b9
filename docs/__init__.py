"""Makes docs/conftest.py the module `docs.conftest`, so that it never shadows
tests/conftest.py (both would be the module `conftest` otherwise)."""
