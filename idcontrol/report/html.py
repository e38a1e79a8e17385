"""The report as a document: one list of blocks (:class:`Doc`), written as Markdown and as HTML.

The HTML page is self-contained: the CSS is inline and every figure is embedded as a
base64 PNG, so the one file can be sent around.
"""

from __future__ import annotations

import base64
import dataclasses
import html
import re
from dataclasses import dataclass
from pathlib import Path

__all__ = ["Doc", "to_markdown", "to_html"]


@dataclass
class Doc:
    """The report's content in order: headings, paragraphs, tables, figures, code, bullets, folds.

    Each block is a tuple ``(kind, ...)``; :func:`to_markdown` and :func:`to_html`
    write the same blocks, so both files always hold the same content.
    """

    blocks: list = dataclasses.field(default_factory=list)

    def h(self, level: int, text: str):
        self.blocks.append(("h", level, text))

    def p(self, text: str):
        self.blocks.append(("p", text))

    def table(self, head, body, note: str | None = None, name: str | None = None):
        """A table; ``name`` is its HTML ``id`` (one table per name) for the page's style."""
        self.blocks.append(("table", head, body, note, name))

    def figure(self, name: str, path: Path, caption: str):
        self.blocks.append(("figure", name, path, caption))

    def code(self, text: str):
        self.blocks.append(("code", text))

    def bullets(self, items):
        self.blocks.append(("ul", list(items)))

    def fold(self, summary: str, open: bool = True):
        """Start a foldable section (``<details>``; unfolded when ``open``), ended by :meth:`end_fold`."""
        self.blocks.append(("fold", summary, open))

    def end_fold(self):
        self.blocks.append(("end_fold",))


#: table columns that hold text (left-aligned); the others hold numbers (right-aligned)
_TEXT_COLUMNS = {"identifier", "controller", "signal", "plant", "condition", "seeds", "reason", "skipped: why",
                 "library", "version", "machine", "", "setting", "value", "where", "task", "why not",
                 "best identified", "second", "told apart", "rulers", "best direct", "oracle (true model +)",
                 "cost change at twice the horizon"}


def _md_escape(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def to_markdown(doc: Doc, out_dir: Path) -> str:
    lines: list[str] = []
    for b in doc.blocks:
        kind = b[0]
        if kind == "h":
            lines += ["#" * b[1] + " " + b[2], ""]
        elif kind == "p":
            lines += [b[1], ""]
        elif kind == "table":
            head, body, note = b[1], b[2], b[3]
            lines.append("| " + " | ".join(_md_escape(h) for h in head) + " |")
            lines.append("|" + "|".join("---" if h in _TEXT_COLUMNS else "--:" for h in head) + "|")
            lines += ["| " + " | ".join(_md_escape(c) for c in row) + " |" for row in body]
            lines.append("")
            if note:
                lines += [f"*{note}*", ""]
        elif kind == "figure":
            rel = b[2].relative_to(out_dir) if b[2].is_relative_to(out_dir) else b[2]
            lines += [f"![{b[1]}]({rel.as_posix()})", "", f"*{b[3]}*", ""]
        elif kind == "code":
            lines += ["```", b[1], "```", ""]
        elif kind == "ul":
            lines += [f"- {item}" for item in b[1]] + [""]
        elif kind == "fold":
            lines += [f"<details{' open' if b[2] else ''}><summary>{html.escape(b[1])}</summary>", ""]
        elif kind == "end_fold":
            lines += ["</details>", ""]
    return "\n".join(lines)


_CSS = """
body { font-family: -apple-system, 'Segoe UI', Helvetica, Arial, sans-serif; max-width: 1320px; margin: 1em auto;
       padding: 0 1em; color: #1d1d1f; line-height: 1.45; }
p, ul, figcaption { max-width: 80em; }
h1 { border-bottom: 2px solid #ddd; padding-bottom: .2em; margin: .3em 0 .4em; font-size: 1.8em; }
h2 { border-bottom: 1px solid #eee; padding-bottom: .2em; margin-top: 2em; }
table { border-collapse: collapse; margin: .6em 0 1.2em; font-size: 13px; }
th, td { border: 1px solid #d0d7de; padding: 3px 8px; }
th { background: #f3f5f7; text-align: left; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
tr:nth-child(even) td { background: #fafbfc; }
figure { margin: 1em 0 2em; }
figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { font-size: 13px; color: #555; margin-top: .3em; }
pre { background: #f6f8fa; padding: .7em; overflow-x: auto; font-size: 13px; }
p.note { font-size: 13px; color: #555; margin-top: -.6em; }
details { margin: .4em 0 1em; }
#headlines { font-size: 12.5px; }
#headlines th, #headlines td { padding: 2px 6px; white-space: nowrap; }
#headlines td:nth-child(3), #headlines td:last-child { white-space: normal; }
summary { cursor: pointer; font-weight: 600; font-size: 15px; margin: .6em 0; }
"""


_TD_NUM = '<td class="num">'


def to_html(doc: Doc, title: str) -> str:
    parts = ["<!DOCTYPE html>", "<html lang=\"en\"><head><meta charset=\"utf-8\">",
             f"<title>{html.escape(title)}</title>", f"<style>{_CSS}</style></head><body>"]
    for b in doc.blocks:
        kind = b[0]
        if kind == "h":
            parts.append(f"<h{b[1]}>{html.escape(b[2])}</h{b[1]}>")
        elif kind == "p":
            parts.append(f"<p>{_inline_html(b[1])}</p>")
        elif kind == "table":
            head, body, note, name = b[1], b[2], b[3], b[4]
            ident = f' id="{html.escape(name)}"' if name else ""
            parts.append(f"<table{ident}><thead><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head)
                         + "</tr></thead><tbody>")
            for row in body:
                cells = "".join(("<td>" if h in _TEXT_COLUMNS else _TD_NUM) + html.escape(str(c)) + "</td>"
                                for h, c in zip(head, row))
                parts.append(f"<tr>{cells}</tr>")
            parts.append("</tbody></table>")
            if note:
                parts.append(f"<p class=\"note\">{_inline_html(note)}</p>")
        elif kind == "figure":
            data = base64.b64encode(Path(b[2]).read_bytes()).decode("ascii")
            parts.append(f"<figure><img alt=\"{html.escape(b[1])}\" src=\"data:image/png;base64,{data}\">"
                         f"<figcaption>{_inline_html(b[3])}</figcaption></figure>")
        elif kind == "code":
            parts.append(f"<pre><code>{html.escape(b[1])}</code></pre>")
        elif kind == "ul":
            parts.append("<ul>" + "".join(f"<li>{_inline_html(i)}</li>" for i in b[1]) + "</ul>")
        elif kind == "fold":
            parts.append(f"<details{' open' if b[2] else ''}><summary>{html.escape(b[1])}</summary>")
        elif kind == "end_fold":
            parts.append("</details>")
    parts.append("</body></html>")
    return "\n".join(parts)


def _inline_html(text: str) -> str:
    """Escape, then the two bits of Markdown the report uses: `code` and **bold**."""
    t = html.escape(str(text))
    t = re.sub(r"`([^`]+)`", r"<code>\1</code>", t)
    t = re.sub(r"\*\*([^*]+)\*\*", r"<b>\1</b>", t)
    return t
