"""Every code location docs/model.md names resolves: the file exists and defines the
symbol. A location is `path/to/file.py` or `path/to/file.py:symbol` (a bare `file.py:symbol`
names the one engine file of that name); in the parentheses that hold a location (or that
follow one), the other backticked names are symbols of that location's file."""

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "model.md"
LOCATION = re.compile(r"`((?:[\w.]+/)*[\w]+\.py)(?::([A-Za-z_][\w.]*))?`")
NAME = re.compile(r"`([A-Za-z_]\w*)`")


def defined(path):
    """Top-level functions, classes and assigned names, and Class.method."""
    names = set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
            if isinstance(node, ast.ClassDef):
                names.update(f"{node.name}.{n.name}" for n in node.body
                             if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)))
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            for t in node.targets if isinstance(node, ast.Assign) else [node.target]:
                if isinstance(t, ast.Name):
                    names.add(t.id)
    return names


def resolve(name):
    if "/" in name:
        return ROOT / name
    hits = [p for p in (ROOT / "engine").rglob(name) if "__pycache__" not in p.parts]
    assert len(hits) == 1, f"`{name}` names {len(hits)} engine files: give its path"
    return hits[0]


def locations(text):
    """(file, symbol or None, where) for every location and every name attached to one."""
    out = []
    for m in LOCATION.finditer(text):
        out.append((m.group(1), m.group(2), m.start()))
    for g in re.finditer(r"\(([^()]*)\)", text):
        inner, start = g.group(1), g.start(1)
        locs = list(LOCATION.finditer(inner))
        if not locs:
            tail = text[max(0, g.start() - 120):g.start()].rstrip()
            m = ([None] + list(LOCATION.finditer(tail)))[-1]
            if m is None or not tail.endswith(m.group(0)) or m.group(2):
                continue
            locs_before = [(m.group(1), -1)]
        else:
            locs_before = [(loc.group(1), loc.end()) for loc in locs]
        for n in NAME.finditer(inner):
            owner = [f for f, end in locs_before if end <= n.start()]
            assert owner, f"`{n.group(1)}` comes before the location it belongs to: " \
                          f"{inner[:80]!r}"
            out.append((owner[-1], n.group(1), start + n.start()))
    return out


def test_every_code_location_in_the_model_resolves():
    text = DOC.read_text()
    found = locations(text)
    assert len(found) > 50     # the model is written down with its code
    bad = []
    for name, symbol, at in found:
        line = text.count("\n", 0, at) + 1
        path = resolve(name)
        if not path.is_file():
            bad.append(f"line {line}: {name} does not exist")
        elif symbol and symbol not in defined(path):
            bad.append(f"line {line}: {name} defines no {symbol}")
    assert bad == []


def test_the_check_catches_a_wrong_location():
    found = locations("the step (`engine/physics/kernels/stepper.py:no_such_step`, "
                      "`servo_velocity`) and `engine/protocol/stages.py` (`plan`, `nope`)")
    assert {(f, s) for f, s, _ in found} >= {
        ("engine/physics/kernels/stepper.py", "servo_velocity"),
        ("engine/physics/kernels/stepper.py", "no_such_step"),
        ("engine/protocol/stages.py", "plan"), ("engine/protocol/stages.py", "nope")}
    assert "no_such_step" not in defined(ROOT / "engine/physics/kernels/stepper.py")
    assert "plan" in defined(ROOT / "engine/protocol/stages.py")
