"""HTML pages of the bench from jinja2 templates (``harness/templates``), autoescaped.

Every page extends ``base.html`` (style, and a click-to-zoom for figures). Figures are SVG
files embedded as data URIs, so a page stays one self-contained file that scales without
blur when a reader zooms (:func:`save_figure`).
"""
from __future__ import annotations

import base64
import functools
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import jinja2  # loads where a page is rendered: a study's worker renders none

__all__ = ["render", "save_figure", "data_uri"]

_MIME = {".svg": "image/svg+xml", ".png": "image/png"}


def data_uri(path: str | Path) -> str:
    """A figure file as a ``data:`` URI (SVG or PNG)."""
    p = Path(path)
    return f"data:{_MIME.get(p.suffix.lower(), 'application/octet-stream')};base64," + base64.b64encode(
        p.read_bytes()).decode()


def _fmt(spec: str) -> Callable[[Any], str]:
    def f(v: Any) -> str:
        if v is None:
            return ""
        try:
            x = float(v)
        except (TypeError, ValueError):
            return str(v)
        return format(x, spec)
    return f


@functools.lru_cache(maxsize=1)
def _env() -> jinja2.Environment:
    import jinja2

    env = jinja2.Environment(loader=jinja2.PackageLoader("harness", "templates"),
                             autoescape=jinja2.select_autoescape(["html", "xml"], default=True),
                             undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True)
    env.filters.update(g=_fmt("g"), g3=_fmt(".3g"), g4=_fmt(".4g"), data_uri=data_uri,
                       by_name=lambda checks: {c.name: c for c in checks})
    env.globals["g4"] = _fmt(".4g")
    return env


def render(template: str, **context: Any) -> str:
    """The page ``template`` rendered with ``context`` (every value escaped unless marked safe)."""
    return _env().get_template(template).render(**context)


def save_figure(fig: Any, path: Path) -> Path:
    """Save a matplotlib figure as SVG (text as text, reproducible ids) at ``path`` (suffix .svg)."""
    import matplotlib

    path = Path(path).with_suffix(".svg")
    with matplotlib.rc_context({"svg.fonttype": "none", "svg.hashsalt": "manifold-bench"}):
        fig.savefig(path, format="svg", metadata={"Date": None})
    return path
