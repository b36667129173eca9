"""The demo report: an HTML page with images and tables, plus a JSON summary of every figure.

Stages add a :class:`Section`; images are written as PNG beside ``index.html``.
"""
from __future__ import annotations

import html
import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core import atomic
from ..core.imageio import write_png8, write_png_srgb


def _slug(s: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", s.lower()).strip("-") or "x"


@dataclass
class Section:
    title: str
    report: "Report"
    blocks: list = field(default_factory=list)
    figures: dict = field(default_factory=dict)
    status: str = "ok"
    seconds: float = 0.0

    def text(self, s: str) -> "Section":
        self.blocks.append(("p", s))
        return self

    def error(self, s: str) -> "Section":
        self.status = "failed"
        self.blocks.append(("error", s))
        return self

    def image(self, name: str, image, caption: str = "", *, srgb: bool = True, exposure: float = 1.0,
              width: int | None = None) -> Path:
        """Add an image: float linear RGB (encoded to sRGB), uint8 or a path to an existing PNG or SVG."""
        ext = ".svg" if isinstance(image, (str, Path)) and Path(image).suffix.lower() == ".svg" else ".png"
        fname = f"{_slug(self.title)}-{_slug(name)}{ext}"
        path = self.report.out / "img" / fname
        if isinstance(image, (str, Path)):
            data = Path(image).read_bytes()
            atomic.write_bytes(path, data, durable=False)
        else:
            a = np.asarray(image)
            if a.dtype == np.uint8:
                write_png8(path, a)
            elif srgb:
                write_png_srgb(path, a, exposure)
            else:
                write_png8(path, np.round(np.clip(a, 0, 1) * 255).astype(np.uint8))
        self.blocks.append(("img", (f"img/{fname}", caption, width)))
        return path

    def table(self, rows, header=None) -> "Section":
        self.blocks.append(("table", (header, [list(r) for r in rows])))
        return self

    def figure(self, key: str, value) -> "Section":
        """A measured figure, shown in the page and stored in report.json."""
        self.figures[key] = value
        return self


class Report:
    def __init__(self, out, title: str = "BTF Studio demo report"):
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        (self.out / "img").mkdir(exist_ok=True)
        self.title = title
        self.sections: list[Section] = []
        self.meta: dict = {}

    def section(self, title: str) -> Section:
        s = Section(title, self)
        self.sections.append(s)
        return s

    def summary(self) -> dict:
        return {"title": self.title, "meta": self.meta,
                "sections": [{"title": s.title, "status": s.status, "seconds": round(s.seconds, 3),
                              "figures": s.figures} for s in self.sections]}

    def write(self) -> Path:
        parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(self.title)}</title>",
                 "<style>body{font-family:sans-serif;max-width:1200px;margin:2em auto;color:#222}"
                 "img{max-width:100%;image-rendering:pixelated;border:1px solid #ccc}"
                 "figure{display:inline-block;margin:.5em;vertical-align:top}"
                 "table{border-collapse:collapse}td,th{border:1px solid #bbb;padding:2px 6px;font-size:90%}"
                 ".failed{color:#b00}.error{background:#fee;padding:.5em;white-space:pre-wrap}"
                 "h2 small{font-weight:normal;color:#777}</style></head><body>",
                 f"<h1>{html.escape(self.title)}</h1>"]
        if self.meta:
            parts.append("<p>" + ", ".join(f"{html.escape(str(k))}: {html.escape(str(v))}"
                                         for k, v in self.meta.items()) + "</p>")
        parts.append("<ol>" + "".join(f"<li><a href='#{_slug(s.title)}' class='{s.status}'>"
                                      f"{html.escape(s.title)}</a> ({s.status})</li>" for s in self.sections) + "</ol>")
        for s in self.sections:
            parts.append(f"<h2 id='{_slug(s.title)}' class='{s.status}'>{html.escape(s.title)} "
                         f"<small>{s.status}, {s.seconds:.1f} s</small></h2>")
            for kind, val in s.blocks:
                if kind == "p":
                    parts.append(f"<p>{html.escape(val)}</p>")
                elif kind == "error":
                    parts.append(f"<pre class='error'>{html.escape(val)}</pre>")
                elif kind == "img":
                    src, cap, w = val
                    wattr = f" width='{w}'" if w else ""
                    parts.append(f"<figure><img src='{src}'{wattr}><figcaption>{html.escape(cap)}"
                                 f"</figcaption></figure>")
                elif kind == "table":
                    header, rows = val
                    t = ["<table>"]
                    if header:
                        t.append("<tr>" + "".join(f"<th>{html.escape(str(h))}</th>" for h in header) + "</tr>")
                    for r in rows:
                        t.append("<tr>" + "".join(f"<td>{html.escape(_fmt(c))}</td>" for c in r) + "</tr>")
                    t.append("</table>")
                    parts.append("".join(t))
            if s.figures:
                parts.append("<table>" + "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(_fmt(v))}</td></tr>"
                                                 for k, v in s.figures.items()) + "</table>")
        parts.append("</body></html>")
        atomic.write_text(self.out / "index.html", "\n".join(parts), durable=False)
        atomic.write_json(self.out / "report.json", self.summary(), durable=False)
        return self.out / "index.html"


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, (dict, list)):
        return json.dumps(v, default=str)
    return str(v)
