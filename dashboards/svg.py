"""Plain SVG written in Python: charts whose layout is fixed, without matplotlib's text layout.

matplotlib spends most of a chart's time measuring text and laying out ticks (a grid of 44 episode panels
is most of a page's drawing). A chart whose layout is known in advance (panels of a fixed size, labels of a
known font size) is written here directly: :class:`Svg` collects elements in pixel coordinates, a
:class:`Frame` maps data coordinates into one panel (y up, as matplotlib draws), :func:`ticks` picks round
tick values and :func:`axes` draws a panel's spines, ticks and labels. The markup scales with the page like
the matplotlib charts (:func:`dashboards.chart_base.to_svg`): a viewBox, ``width="100%"`` and a maximum width.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from html import escape
from typing import Iterable, Sequence

FONT = "DejaVu Sans, Verdana, Arial, sans-serif"  # matplotlib's font first: the other charts' look


def num(v: float) -> str:
    """A coordinate with at most two decimals, no trailing zeros (small markup, exact enough at screen scale)."""
    s = f"{v:.2f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def _attrs(kw: dict) -> str:
    return "".join(f' {k.rstrip("_").replace("_", "-")}="{escape(str(v))}"' for k, v in kw.items() if v is not None)


class Svg:
    """Elements in pixel coordinates (origin top left), written by :meth:`markup`."""

    def __init__(self, width: float, height: float):
        self.width, self.height, self.parts = float(width), float(height), []

    def rect(self, x: float, y: float, w: float, h: float, **kw) -> None:
        self.parts.append(f'<rect x="{num(x)}" y="{num(y)}" width="{num(w)}" height="{num(h)}"{_attrs(kw)}/>')

    def circle(self, cx: float, cy: float, r: float, **kw) -> None:
        self.parts.append(f'<circle cx="{num(cx)}" cy="{num(cy)}" r="{num(r)}"{_attrs(kw)}/>')

    def line(self, x1: float, y1: float, x2: float, y2: float, **kw) -> None:
        self.parts.append(f'<line x1="{num(x1)}" y1="{num(y1)}" x2="{num(x2)}" y2="{num(y2)}"{_attrs(kw)}/>')

    def polyline(self, xs: Iterable[float], ys: Iterable[float], **kw) -> None:
        pts = " ".join(f"{num(x)},{num(y)}" for x, y in zip(xs, ys))
        self.parts.append(f'<polyline points="{pts}" fill="none"{_attrs(kw)}/>')

    def polygon(self, pts: Sequence[tuple[float, float]], **kw) -> None:
        self.parts.append(f'<polygon points="{" ".join(f"{num(x)},{num(y)}" for x, y in pts)}"{_attrs(kw)}/>')

    def text(self, x: float, y: float, s: str, size: float = 9, anchor: str = "middle", **kw) -> None:
        """``s`` at (x, y), ``y`` its baseline; a ``\\n`` starts a new line below."""
        lines = str(s).split("\n")
        body = escape(lines[0]) + "".join(f'<tspan x="{num(x)}" dy="1.2em">{escape(t)}</tspan>' for t in lines[1:])
        self.parts.append(f'<text x="{num(x)}" y="{num(y)}" font-size="{num(size)}" text-anchor="{anchor}"'
                          f'{_attrs(kw)}>{body}</text>')

    def markup(self) -> str:
        w, h = num(self.width), num(self.height)
        return (f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {w} {h}" width="100%" '
                f'style="max-width:{math.ceil(self.width)}px;height:auto" font-family="{FONT}">'
                f'<rect width="{w}" height="{h}" fill="white"/>' + "".join(self.parts) + "</svg>")


@dataclass(frozen=True)
class Frame:
    """Data box ``(x0, x1) x (y0, y1)`` drawn in the pixel box ``left, top, width, height`` (y up)."""

    x0: float
    x1: float
    y0: float
    y1: float
    left: float
    top: float
    width: float
    height: float

    @classmethod
    def equal(cls, x0: float, x1: float, y0: float, y1: float, left: float, top: float, width: float,
              height: float) -> Frame:
        """The largest box of equal x and y scale that fits the pixel box, centred in it."""
        s = min(width / (x1 - x0), height / (y1 - y0))
        w, h = s * (x1 - x0), s * (y1 - y0)
        return cls(x0, x1, y0, y1, left + (width - w) / 2, top + (height - h) / 2, w, h)

    def x(self, v: float) -> float:
        return self.left + (v - self.x0) / (self.x1 - self.x0) * self.width

    def y(self, v: float) -> float:
        return self.top + (self.y1 - v) / (self.y1 - self.y0) * self.height

    def scale(self) -> float:
        """Pixels per data unit along x."""
        return self.width / (self.x1 - self.x0)


def ticks(lo: float, hi: float, most: int = 5) -> list[float]:
    """Round values (1, 2, 2.5 or 5 times a power of ten apart) in ``[lo, hi]``, at most ``most`` + 1 of them."""
    if not hi > lo:
        return [lo]
    raw = (hi - lo) / max(most, 1)
    mag = 10 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw)
    first = math.ceil(lo / step - 1e-9)
    return [round(k * step, 10) for k in range(first, int(math.floor(hi / step + 1e-9)) + 1)]


def axes(svg: Svg, f: Frame, xt: Sequence[float], yt: Sequence[float], size: float = 8, tick: float = 2.5,
         colour: str = "#333") -> None:
    """The left and bottom spines of ``f``, their ticks ``xt`` / ``yt`` and the ticks' labels."""
    bottom, left = f.top + f.height, f.left
    svg.line(left, bottom, left + f.width, bottom, stroke=colour, stroke_width=0.8)
    svg.line(left, f.top, left, bottom, stroke=colour, stroke_width=0.8)
    for v in xt:
        x = f.x(v)
        svg.line(x, bottom, x, bottom + tick, stroke=colour, stroke_width=0.8)
        svg.text(x, bottom + tick + size, f"{v:g}", size=size, fill=colour)
    for v in yt:
        y = f.y(v)
        svg.line(left - tick, y, left, y, stroke=colour, stroke_width=0.8)
        svg.text(left - tick - 1.5, y + size * 0.35, f"{v:g}", size=size, anchor="end", fill=colour)
