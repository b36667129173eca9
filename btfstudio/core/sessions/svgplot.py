"""Small SVG plots (no plotting library is installed): error-bar plots, scatter plots and bar charts.

Plain SVG 1.1 elements with presentation attributes only (lines, circles, rectangles, paths, text), so
browsers and Qt's SVG renderer (the Sessions panel shows the report in a QTextBrowser) draw the same.
"""
from __future__ import annotations

import html
import math

import numpy as np

__all__ = ["errorbar_plot", "scatter_plot", "bar_plot", "nice_ticks"]

FONT = "DejaVu Sans, Arial, sans-serif"
COLOURS = ("#1f5fbf", "#d0402a", "#2a9d4a", "#b07d10", "#7b3fb5", "#178c8c")


def nice_ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    """About ``n`` round tick values covering [lo, hi]."""
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return [0.0]
    if hi - lo < 1e-12:
        lo, hi = lo - 0.5, hi + 0.5
    raw = (hi - lo) / max(n - 1, 1)
    mag = 10 ** math.floor(math.log10(raw))
    step = min((m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw), default=10 * mag)
    start = math.floor(lo / step) * step
    out, v = [], start
    while v <= hi + step * 0.5 and len(out) < 50:
        out.append(round(v, 10))
        v += step
    return out


def _fmt(v: float) -> str:
    return f"{v:.3g}" if abs(v) >= 1e-9 else "0"


class _Canvas:
    def __init__(self, width, height, left=62, right=64, top=34, bottom=70):
        self.w, self.h = width, height
        self.l, self.r, self.t, self.b = left, right, top, bottom
        self.parts = []

    def y_axis(self, lo, hi, label, ticks=None):
        ticks = ticks or nice_ticks(lo, hi)
        self.y0, self.y1 = min(lo, ticks[0]), max(hi, ticks[-1])
        for v in ticks:
            y = self.Y(v)
            self.parts.append(f'<line x1="{self.l}" y1="{y:.1f}" x2="{self.w - self.r}" y2="{y:.1f}" stroke="#e3e3e3"/>')
            self.text(self.l - 6, y + 4, _fmt(v), anchor="end", size=11)
        self.parts.append(f'<line x1="{self.l}" y1="{self.t}" x2="{self.l}" y2="{self.h - self.b}" stroke="#444"/>')
        cy = (self.t + self.h - self.b) / 2
        self.parts.append(f'<text x="14" y="{cy:.1f}" font-family="{FONT}" font-size="12" fill="#222" '
                          f'text-anchor="middle" transform="rotate(-90 14 {cy:.1f})">{html.escape(label)}</text>')

    def x_axis_numeric(self, lo, hi, label):
        ticks = nice_ticks(lo, hi)
        self.x0, self.x1 = min(lo, ticks[0]), max(hi, ticks[-1])
        for v in ticks:
            x = self.X(v)
            self.parts.append(f'<line x1="{x:.1f}" y1="{self.t}" x2="{x:.1f}" y2="{self.h - self.b}" stroke="#eeeeee"/>')
            self.text(x, self.h - self.b + 16, _fmt(v), size=11)
        self.text((self.l + self.w - self.r) / 2, self.h - self.b + 36, label, size=12)

    def Y(self, v):
        return self.t + (self.y1 - v) / (self.y1 - self.y0 or 1) * (self.h - self.t - self.b)

    def X(self, v):
        return self.l + (v - self.x0) / (self.x1 - self.x0 or 1) * (self.w - self.l - self.r)

    def text(self, x, y, s, anchor="middle", size=12, colour="#222", bold=False):
        w = ' font-weight="bold"' if bold else ""
        self.parts.append(f'<text x="{x:.1f}" y="{y:.1f}" font-family="{FONT}" font-size="{size}" fill="{colour}" '
                          f'text-anchor="{anchor}"{w}>{html.escape(str(s))}</text>')

    def hline(self, v, colour="#888", dash="4,3", label=None):
        if not (self.y0 <= v <= self.y1):
            return
        y = self.Y(v)
        self.parts.append(f'<line x1="{self.l}" y1="{y:.1f}" x2="{self.w - self.r}" y2="{y:.1f}" stroke="{colour}" '
                          f'stroke-dasharray="{dash}"/>')
        if label:   # in the right margin, outside the data
            self.text(self.w - self.r + 4, y + 4, label, anchor="start", size=10, colour=colour)

    def svg(self, title):
        head = (f'<svg xmlns="http://www.w3.org/2000/svg" width="{self.w}" height="{self.h}" '
                f'viewBox="0 0 {self.w} {self.h}">'
                f'<rect x="0" y="0" width="{self.w}" height="{self.h}" fill="#ffffff"/>')
        t = (f'<text x="{self.w / 2:.1f}" y="20" font-family="{FONT}" font-size="14" fill="#111" text-anchor="middle" '
             f'font-weight="bold">{html.escape(title)}</text>')
        return head + t + "".join(self.parts) + "</svg>\n"


def _finite(vals):
    return [float(v) for v in vals if v is not None and np.isfinite(v)]


def _label_lines(s, n=14):
    s = str(s)
    return [s[i:i + n] for i in range(0, min(len(s), 2 * n), n)]


def errorbar_plot(labels, values, lower, upper, *, title="", ylabel="", hlines=(), markers=None,
                  legend=None, width=None, height=320) -> str:
    """Points with vertical interval bars at categorical x positions.

    ``markers``: optional extra series [(values, label)] drawn as hollow diamonds beside the points;
    ``hlines``: [(y, label)] dashed reference lines; ``legend``: label of the main series."""
    n = len(labels)
    width = width or max(400, 130 + 90 * n)
    n_leg = int(bool(legend)) + len(markers or [])
    c = _Canvas(width, height + 14 * n_leg, top=34 + 14 * n_leg)
    height = c.h
    allv = _finite(list(values) + list(lower) + list(upper) + [v for s, _ in (markers or []) for v in s]
                   + [y for y, _ in hlines])
    lo, hi = (min(allv), max(allv)) if allv else (-1.0, 1.0)
    pad = 0.08 * (hi - lo or 1)
    c.y_axis(lo - pad, hi + pad, ylabel)
    for y, lab in hlines:
        c.hline(y, label=lab)
    c.x0, c.x1 = -0.5, n - 0.5
    for k, lab in enumerate(labels):
        x = c.X(k)
        for j, line in enumerate(_label_lines(lab)):
            c.text(x, height - c.b + 16 + 14 * j, line, size=11)
        v, a, b = values[k], lower[k], upper[k]
        if a is not None and b is not None and np.isfinite(a) and np.isfinite(b):
            c.parts.append(f'<line x1="{x:.1f}" y1="{c.Y(a):.1f}" x2="{x:.1f}" y2="{c.Y(b):.1f}" stroke="{COLOURS[0]}" '
                           f'stroke-width="2"/>')
            for yy in (a, b):
                c.parts.append(f'<line x1="{x - 6:.1f}" y1="{c.Y(yy):.1f}" x2="{x + 6:.1f}" y2="{c.Y(yy):.1f}" '
                               f'stroke="{COLOURS[0]}" stroke-width="2"/>')
        if v is not None and np.isfinite(v):
            c.parts.append(f'<circle cx="{x:.1f}" cy="{c.Y(v):.1f}" r="5" fill="{COLOURS[0]}"/>')
        for si, (series, _) in enumerate(markers or []):
            m = series[k]
            if m is None or not np.isfinite(m):
                continue
            xm, ym = x + 14 + 8 * si, c.Y(m)
            col = COLOURS[1 + si]
            c.parts.append(f'<path d="M{xm:.1f},{ym - 5:.1f} L{xm + 5:.1f},{ym:.1f} L{xm:.1f},{ym + 5:.1f} '
                           f'L{xm - 5:.1f},{ym:.1f} Z" fill="none" stroke="{col}" stroke-width="1.5"/>')
    ly = 34
    if legend:
        c.parts.append(f'<circle cx="{c.l + 10}" cy="{ly - 4}" r="4" fill="{COLOURS[0]}"/>')
        c.text(c.l + 18, ly, legend, anchor="start", size=11)
        ly += 14
    for si, (_, lab) in enumerate(markers or []):
        col = COLOURS[1 + si]
        xm = c.l + 10
        c.parts.append(f'<path d="M{xm},{ly - 9} L{xm + 4},{ly - 5} L{xm},{ly - 1} L{xm - 4},{ly - 5} Z" fill="none" '
                       f'stroke="{col}" stroke-width="1.5"/>')
        c.text(c.l + 18, ly, lab, anchor="start", size=11)
        ly += 14
    return c.svg(title)


def scatter_plot(x, y, labels, *, title="", xlabel="", ylabel="", width=380, height=320) -> str:
    """Labelled points (x, y); missing values are left out."""
    c = _Canvas(width, height, bottom=56)
    pts = [(a, b, l) for a, b, l in zip(x, y, labels)
           if a is not None and b is not None and np.isfinite(a) and np.isfinite(b)]
    xs, ys = [p[0] for p in pts] or [0.0, 1.0], [p[1] for p in pts] or [0.0, 1.0]
    px = 0.08 * (max(xs) - min(xs) or 1)
    py = 0.08 * (max(ys) - min(ys) or 1)
    c.y_axis(min(ys) - py, max(ys) + py, ylabel)
    c.x_axis_numeric(min(xs) - px, max(xs) + px, xlabel)
    for k, (a, b, lab) in enumerate(pts):
        col = COLOURS[k % len(COLOURS)]
        c.parts.append(f'<circle cx="{c.X(a):.1f}" cy="{c.Y(b):.1f}" r="5" fill="{col}"/>')
        c.text(c.X(a) + 7, c.Y(b) - 6, lab, anchor="start", size=10, colour=col)
    if not pts:
        c.text(width / 2, height / 2, "no data", size=12, colour="#999")
    return c.svg(title)


def bar_plot(labels, values, *, colours=None, title="", ylabel="", hlines=(), lo=None, hi=None,
             width=None, height=280) -> str:
    """Vertical bars at categorical positions; ``colours`` per bar."""
    n = len(labels)
    width = width or max(360, 110 + 46 * n)
    c = _Canvas(width, height)
    vals = _finite(values)
    lo = min([0.0] + vals) if lo is None else lo
    hi = max([1.0] + vals) if hi is None else hi
    c.y_axis(lo, hi, ylabel)
    for y, lab in hlines:
        c.hline(y, label=lab)
    c.x0, c.x1 = -0.5, n - 0.5
    bw = max(6.0, (c.w - c.l - c.r) / max(n, 1) * 0.6)
    for k, (lab, v) in enumerate(zip(labels, values)):
        x = c.X(k)
        if v is not None and np.isfinite(v):
            y0, y1 = c.Y(max(lo, 0.0)), c.Y(v)
            top, h = min(y0, y1), abs(y1 - y0)
            col = (colours[k] if colours else COLOURS[0])
            c.parts.append(f'<rect x="{x - bw / 2:.1f}" y="{top:.1f}" width="{bw:.1f}" height="{max(h, 0.5):.1f}" '
                           f'fill="{col}"/>')
        c.parts.append(f'<text x="{x:.1f}" y="{height - c.b + 12:.1f}" font-family="{FONT}" font-size="10" fill="#222" '
                       f'text-anchor="end" transform="rotate(-45 {x:.1f} {height - c.b + 12:.1f})">'
                       f'{html.escape(str(lab))}</text>')
    return c.svg(title)
