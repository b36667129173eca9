"""Pictures of the trade fronts (uint8 RGB arrays, drawn with OpenCV) for the demo report and docs/trade.

:func:`front_plot` draws every point of a stage (log–log axes: time or bytes against an error), coloured by
group (codec, method...), the non-dominated front as a line through its points and the knee as a ring.
Text is ASCII (OpenCV's Hershey fonts).
"""
from __future__ import annotations

import math

import numpy as np

from .front import finite_number, knee, pareto_front

__all__ = ["front_plot", "PALETTE"]

PALETTE = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
           (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)]


def _ticks(lo, hi):
    """(log10 position, value) ticks inside [lo, hi] (log10 units): 1-2-5 steps, finer when the range is narrow."""
    for mants in ((1, 2, 5), (1, 2, 3, 4, 5, 6, 7, 8, 9)):
        out = []
        for e in range(int(math.floor(lo)) - 1, int(math.ceil(hi)) + 1):
            for m in mants:
                v = math.log10(m) + e
                if lo - 1e-9 <= v <= hi + 1e-9:
                    out.append((v, m * 10.0 ** e))
        if len(out) >= 3:
            return out
    return [(lo, 10.0 ** lo), ((lo + hi) / 2, 10.0 ** ((lo + hi) / 2)), (hi, 10.0 ** hi)]


def _fmt(v):
    if v >= 1e6:
        return f"{v / 1e6:g}M"
    if v >= 1e3:
        return f"{v / 1e3:g}k"
    return f"{v:g}"


def front_plot(points, x: str, y: str, *, title: str = "", xlabel: str = "", ylabel: str = "",
               width: int = 720, height: int = 460, group_key: str = "group", mark=None) -> np.ndarray:
    """A scatter of ``points`` (dicts with ``x`` and ``y``) with their front; ``mark``: labels to ring in
    black (e.g. the chosen presets)."""
    import cv2
    img = np.full((height, width, 3), 255, np.uint8)
    pts = [p for p in points if finite_number(p.get(x)) and finite_number(p.get(y))
           and float(p[x]) > 0 and float(p[y]) > 0 and p.get("status") != "failed"]
    ml, mr, mt, mb = 70, 150, 44, 50
    w, h = width - ml - mr, height - mt - mb
    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.putText(img, title[:80], (ml, 16), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.rectangle(img, (ml, mt), (ml + w, mt + h), (0, 0, 0), 1)
    if not pts:
        cv2.putText(img, "no finite points", (ml + 20, mt + h // 2), font, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
        return img[..., ::-1].copy()
    lx = [math.log10(float(p[x])) for p in pts]
    ly = [math.log10(float(p[y])) for p in pts]
    x0, x1 = min(lx), max(lx)
    y0, y1 = min(ly), max(ly)
    padx = max((x1 - x0) * 0.05, 0.05)
    pady = max((y1 - y0) * 0.05, 0.05)
    x0, x1, y0, y1 = x0 - padx, x1 + padx, y0 - pady, y1 + pady

    def px(v):
        return int(round(ml + (math.log10(v) - x0) / (x1 - x0) * w))

    def py(v):
        return int(round(mt + h - (math.log10(v) - y0) / (y1 - y0) * h))
    for lv, v in _ticks(x0, x1):
        xx = int(round(ml + (lv - x0) / (x1 - x0) * w))
        cv2.line(img, (xx, mt + h), (xx, mt + h + 4), (0, 0, 0), 1)
        cv2.line(img, (xx, mt), (xx, mt + h), (235, 235, 235), 1)
        cv2.putText(img, _fmt(v), (xx - 12, mt + h + 18), font, 0.38, (0, 0, 0), 1, cv2.LINE_AA)
    for lv, v in _ticks(y0, y1):
        yy = int(round(mt + h - (lv - y0) / (y1 - y0) * h))
        cv2.line(img, (ml - 4, yy), (ml, yy), (0, 0, 0), 1)
        cv2.line(img, (ml, yy), (ml + w, yy), (235, 235, 235), 1)
        cv2.putText(img, f"{v:.3g}", (4, yy + 4), font, 0.38, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.rectangle(img, (ml, mt), (ml + w, mt + h), (0, 0, 0), 1)
    cv2.putText(img, xlabel[:60], (ml + w // 2 - 60, height - 12), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, ylabel[:40], (4, mt - 6), font, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
    groups = []
    for p in pts:
        g = str(p.get(group_key, ""))
        if g not in groups:
            groups.append(g)
    colour = {g: PALETTE[i % len(PALETTE)] for i, g in enumerate(groups)}
    front = pareto_front(pts, x, y)
    for a, b in zip(front[:-1], front[1:]):
        cv2.line(img, (px(float(a[x])), py(float(a[y]))), (px(float(b[x])), py(float(a[y]))), (0, 0, 200), 1,
                 cv2.LINE_AA)
        cv2.line(img, (px(float(b[x])), py(float(a[y]))), (px(float(b[x])), py(float(b[y]))), (0, 0, 200), 1,
                 cv2.LINE_AA)
    for p in pts:
        c = colour[str(p.get(group_key, ""))]
        cv2.circle(img, (px(float(p[x])), py(float(p[y]))), 4, c[::-1], -1, cv2.LINE_AA)
    for p in front:
        cv2.circle(img, (px(float(p[x])), py(float(p[y]))), 6, (0, 0, 200), 1, cv2.LINE_AA)
    k = knee(front, x, y)
    if k is not None:
        cv2.circle(img, (px(float(k[x])), py(float(k[y]))), 10, (0, 0, 200), 2, cv2.LINE_AA)
    for p in pts:
        if mark and p.get("label") in mark:
            cv2.circle(img, (px(float(p[x])), py(float(p[y]))), 13, (0, 0, 0), 1, cv2.LINE_AA)
    ly0 = mt + 10
    for g in groups[:16]:
        cv2.circle(img, (ml + w + 14, ly0), 4, colour[g][::-1], -1, cv2.LINE_AA)
        cv2.putText(img, (g or "points")[:18], (ml + w + 24, ly0 + 4), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        ly0 += 16
    cv2.putText(img, "o front (red)", (ml + w + 8, ly0 + 10), font, 0.38, (0, 0, 200), 1, cv2.LINE_AA)
    cv2.putText(img, "O knee", (ml + w + 8, ly0 + 26), font, 0.38, (0, 0, 200), 1, cv2.LINE_AA)
    return img[..., ::-1].copy()   # drawn as BGR, returned RGB
