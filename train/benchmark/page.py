"""``index.html``: the results folder on one self-contained page (no network, no scripts): the
README table's text and tables, and every scenario's figures, referenced by relative path."""

from __future__ import annotations

import html
import re
from pathlib import Path

__all__ = ["markdown_to_html", "write_page"]

_CSS = """body{font-family:system-ui,sans-serif;max-width:1200px;margin:1em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #ccc;padding:2px 8px}
td.num,th.num{text-align:right}code{background:#f4f4f4;padding:0 2px}img{max-width:100%;border:1px solid #eee}
h3{margin-top:2em}"""


def _inline(text: str) -> str:
    """Escape, then ``code`` spans."""
    return re.sub(r"`([^`]*)`", r"<code>\1</code>", html.escape(text, quote=False))


def markdown_to_html(md: str) -> str:
    """The Markdown the report writes (``###`` headings, pipe tables, ``-`` lists, paragraphs) as HTML."""
    out: list[str] = []
    lines = md.splitlines()
    i = 0
    while i < len(lines):
        ln = lines[i]
        if ln.startswith("|"):
            rows = []
            while i < len(lines) and lines[i].startswith("|"):
                rows.append([c.strip() for c in lines[i].strip().strip("|").split("|")])
                i += 1
            align = ["num" if c.endswith(":") else "" for c in rows[1]] if len(rows) > 1 else []
            body = rows[2:] if len(rows) > 1 else []
            out.append(
                "<table><tr>"
                + "".join(f'<th class="{a}">{_inline(c)}</th>' for c, a in zip(rows[0], align, strict=False))
                + "</tr>"
            )
            out += [
                "<tr>" + "".join(f'<td class="{a}">{_inline(c)}</td>' for c, a in zip(r, align, strict=False)) + "</tr>"
                for r in body
            ]
            out.append("</table>")
            continue
        if ln.startswith("- "):
            items = []
            while i < len(lines) and lines[i].startswith("- "):
                items.append(f"<li>{_inline(lines[i][2:])}</li>")
                i += 1
            out.append("<ul>" + "".join(items) + "</ul>")
            continue
        if ln.startswith("### "):
            out.append(f'<h3 id="{html.escape(ln[4:].strip())}">{_inline(ln[4:])}</h3>')
        elif ln.strip():
            out.append(f"<p>{_inline(ln)}</p>")
        i += 1
    return "\n".join(out)


def write_page(out: Path, readme: str, scenarios: list[str]) -> Path:
    """Write ``out/index.html``: ``readme`` (README_table.md's text) and, per scenario, the
    ``plots/`` figures that exist (PNG, each linked to its SVG)."""
    parts = [markdown_to_html(readme)]
    for sc in scenarios:
        figs = [p for p in (f"plots/learning_{sc}.png", f"plots/trajectory_{sc}.png") if (out / p).exists()]
        if figs:
            parts.append(f"<h3>Figures: {html.escape(sc)}</h3>")
            for p in figs:
                svg = p[:-4] + ".svg"
                link = svg if (out / svg).exists() else p
                parts.append(f'<p><a href="{link}"><img src="{p}" alt="{html.escape(Path(p).stem)}"></a></p>')
    page = (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>hmrc benchmark results</title>'
        f"<style>{_CSS}</style></head><body>\n<h1>hmrc benchmark results</h1>\n"
        + "\n".join(parts)
        + "\n</body></html>\n"
    )
    path = out / "index.html"
    path.write_text(page)
    return path
