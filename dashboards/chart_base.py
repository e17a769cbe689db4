"""What every chart module shares: colours, :class:`Chart`, reuse by content digest, and matplotlib's SVG output.

Every chart function (:mod:`dashboards.charts_plan`, :mod:`dashboards.charts_transitions`,
:mod:`dashboards.charts_validation`, :mod:`dashboards.charts_episodes`, ...) takes already
aggregated data (see :mod:`dashboards.data`) and returns a :class:`Chart`: a name, the
SVG markup and a one-line caption saying what to look for. Most charts are written directly as SVG
(:mod:`dashboards.svg`: a fixed layout, no text measuring); the growth and Fig. 7 charts are
:class:`matplotlib.figure.Figure` objects (no pyplot state, no GUI backend) written by :func:`to_svg`
(XML prolog stripped, element ids prefixed so several SVGs can share one page) under a fixed
``svg.hashsalt`` and no date metadata. Either way the same data gives byte-identical SVG.

A chart function decorated with :func:`reused` draws only what changed: inside :func:`reuse_in` (the page
build's chart directory) its :class:`Chart` is kept under the content digest of its arguments, the source of
its module, of this module and of :mod:`dashboards.svg`, and matplotlib's version; the next page whose chart
has the same digest reads it instead of drawing.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import inspect
import io
import json
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import matplotlib
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from rplan.store.artefact import write_text

from .svg import Svg
from .common import is_baseline

BEHAVIOUR_COLOURS = {"forward": "#0072B2", "turn_left": "#E69F00", "turn_right": "#009E73", "unknown": "#999999",
                     "stop": "#555555"}
VARIANT_COLOURS = ("#0072B2", "#CC79A7", "#56B4E9", "#D55E00", "#009E73", "#E69F00", "#F0E442")
BASELINE_COLOUR = "#8c8c8c"
FAILURE_COLOURS = {"timeout": "#D55E00", "no_progress": "#E69F00", "lost_box": "#CC79A7", "left_arena": "#56B4E9",
                   "stopped": "#7f7f7f", "unknown": "#bbbbbb"}
ROBOT_COLOUR, BOX_COLOUR, GOAL_COLOUR = "#0072B2", "#A0522D", "#009E73"

RC = {
    "svg.fonttype": "none",  # text stays text: small files, selectable labels
    "svg.hashsalt": "rplan-dashboard",
    "font.family": "DejaVu Sans",  # bundled with matplotlib: same metrics everywhere
    "font.size": 9,
    "axes.titlesize": 10,
    "axes.titleweight": "bold",
    "axes.labelsize": 9,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "legend.fontsize": 8,
    "legend.frameon": False,
    "path.simplify": True,
}


#: Scatter panels with more points than this draw their dots as an embedded bitmap.
RASTER_POINTS = 200
RASTER_DPI = 120


@dataclass
class Chart:
    name: str
    svg: str
    caption: str


def to_svg(fig: Figure, name: str) -> str:
    buf = io.StringIO()
    with matplotlib.rc_context(RC):
        fig.savefig(buf, format="svg", metadata={"Date": None}, bbox_inches="tight", pad_inches=0.08, dpi=RASTER_DPI)
    s = buf.getvalue()
    s = s[s.index("<svg"):]
    # unique ids per chart: matplotlib ids are content hashes, but two charts must never share one
    prefix = re.sub(r"[^A-Za-z0-9]", "", name) + "-"
    ids = set(re.findall(r'\sid="([^"]+)"', s))
    if ids:
        pat = re.compile(r'(\sid="|#)(' + "|".join(re.escape(i) for i in sorted(ids, key=len, reverse=True)) + r')(?=["\)])')
        s = pat.sub(lambda m: m.group(1) + prefix + m.group(2), s)
    # scale with the page: keep the viewBox, drop the fixed pt size for a max width
    m = re.search(r'<svg[^>]*?\swidth="([\d.]+)pt"\s+height="([\d.]+)pt"', s)
    if m:
        w = float(m.group(1)) * 4 / 3
        s = s.replace(m.group(0), m.group(0).replace(f'width="{m.group(1)}pt"', 'width="100%"')
                      .replace(f'height="{m.group(2)}pt"', f'style="max-width:{w:.0f}px;height:auto"'), 1)
    s = re.sub(r"<metadata>.*?</metadata>\s*", "", s, flags=re.S)
    return s.strip()


def new_figure(w: float = 6.4, h: float = 3.4) -> Figure:
    with matplotlib.rc_context(RC):
        return Figure(figsize=(w, h), layout="constrained")


def add_axes(fig: Figure, *args, **kw):
    with matplotlib.rc_context(RC):
        return fig.add_subplot(*args, **kw)


def chart(name: str, fig: Figure, caption: str) -> Chart:
    return Chart(name, to_svg(fig, name), caption)


# --- reuse by content digest -----------------------------------------------------------------------------
_reuse: dict[str, Any] = {"dir": None, "used": set()}
#: ``(chart name, seconds)`` of every chart a :func:`reused` function drew instead of reading it kept, in turn:
#: what ``bench/bench_dashboard.py`` prints per chart. Cleared by nobody but its reader.
DRAWN: list[tuple[str, float]] = []


@contextlib.contextmanager
def reuse_in(directory: Path) -> Iterator[set[str]]:
    """Within the block, :func:`reused` chart functions keep and read their charts in ``directory``; yields the
    digests the block used (what :func:`prune` keeps)."""
    previous = dict(_reuse)
    _reuse.update(dir=Path(directory), used=set())
    try:
        yield _reuse["used"]
    finally:
        _reuse.update(previous)


def prune(directory: Path, keep: set[str]) -> None:
    """Delete the kept charts of ``directory`` that no page of the last build used (the directory stays small)."""
    for f in Path(directory).glob("*.json") if Path(directory).is_dir() else []:
        if f.stem not in keep:
            f.unlink(missing_ok=True)


def _feed(h, obj: Any) -> None:
    """Feed ``obj``'s content (not its identity) into hash ``h``; TypeError for what it cannot read."""
    if obj is None or isinstance(obj, (bool, int, float, str, bytes, complex)):
        h.update(repr((type(obj).__name__, obj)).encode())
    elif isinstance(obj, (Path, np.generic, np.dtype)) or hasattr(obj, "isoformat"):
        h.update(repr((type(obj).__name__, str(obj))).encode())
    elif isinstance(obj, np.ndarray):
        h.update(repr(("nd", obj.dtype.str, obj.shape)).encode())
        if obj.dtype.hasobject:
            _feed(h, obj.tolist())
        else:
            h.update(np.ascontiguousarray(obj).tobytes())
    elif isinstance(obj, (pd.DataFrame, pd.Series, pd.Index)):
        _feed_pandas(h, obj)
    elif dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        _feed(h, (type(obj).__qualname__, {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}))
    elif isinstance(obj, dict):
        h.update(b"{")
        for k, v in obj.items():  # in order: a chart draws a dict's items in its order
            _feed(h, k)
            _feed(h, v)
        h.update(b"}")
    elif isinstance(obj, (list, tuple)):
        h.update(f"[{type(obj).__name__}{len(obj)}".encode())
        for v in obj:
            _feed(h, v)
    elif isinstance(obj, (set, frozenset)):
        _feed(h, sorted(obj, key=repr))
    elif hasattr(obj, "__dict__") and not callable(obj):
        _feed(h, (type(obj).__qualname__, vars(obj)))
    else:
        raise TypeError(f"no content digest for {type(obj).__qualname__}")


def _feed_pandas(h, obj) -> None:
    frame = obj.to_frame() if isinstance(obj, (pd.Series, pd.Index)) else obj
    _feed(h, (type(obj).__name__, [str(c) for c in frame.columns], [str(t) for t in frame.dtypes],
              getattr(obj, "name", None), len(frame)))
    try:
        _feed(h, pd.util.hash_pandas_object(frame, index=not isinstance(obj, pd.Index)).to_numpy())
    except TypeError:  # unhashable cells (lists, dicts): their values, column by column
        _feed(h, [frame.index.tolist(), *(frame[c].tolist() for c in frame.columns)])


@functools.cache
def _code_digest(source_file: str) -> str:
    h = hashlib.sha256(matplotlib.__version__.encode())
    for f in (__file__, inspect.getsourcefile(Svg), source_file):  # the SVG charts are written by dashboards.svg
        h.update(Path(f).read_bytes())
    return h.hexdigest()


def digest(fn: Callable, args: tuple, kwargs: dict) -> str | None:
    """The content digest of ``fn(*args, **kwargs)``'s chart; None when an argument has no digest."""
    h = hashlib.sha256(_code_digest(inspect.getsourcefile(fn)).encode())
    try:
        _feed(h, (fn.__module__, fn.__qualname__, args, kwargs))
    except (TypeError, RecursionError):
        return None
    return h.hexdigest()[:32]


def reused(fn: Callable[..., Chart | None]) -> Callable[..., Chart | None]:
    """``fn`` draws only when no chart of the same content digest is kept (:func:`reuse_in`)."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        where = _reuse["dir"]
        key = digest(fn, args, kwargs) if where is not None else None
        if key is None:
            return fn(*args, **kwargs)
        _reuse["used"].add(key)
        kept = where / f"{key}.json"
        try:
            doc = json.loads(kept.read_text(encoding="utf-8"))
            return Chart(**doc) if doc is not None else None
        except (OSError, ValueError, TypeError):
            pass  # not kept yet, or unreadable: draw it
        t = time.perf_counter()
        c = fn(*args, **kwargs)
        DRAWN.append((c.name if c is not None else fn.__name__, time.perf_counter() - t))
        try:  # the kept copy only saves a redraw: one that cannot be written (a full disk) is not kept
            where.mkdir(parents=True, exist_ok=True)
            write_text(kept, json.dumps(dataclasses.asdict(c) if c is not None else None))
        except OSError:
            pass
        return c
    return wrapper


def variant_colours(variants: Sequence[str]) -> dict[str, str]:
    out, i = {}, 0
    for v in variants:
        if is_baseline(v):
            out[v] = BASELINE_COLOUR
        else:
            out[v] = VARIANT_COLOURS[i % len(VARIANT_COLOURS)]
            i += 1
    return out


def short_behaviour(b: str) -> str:
    return {"forward": "fwd", "turn_left": "left", "turn_right": "right"}.get(b, b)


def compact(n: int) -> str:
    return f"{n / 1e6:.1f}M" if n >= 1e6 else (f"{n / 1e3:.1f}k" if n >= 1e4 else str(n))
