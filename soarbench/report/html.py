"""The report's front pages: index.md (links the files) and a self-contained index.html.

### Description
Both pages state, for each group, the number of trials (and which seeds), the interval method and
the config (the agent fields), then the notes (runs left out, single trials, skipped figures), the
tables beside the paper's values, and the figures. ``index.html`` embeds every figure as a base64
PNG, so the one file can be mailed or attached.
"""

from __future__ import annotations

import base64
import html
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from soarbench.report.tables import CITATION, formatted, to_markdown


@dataclass
class Section:
    """A table or a figure of the report."""

    title: str
    caption: str
    table: pd.DataFrame | None = None  # shown as a table
    image: Path | None = None  # PNG shown as a figure
    files: tuple[Path, ...] = ()  # the files written for it (links)


def config_text(cfg: dict) -> str:
    """Agent fields as k=v, for the groups table."""
    return ", ".join(f"{k}={v}" for k, v in cfg.items() if k != "params" or v) or "(no config)"


def write_index(out_dir: Path, title: str, groups: pd.DataFrame, notes: list[str],
                sections: list[Section]) -> tuple[Path, Path]:
    """Write index.md and index.html into ``out_dir``; returns their paths."""
    md = [f"# {title}", "", f"Paper values: {CITATION}.", "", "## Groups", "",
          to_markdown(groups), ""]
    if notes:
        md += ["## Notes", ""] + [f"- {n}" for n in notes] + [""]
    for s in sections:
        md += [f"## {s.title}", "", s.caption, ""]
        if s.table is not None:
            md += [to_markdown(s.table), ""]
        if s.image is not None:
            md += [f"![{s.title}]({s.image.name})", ""]
        if s.files:
            md += ["Files: " + ", ".join(f"[{p.name}]({p.name})" for p in s.files), ""]
    md_path = out_dir / "index.md"
    md_path.write_text("\n".join(md))

    esc = html.escape
    body = [f"<h1>{esc(title)}</h1>", f"<p>Paper values: {esc(CITATION)}.</p>", "<h2>Groups</h2>",
            formatted(groups).to_html(index=False, escape=True)]
    if notes:
        body += ["<h2>Notes</h2><ul>"] + [f"<li>{esc(n)}</li>" for n in notes] + ["</ul>"]
    for s in sections:
        body += [f"<h2>{esc(s.title)}</h2>", f"<p>{esc(s.caption)}</p>"]
        if s.table is not None:
            body.append(formatted(s.table).to_html(index=False, escape=True))
        if s.image is not None:
            data = base64.b64encode(s.image.read_bytes()).decode("ascii")
            body.append(f'<img alt="{esc(s.title)}" src="data:image/png;base64,{data}">')
    page = ("<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\">"
            f"<title>{esc(title)}</title><style>body{{font-family:sans-serif;max-width:1100px;"
            "margin:auto}table{border-collapse:collapse;font-size:13px}td,th{border:1px solid "
            "#ccc;padding:2px 6px}img{max-width:100%}</style></head><body>\n"
            + "\n".join(body) + "\n</body></html>\n")
    html_path = out_dir / "index.html"
    html_path.write_text(page)
    return md_path, html_path

