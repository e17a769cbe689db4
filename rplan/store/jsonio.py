"""JSON as rplan writes and reads it: canonical text and its content hash (the ids of datasets and runs),
JSON-safe values (no NaN), and a reader that refuses documents nested deeper than rplan ever writes."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np

#: The deepest nesting of arrays and objects a JSON document rplan reads may have (:func:`loads`): every document
#: rplan writes nests under a dozen levels; a deeper one is hand-made, and refused before it is parsed.
MAX_JSON_DEPTH = 64


def json_default(o: Any) -> Any:
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def json_depth(text: str) -> int:
    """How deeply the arrays and objects of the JSON ``text`` nest (brackets inside strings not counted)."""
    b = np.frombuffer(text.encode(), np.uint8)
    quote = b == ord('"')
    for i in np.flatnonzero(quote[1:] & (b[:-1] == ord("\\"))) + 1:  # an escaped quote: odd backslashes before it
        run = i - 1
        while run >= 0 and b[run] == ord("\\"):
            run -= 1
        quote[i] = (i - 1 - run) % 2 == 0
    outside = np.cumsum(quote) % 2 == 0  # a string's brackets are inside its quotes
    step = (b == ord("[")).astype(np.int32) + (b == ord("{")) - (b == ord("]")) - (b == ord("}"))
    return int(np.cumsum(step * outside).max(initial=0))


def loads(text: str, where: str | Path, max_depth: int = MAX_JSON_DEPTH) -> Any:
    """``json.loads(text)`` of a document read from ``where``, refusing one nested deeper than ``max_depth``
    (a one-line ``ValueError``; Python's parser would recurse once per level). Malformed JSON raises
    ``json.JSONDecodeError`` (a ``ValueError``) as ``json.loads`` does."""
    depth = json_depth(text)
    if depth > max_depth:
        raise ValueError(f"{where}: JSON nested too deeply ({depth} levels; rplan reads at most {max_depth}: "
                         "corrupt or hand-made?)")
    return json.loads(text)


def canonical_json(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=json_default, allow_nan=False)


def content_hash(obj: Any, length: int = 16) -> str:
    """Stable short hash of a JSON-able object (sorted keys, no whitespace)."""
    return hashlib.sha256(canonical_json(obj).encode()).hexdigest()[:length]


def json_safe(obj: Any) -> Any:
    """JSON has no NaN or infinity: they become ``null`` (recursively)."""
    if isinstance(obj, float | np.floating):
        return float(obj) if np.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    return obj
