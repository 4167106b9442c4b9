"""Golden regression: tests/golden/engine_core.json, computed by the code itself."""

import importlib.util
import json
from pathlib import Path

import pytest

_path = Path(__file__).parent / "golden" / "engine_core.py"
_spec = importlib.util.spec_from_file_location("golden_engine_core", _path)
golden = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(golden)


def test_engine_core_matches_stored_golden_values():
    stored = json.loads(golden.GOLDEN.read_text())
    now = golden.compute()
    assert set(now) == set(stored)
    for key, value in stored.items():
        assert now[key] == pytest.approx(value, rel=golden.TOLERANCE[key]), key
