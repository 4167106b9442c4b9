"""numba compiles once: a second process loads every kernel from the on-disk cache."""

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

SCRIPT = """
import json, engine
from engine.physics.kernels import stepper
mat = engine.Material(3e8, 1e8, 0.5, 2.7e6, 5.0)
s = engine.Scene([0.01, 0.0205], [0.01, 0.01], [0.005, 0.005], box=(0, 0.04, 0, 0.04))
engine.advance(s, mat, 10, servo=engine.Servo(1e5))
d = stepper.run_steps
print(json.dumps({"hits": sum(d.stats.cache_hits.values()),
                  "misses": sum(d.stats.cache_misses.values())}))
"""


def test_second_process_loads_kernels_from_cache(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path), PYTHONPATH=str(ROOT))
    runs = [json.loads(subprocess.run([sys.executable, "-c", SCRIPT], env=env, check=True,
                                      capture_output=True, text=True).stdout)
            for _ in range(2)]
    assert runs[0]["misses"] >= 1       # the first process compiled
    assert runs[1] == {"hits": 1, "misses": 0}  # the second did not
    assert any(tmp_path.rglob("*.nbi"))


def test_the_kernel_cache_follows_every_physics_source(tmp_path):
    # numba's own check sees only the defining file: a law inlined from another file
    # must move the cache to a fresh folder when it changes
    import shutil

    from engine.physics import _jit

    tree = tmp_path / "physics"
    shutil.copytree(ROOT / "engine" / "physics", tree,
                    ignore=shutil.ignore_patterns("__pycache__"))
    before = _jit.sources_digest(tree)
    assert before == _jit.sources_digest(ROOT / "engine" / "physics")
    law = tree / "kernels" / "contact_law.py"
    law.write_text(law.read_text() + "\n# an edit\n")
    assert _jit.sources_digest(tree) != before
    import numba
    assert numba.config.CACHE_DIR == _jit.cache_dir()
    assert _jit.cache_dir("/c").startswith("/c/wetdem-physics-")
