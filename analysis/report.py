"""Self-contained HTML reports and an all-or-nothing output folder.

:class:`ReportFolder` collects files (JSON, PNG figures) in a temporary
folder beside the destination and moves the whole folder into place only
when :meth:`ReportFolder.commit` runs, so a run that fails leaves no
half-written report (and an older report at the destination stays as it
was).  :func:`html_report` builds one page with the figures embedded as
base64 PNGs and tables that put two sets of numbers side by side.

Examples
--------
>>> import tempfile, pathlib
>>> out = pathlib.Path(tempfile.mkdtemp()) / "report"
>>> with ReportFolder(out) as folder:
...     _ = folder.write_json("results.json", {"K": [[1.0, 2.0]]})
...     _ = folder.write_text("report.html", html_report("Demo", [("Numbers", "<p>ok</p>")]))
>>> sorted(p.name for p in out.iterdir())
['report.html', 'results.json']
"""

from __future__ import annotations

import base64
import html
import io
import json
import shutil
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["ReportFolder", "figure_png", "html_report", "html_table", "jsonable"]


def jsonable(value: Any) -> Any:
    """Numpy arrays and scalars as lists and floats, recursively; NaN and Inf as the
    strings ``"nan"``, ``"inf"`` (JSON has no such numbers)."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return str(value)
    return value


def figure_png(fig: Any, dpi: int = 110) -> bytes:
    """A matplotlib figure as PNG bytes (the figure is closed)."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


class ReportFolder:
    """Write files into ``destination`` all at once (see the module documentation)."""

    def __init__(self, destination: str | Path):
        self.destination = Path(destination)
        self.destination.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = Path(tempfile.mkdtemp(prefix=f".{self.destination.name}.",
                                         dir=self.destination.parent))
        self.files: list[str] = []

    def write_bytes(self, name: str, data: bytes) -> Path:
        path = self.tmp / name
        path.write_bytes(data)
        self.files.append(name)
        return path

    def write_text(self, name: str, text: str) -> Path:
        return self.write_bytes(name, text.encode())

    def write_json(self, name: str, data: Any) -> Path:
        return self.write_text(name, json.dumps(jsonable(data), indent=1, allow_nan=False))

    def commit(self) -> Path:
        """Replace the destination by the collected files."""
        self.tmp.chmod(0o755)
        old = None
        if self.destination.exists():
            old = self.destination.with_name(f".{self.destination.name}.old")
            if old.exists():
                shutil.rmtree(old)
            self.destination.rename(old)
        self.tmp.rename(self.destination)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        return self.destination

    def discard(self) -> None:
        shutil.rmtree(self.tmp, ignore_errors=True)

    def __enter__(self) -> ReportFolder:
        return self

    def __exit__(self, exc_type: Any, *_: Any) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.discard()


def html_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """An HTML table; numbers are printed with 6 significant digits."""
    def cell(v: Any) -> str:
        if isinstance(v, (float, np.floating)):
            return f"{v:.6g}"
        return html.escape(str(v))

    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{cell(v)}</td>" for v in row) + "</tr>"
                   for row in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


_STYLE = """
body { font-family: system-ui, sans-serif; max-width: 1100px; margin: 2em auto; color: #1f2937; }
h1 { font-size: 1.6em; } h2 { font-size: 1.25em; margin-top: 2em; border-bottom: 1px solid #ddd; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }
th, td { border: 1px solid #d1d5db; padding: 4px 8px; text-align: right; }
th { background: #f3f4f6; } td:first-child, th:first-child { text-align: left; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { font-size: 0.85em; color: #4b5563; }
.note { background: #fffbeb; border-left: 4px solid #f59e0b; padding: 0.5em 1em; }
"""


def html_report(title: str, sections: Sequence[tuple[str, str]],
                figures: Sequence[tuple[str, bytes]] = (), subtitle: str = "") -> str:
    """One self-contained page: sections of HTML and figures embedded as PNG.

    Parameters
    ----------
    title, subtitle
        Page heading.
    sections
        ``(heading, html)`` pairs, in order.
    figures
        ``(caption, png bytes)`` pairs, shown after the sections.
    """
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}"
             f"</title><style>{_STYLE}</style></head><body><h1>{html.escape(title)}</h1>"]
    if subtitle:
        parts.append(f"<p>{html.escape(subtitle)}</p>")
    for heading, body in sections:
        parts.append(f"<h2>{html.escape(heading)}</h2>{body}")
    if figures:
        parts.append("<h2>Figures</h2>")
    for caption, png in figures:
        data = base64.b64encode(png).decode()
        parts.append(f"<figure><img alt='{html.escape(caption)}' "
                     f"src='data:image/png;base64,{data}'><figcaption>{html.escape(caption)}"
                     "</figcaption></figure>")
    parts.append("</body></html>")
    return "\n".join(parts)
