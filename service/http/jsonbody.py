"""Checks of a JSON request body before FastAPI parses and pydantic validates it.

`problems(raw, max_depth)` returns (loc, message) pairs, [] for an acceptable body:
nesting deeper than `max_depth` (found by a scan that never recurses, so no
RecursionError can surface), NaN / Infinity / numbers that overflow a double (1e400),
and lone surrogates (\\ud800) anywhere, keys included. Every loc starts with "body" and
names the place, as FastAPI's 422s do; no message echoes the raw value.
"""

import json
import math
import re

import numpy as np

# a JSON string token (the body is valid UTF-8 by then; escapes kept as they are)
_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"', re.S)
_TOKEN = re.compile(rb'"(?:[^"\\]|\\.)*"|[\[\]{}:,]', re.S)
_NOT_BRACKETS = bytes(b for b in range(256) if b not in b"[]{}")
_SURROGATE = re.compile("[\ud800-\udfff]")


class BadJSON(ValueError):
    pass


def depth_and_offset(raw: bytes, limit: int):
    """(deepest nesting, offset of the first bracket past `limit` or -1), without
    recursion: strings are blanked, the brackets summed as +1 / -1."""
    blanked = _STRING.sub(lambda m: b'"' + b" " * (len(m.group()) - 2) + b'"', raw)
    brackets = blanked.translate(None, _NOT_BRACKETS)
    if not brackets:
        return 0, -1
    arr = np.frombuffer(brackets, dtype=np.uint8)
    depth = np.cumsum(np.where((arr == ord("[")) | (arr == ord("{")), 1, -1))
    deepest = int(depth.max())
    if deepest <= limit:
        return deepest, -1
    k = int(np.argmax(depth > limit))        # the k-th bracket of the body
    positions = [m.start() for m in re.finditer(rb"[\[\]{}]", blanked)]
    return deepest, positions[k]


def path_at(raw: bytes, offset: int):
    """The loc (keys and indices) of the value that opens at `offset`, by a flat token
    walk over the text before it."""
    stack = []      # per open container: ["obj", key] or ["arr", index]
    last_string = None
    for m in _TOKEN.finditer(raw, 0, offset + 1):
        tok = m.group()
        if m.start() == offset:
            break
        if tok in (b"{", b"["):
            stack.append(["obj", None] if tok == b"{" else ["arr", 0])
        elif tok in (b"}", b"]"):
            if stack:
                stack.pop()
        elif tok == b":":
            if stack and stack[-1][0] == "obj":
                stack[-1][1] = last_string
        elif tok == b",":
            if stack and stack[-1][0] == "arr":
                stack[-1][1] += 1
        else:
            last_string = tok
    loc = ["body"]
    for kind, at in stack:
        if kind == "arr":
            loc.append(at)
        elif at is not None:
            try:
                loc.append(json.loads(at))
            except ValueError:
                loc.append("?")
    return loc


def _walk(value):
    """(loc, message) for every non-finite number and lone surrogate, iteratively."""
    out = []
    todo = [(["body"], value)]
    while todo and len(out) < 20:
        loc, v = todo.pop()
        if isinstance(v, float):
            if not math.isfinite(v):
                out.append((loc, "must be a finite number, within ±1.8e308"))
        elif isinstance(v, str):
            if _SURROGATE.search(v):
                out.append((loc, "contains a lone surrogate (\\ud800-\\udfff), which is "
                                 "not text"))
        elif isinstance(v, dict):
            for k, x in v.items():
                if _SURROGATE.search(k):
                    out.append((loc, "a key contains a lone surrogate (\\ud800-\\udfff), "
                                     "which is not text"))
                    continue
                todo.append((loc + [k], x))
        elif isinstance(v, list):
            todo.extend((loc + [i], x) for i, x in enumerate(v))
    return sorted(out, key=lambda e: [str(p) for p in e[0]])


def _int(s):
    if len(s.lstrip("-")) > 308:
        return math.inf          # cannot be a double either: refused as non-finite
    return int(s)


def problems(raw: bytes, max_depth: int):
    """(loc, message) pairs for a body that must not reach the routes; [] if fine."""
    deepest, offset = depth_and_offset(raw, max_depth)
    if offset >= 0:
        return [(path_at(raw, offset), f"nested deeper than {max_depth} levels "
                                       f"(this body nests {deepest} deep)")]
    try:
        value = json.loads(raw, parse_int=_int)
    except UnicodeDecodeError:
        return [(["body"], "the body is not UTF-8 text")]
    except ValueError as exc:
        pos = getattr(exc, "pos", None)
        where = f" at character {pos}" if pos is not None else ""
        return [(["body"], f"not valid JSON{where}: {getattr(exc, 'msg', 'bad value')}")]
    return _walk(value)
