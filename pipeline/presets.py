"""The spec presets: the TOML files of ``pipeline/specs/`` and the default one.

Stdlib only: the command line's parser names them, and ``rplan build``'s up-to-date check
(:mod:`pipeline.uptodate`) reads them, before any spec is loaded.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

SPEC_DIR = Path(__file__).resolve().parent / "specs"
DEFAULT_PRESET = "paper"


def preset_names() -> list[str]:
    return sorted(p.stem for p in SPEC_DIR.glob("*.toml"))


def spec_file(spec: str) -> Path | None:
    """The TOML file ``--spec`` names: a path as given (``.toml`` or existing), else a preset's; None if neither."""
    p = Path(spec)
    if p.suffix == ".toml" or p.exists():
        return p
    cand = SPEC_DIR / f"{spec}.toml"
    return cand if cand.is_file() else None


def split_override(text: str) -> tuple[list[str], Any] | None:
    """``--set section.key=value`` as (keys, TOML value; a bare string needs no quotes); None without ``=``."""
    if "=" not in text:
        return None
    key, raw = text.split("=", 1)
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key.strip().split("."), value


def override_dict(texts: list[str]) -> dict[str, Any] | None:
    """``--set`` texts as {dotted key: value}, as the build flow receives them; None if one is malformed."""
    try:
        pairs = [split_override(t) for t in texts]
    except RecursionError:
        return None
    return None if any(p is None for p in pairs) else {".".join(k): v for k, v in pairs}


def toml_floats(as_json: Any, as_python: Any) -> Any:
    """``as_json`` (a spec dumped for JSON, where JSON's missing infinity became ``null``) with each value
    that is a non-finite float in ``as_python`` (the same spec dumped as Python) spelled as TOML and
    ``--set`` spell it (``inf``, ``-inf``, ``nan``): printed so, it reads back as the same value."""
    if isinstance(as_python, float) and not math.isfinite(as_python):
        return "nan" if math.isnan(as_python) else ("inf" if as_python > 0 else "-inf")
    if isinstance(as_json, dict) and isinstance(as_python, dict):
        return {k: toml_floats(v, as_python.get(k)) for k, v in as_json.items()}
    if isinstance(as_json, list) and isinstance(as_python, list | tuple) and len(as_json) == len(as_python):
        return [toml_floats(j, p) for j, p in zip(as_json, as_python)]
    return as_json
