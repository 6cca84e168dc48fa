"""A report's sections as one self-contained HTML page and as Markdown."""

from __future__ import annotations

import base64
import html
from dataclasses import dataclass, field

#: The first table row of this name is the run's own (highlighted in HTML).
RUN_ROW = "This run"

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1200px;
margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:.5em 0;font-size:.9em}
th,td{border:1px solid #ccc;padding:.25em .6em;text-align:right}
th:first-child,td:first-child{text-align:left}
tr.run td{font-weight:bold;background:#eef6ee}
figure{margin:1em 0}figure img{max-width:100%;border:1px solid #ddd}
figcaption{font-size:.9em;color:#555}.meta{color:#666;font-size:.9em}
.scroll{max-height:30em;overflow:auto}
"""


@dataclass
class Section:
    """One block of the report: a title, optional text, table and images."""

    title: str
    text: str = ""
    table: tuple[tuple[str, ...], list[tuple[str, ...]]] | None = None
    images: list[tuple[str, bytes, str]] = field(default_factory=list)  # (name, png, caption)


def _md_inline(text: str) -> str:
    """Markdown's ``**bold**`` to HTML (the only markup the section texts use)."""
    parts = html.escape(text).split("**")
    return "".join(f"<b>{p}</b>" if k % 2 else p for k, p in enumerate(parts))


def _html_table(header: tuple[str, ...], rows: list[tuple[str, ...]]) -> list[str]:
    out = ['<div class="scroll">' if len(rows) > 20 else "<div>"]
    out.append("<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in header))
    for row in rows:
        cls = ' class="run"' if row and str(row[0]).startswith(RUN_ROW) else ""
        out.append(f"<tr{cls}>" + "".join(f"<td>{html.escape(c)}</td>" for c in row))
    out.append("</table></div>")
    return out


def render_html(title: str, meta: str, sections: list[Section]) -> str:
    """One HTML page, every image embedded as base64 PNG (nothing to fetch)."""
    out = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
        f'<p class="meta">{html.escape(meta)}</p>',
    ]
    for s in sections:
        out.append(f"<h2>{html.escape(s.title)}</h2>")
        if s.text:
            out.append(f"<p>{_md_inline(s.text)}</p>")
        if s.table is not None:
            out += _html_table(*s.table)
        for name, png, cap in s.images:
            b64 = base64.b64encode(png).decode("ascii")
            out.append(
                f'<figure id="{html.escape(name)}"><img alt="{html.escape(name)}" '
                f'src="data:image/png;base64,{b64}">'
                f"<figcaption>{html.escape(cap)}</figcaption></figure>"
            )
    out.append("</body></html>")
    return "\n".join(out) + "\n"


def render_markdown(title: str, meta: str, sections: list[Section], fig_dir: str) -> str:
    """Markdown with images referred to as ``fig_dir/<name>.png``."""
    out = [f"# {title}", "", f"_{meta}_", ""]
    for s in sections:
        out += [f"## {s.title}", ""]
        if s.text:
            out += [s.text, ""]
        if s.table is not None:
            header, rows = s.table
            out.append("| " + " | ".join(header) + " |")
            out.append("|" + "|".join("---" for _ in header) + "|")
            out += ["| " + " | ".join(c.replace("|", "\\|") for c in r) + " |" for r in rows]
            out.append("")
        for name, _, cap in s.images:
            out += [f"![{name}]({fig_dir}/{name}.png)", "", f"_{cap}_", ""]
    return "\n".join(out)
