"""Run directories and the report writers (Markdown + self-contained HTML)."""

from __future__ import annotations

import base64
import datetime as _dt
import html
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from assemblykit._io import write_text


def make_run_dir(root: str | Path, name: str, stamp: str | None = None) -> Path:
    """Create ``root/<name>/<timestamp>/`` (a suffix keeps it unique) and return it."""
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_") or "run"
    stamp = stamp or _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = Path(root) / safe
    path = base / stamp
    i = 1
    while path.exists():
        path = base / f"{stamp}-{i}"
        i += 1
    path.mkdir(parents=True)
    return path


def fmt(v: Any, digits: int = 4) -> str:
    """Format a table cell: floats rounded, intervals as [lo, hi], None as '–'."""
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.{digits}f}" if abs(v) < 1e4 else f"{v:.3g}"
    if isinstance(v, (list, tuple)) and len(v) == 2 and all(isinstance(x, float) for x in v):
        return f"[{v[0]:.{digits}f}, {v[1]:.{digits}f}]"
    return str(v)


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    lines += ["| " + " | ".join(fmt(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


class Report:
    """Sections of text, tables and figures written as ``report.md`` and ``report.html``.

    Figures are referenced by relative path in Markdown and embedded (base64) in HTML, so
    the HTML file is self-contained.
    """

    def __init__(self, title: str):
        self.title = title
        self._blocks: list[tuple[str, Any]] = []

    def heading(self, text: str, level: int = 2) -> None:
        self._blocks.append(("heading", (level, text)))

    def text(self, text: str) -> None:
        self._blocks.append(("text", text))

    def table(
        self, headers: Sequence[str], rows: Sequence[Sequence[Any]], caption: str = ""
    ) -> None:
        self._blocks.append(("table", (list(headers), [list(r) for r in rows], caption)))

    def figure(self, path: str | Path | None, caption: str = "") -> None:
        if path is not None:
            self._blocks.append(("figure", (Path(path), caption)))

    def write(self, run_dir: str | Path) -> tuple[Path, Path]:
        run_dir = Path(run_dir)
        md = [f"# {self.title}", ""]
        body = [f"<h1>{html.escape(self.title)}</h1>"]
        for kind, value in self._blocks:
            if kind == "heading":
                level, text = value
                md += ["#" * level + " " + text, ""]
                body.append(f"<h{level}>{html.escape(text)}</h{level}>")
            elif kind == "text":
                md += [value, ""]
                body.append(f"<p>{html.escape(value)}</p>")
            elif kind == "table":
                headers, rows, caption = value
                if caption:
                    md += [f"*{caption}*", ""]
                md += [markdown_table(headers, rows), ""]
                cells = "".join(f"<th>{html.escape(h)}</th>" for h in headers)
                trs = "".join(
                    "<tr>" + "".join(f"<td>{html.escape(fmt(c))}</td>" for c in r) + "</tr>"
                    for r in rows
                )
                cap = f"<caption>{html.escape(caption)}</caption>" if caption else ""
                body.append(f"<table>{cap}<tr>{cells}</tr>{trs}</table>")
            elif kind == "figure":
                path, caption = value
                rel = path.relative_to(run_dir) if path.is_relative_to(run_dir) else path
                md += [f"![{caption}]({rel.as_posix()})", f"*{caption}*" if caption else "", ""]
                data = base64.b64encode(path.read_bytes()).decode()
                body.append(
                    f'<figure><img src="data:image/png;base64,{data}" alt="{html.escape(caption)}">'
                    f"<figcaption>{html.escape(caption)}</figcaption></figure>"
                )
        style = (
            "body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em}"
            "table{border-collapse:collapse;margin:1em 0;font-size:13px}"
            "td,th{border:1px solid #ccc;padding:3px 7px;text-align:right}"
            "th{background:#eee}caption{caption-side:bottom;font-style:italic}"
            "img{max-width:100%}figcaption{font-style:italic;font-size:13px}"
        )
        page = (
            f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(self.title)}"
            f"</title><style>{style}</style></head><body>{''.join(body)}</body></html>\n"
        )
        return (
            write_text(run_dir / "report.md", "\n".join(md)),
            write_text(run_dir / "report.html", page),
        )
