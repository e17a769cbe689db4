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


def pt(n: float) -> float:
    """A font size of ``n`` points in px (matplotlib's sizes are points; the page shows 4/3 px per point)."""
    return n * 4 / 3


TITLE = pt(10)  # matplotlib's bold titles
FONT = "DejaVu Sans, Verdana, Arial, sans-serif"  # matplotlib's font first: the other charts' look


def inches(n: float) -> float:
    """A matplotlib figure's inches in px (96 per inch: the size the page shows a matplotlib chart at)."""
    return n * 96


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

    def place(self, other: Svg, left: float, top: float) -> None:
        """``other``'s elements drawn here with their origin at (``left``, ``top``)."""
        self.parts.append(f'<g transform="translate({num(left)} {num(top)})">' + "".join(other.parts) + "</g>")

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


def text_width(s: str, size: float) -> float:
    """About how wide ``s`` is in DejaVu Sans at ``size`` px (its mean advance: 0.6 em)."""
    return 0.6 * size * max((len(t) for t in str(s).split("\n")), default=0)


def hatch(svg: Svg, pid: str, colour: str, stroke: str = "white") -> str:
    """A ``///`` fill of ``colour`` (matplotlib's hatch), defined once in ``svg``; its ``fill`` value."""
    svg.parts.append(f'<pattern id="{pid}" patternUnits="userSpaceOnUse" width="6" height="6" '
                     f'patternTransform="rotate(45)"><rect width="6" height="6" fill="{colour}"/>'
                     f'<line x1="0" y1="0" x2="0" y2="6" stroke="{stroke}" stroke-width="1.6"/></pattern>')
    return f"url(#{pid})"


class Plot:
    """One axes with its title, axis names, tick labels and a legend below: the layout of a matplotlib chart of
    ``width`` x ``height`` px, its margins from its labels' sizes.

    ``yt`` / ``xt``: ``(value, label)`` ticks. Categories are drawn at 0, 1, ... (the first on top when
    ``y0 > y1``, as matplotlib's inverted axis)."""

    TITLE, LABEL, TICK, LEGEND = TITLE, pt(9), pt(8), pt(7)

    def __init__(self, width: float, height: float, title: str, xlabel: str, ylabel: str,
                 x: tuple[float, float], y: tuple[float, float], xt: Sequence[tuple[float, str]],
                 yt: Sequence[tuple[float, str]], legend: Sequence[tuple[str, str]] = (), legend_cols: int = 4,
                 xgrid: bool = True, ygrid: bool = True, spines: Sequence[str] = ("left", "bottom"),
                 equal: bool = False, right: float = 12, xlabel_lines: int = 1, title_size: float = TITLE):
        self.svg = s = Svg(width, height)
        self.legend, self.cols = list(legend), max(1, min(legend_cols, len(legend) or 1))
        self.shown = tuple(spines)
        rows = math.ceil(len(self.legend) / self.cols)
        lw = max((text_width(t, self.TICK) for _, t in yt), default=0)
        left = 8 + (self.LABEL + 6 if ylabel else 0) + lw + 6
        tick_h = self.TICK * (0.3 + 1.2 * xlabel_lines)
        bottom = 8 + tick_h + (self.LABEL + 6 if xlabel else 0) + rows * (self.LEGEND + 6)
        top = title_size + 14
        box = (left, top, max(width - left - right, 40), max(height - top - bottom, 30))
        self.f = f = Frame.equal(*x, *y, *box) if equal else Frame(*x, *y, *box)
        s.text(f.left + f.width / 2, title_size + 3, title, size=title_size, font_weight="bold")
        grid = {"stroke": "#b0b0b0", "stroke_width": 0.8, "stroke_opacity": 0.3}
        for v, lab in xt:
            if xgrid:
                s.line(f.x(v), f.top, f.x(v), f.top + f.height, **grid)
            s.line(f.x(v), f.top + f.height, f.x(v), f.top + f.height + 3.5, stroke="#333", stroke_width=0.8)
            s.text(f.x(v), f.top + f.height + 4 + self.TICK, lab, size=self.TICK, fill="#222")
        for v, lab in yt:
            if ygrid:
                s.line(f.left, f.y(v), f.left + f.width, f.y(v), **grid)
            s.line(f.left - 3.5, f.y(v), f.left, f.y(v), stroke="#333", stroke_width=0.8)
            s.text(f.left - 5, f.y(v) + self.TICK * 0.35, lab, size=self.TICK, anchor="end", fill="#222")
        if xlabel:
            s.text(f.left + f.width / 2, f.top + f.height + 8 + tick_h + self.LABEL, xlabel, size=self.LABEL)
        if ylabel:
            cx, cy = 6 + self.LABEL * 0.8, f.top + f.height / 2
            s.text(cx, cy, ylabel, size=self.LABEL, transform=f"rotate(-90 {num(cx)} {num(cy)})")
        self._legend_top = f.top + f.height + bottom - rows * (self.LEGEND + 6) - 2
        if equal:  # the legend stays at the figure's foot, below the shrunk axes
            self._legend_top = height - rows * (self.LEGEND + 6) - 4

    def spines(self) -> None:
        """The left and bottom spines (drawn last: over the bars, as matplotlib)."""
        f, s = self.f, self.svg
        if "bottom" in self.shown:
            s.line(f.left, f.top + f.height, f.left + f.width, f.top + f.height, stroke="#222", stroke_width=1.0)
        if "left" in self.shown:
            s.line(f.left, f.top, f.left, f.top + f.height, stroke="#222", stroke_width=1.0)

    def bar_h(self, y: float, left: float, value: float, height: float, fill: str, **kw) -> None:
        f = self.f
        x0, x1 = sorted((f.x(left), f.x(left + value)))
        top = min(f.y(y - height / 2), f.y(y + height / 2))
        self.svg.rect(x0, top, x1 - x0, abs(f.y(y + height / 2) - f.y(y - height / 2)), fill=fill, **kw)

    def bar_v(self, x: float, bottom: float, value: float, width: float, fill: str, **kw) -> None:
        f = self.f
        y0, y1 = sorted((f.y(bottom), f.y(bottom + value)))
        self.svg.rect(f.x(x - width / 2), y0, abs(f.x(x + width / 2) - f.x(x - width / 2)), y1 - y0, fill=fill, **kw)

    def finish(self) -> Svg:
        """The spines and the legend's swatches in rows below the axes, centred (matplotlib's
        ``loc="outside lower center"``); the drawing, for a figure of several plots to place."""
        self.spines()
        s, size = self.svg, self.LEGEND
        for r in range(math.ceil(len(self.legend) / self.cols)):
            row = self.legend[r * self.cols:(r + 1) * self.cols]
            widths = [size * 2.2 + text_width(t, size) + 14 for _, t in row]
            x, y = (s.width - sum(widths)) / 2, self._legend_top + r * (size + 6) + size
            for (colour, t), w in zip(row, widths):
                s.rect(x, y - size * 0.8, size * 1.8, size * 0.8, fill=colour)
                s.text(x + size * 2.2, y, t, size=size, anchor="start")
                x += w
        return s

    def markup(self) -> str:
        return self.finish().markup()


def stacked_h(rows: Sequence[str], parts: Sequence[tuple[str, str, Sequence[float]]], title: str, xlabel: str,
              ylabel: str, x_max: float | None = None, xt: list | None = None, legend_cols: int = 5) -> Plot:
    """Horizontal stacked bars, one per row (``parts``: label, colour, one value per row), the first on top."""
    total = [sum(v[i] for _, _, v in parts) for i in range(len(rows))]
    top = x_max if x_max is not None else max(max(total, default=0) * 1.05, 1.0)
    xt = xt if xt is not None else [(t, f"{t:g}") for t in ticks(0, top, 6)]
    p = Plot(inches(7.0), inches(0.6 + 0.3 * len(rows) + 0.9), title, xlabel, ylabel, (0, top), (len(rows) - 0.5, -0.5),
             xt, list(enumerate(rows)), [(c, lab) for lab, c, _ in parts], legend_cols=legend_cols, ygrid=False)
    left = [0.0] * len(rows)
    for _, colour, v in parts:
        for i, w in enumerate(v):
            if w > 0:
                p.bar_h(i, left[i], w, 0.8, colour)
            left[i] += w
    return p


def symlog(v: float, t: float) -> float:
    """matplotlib's symlog scale (base 10, linear within ``t``, ``linscale`` 1): the position of ``v``."""
    lin = 1 / (1 - 1 / 10)  # matplotlib's linear stretch: one decade's width for the linear part
    return v * lin if abs(v) <= t else math.copysign(t * (lin + math.log10(abs(v) / t)), v)


def symlog_ticks(top: float, t: float) -> list[tuple[float, str]]:
    """Ticks of a symlog axis from 0 to ``top``: 0, ``t`` and its powers of ten, at their positions."""
    out, v = [(0.0, "0")], float(t)
    while v <= top * 1.0001:
        out.append((symlog(v, t), f"{v:g}"))
        v *= 10
    return out
