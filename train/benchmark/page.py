"""``index.html``: the results folder on one self-contained page (no network, no scripts, no other
file): a table of contents, the README table's text and tables, and every scenario's figures,
embedded as ``data:`` URIs, so the page can be mailed or moved on its own."""

from __future__ import annotations

import base64
import html
import re
from pathlib import Path

__all__ = ["markdown_to_html", "write_page"]

_CSS = """body{font-family:system-ui,sans-serif;max-width:1200px;margin:1em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #ccc;padding:2px 8px}
td.num,th.num{text-align:right}code{background:#f4f4f4;padding:0 2px}img{max-width:100%;border:1px solid #eee}
h3{margin-top:2em}nav ul{columns:3}"""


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


def _anchor(text: str) -> str:
    """An ``id`` for a heading: lower case, non-alphanumerics as ``-``."""
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")


def _data_uri(path: Path) -> str:
    return "data:image/png;base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def write_page(out: Path, readme: str, scenarios: list[str]) -> Path:
    """Write ``out/index.html``: a table of contents, ``readme`` (README_table.md's text) and, per
    scenario, the ``plots/`` PNG figures that exist, embedded (the SVGs stay beside them in
    ``plots/``)."""
    body = markdown_to_html(readme)
    headings = re.findall(r"<h3 id=\"[^\"]*\">(.*?)</h3>", body)
    body = re.sub(
        r"<h3 id=\"[^\"]*\">(.*?)</h3>",
        lambda m: f'<h3 id="{_anchor(re.sub("<[^>]+>", "", m.group(1)))}">{m.group(1)}</h3>',
        body,
    )
    toc = [(_anchor(re.sub("<[^>]+>", "", h)), h) for h in headings]
    parts = [body]
    for sc in scenarios:
        figs = [p for p in (f"plots/learning_{sc}.png", f"plots/trajectory_{sc}.png") if (out / p).exists()]
        if figs:
            title = f"Figures: {sc}"
            toc.append((_anchor(title), html.escape(title)))
            parts.append(f'<h3 id="{_anchor(title)}">{html.escape(title)}</h3>')
            for p in figs:
                img = f'<img src="{_data_uri(out / p)}" alt="{html.escape(Path(p).stem)}">'
                parts.append(f"<figure>{img}<figcaption>{p}</figcaption></figure>")
    nav = "<nav><h2>Contents</h2><ul>" + "".join(f'<li><a href="#{a}">{h}</a></li>' for a, h in toc) + "</ul></nav>"
    page = (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>hmrc benchmark results</title>'
        f"<style>{_CSS}</style></head><body>\n<h1>hmrc benchmark results</h1>\n{nav}\n"
        + "\n".join(parts)
        + "\n</body></html>\n"
    )
    path = out / "index.html"
    path.write_text(page)
    return path
