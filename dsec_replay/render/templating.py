"""The one jinja2 environment (autoescaping on for HTML) shared by every page and Markdown file."""

from __future__ import annotations

import base64
import re
from functools import cache
from typing import Any

import jinja2

from dsec_replay import __version__

#: Characters that start Markdown or HTML markup anywhere in a line (GFM: ``~`` strikes through).
_MD_SPECIAL = re.compile(r"([\\`*\[\]<>|~#])")
#: ``_`` only emphasises at a word boundary (CommonMark: intraword ``_`` is literal).
_MD_UNDERSCORE = re.compile(r"(?<![0-9A-Za-z])_|_(?![0-9A-Za-z])")


def md_escape(value: Any) -> str:
    """Text safe inside Markdown (and the HTML a Markdown renderer makes of it): every character
    with a Markdown or HTML meaning is backslash-escaped, newlines become spaces."""
    text = "" if value is None else str(value)
    text = _MD_SPECIAL.sub(r"\\\1", text.replace("\r", " ").replace("\n", " "))
    return _MD_UNDERSCORE.sub(r"\\_", text)


def data_uri(png: bytes) -> str:
    """A PNG as a ``data:`` URI (a report is one self-contained file)."""
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


@cache
def environment() -> jinja2.Environment:
    """Templates of ``dsec_replay/render/templates``; ``.html.j2`` autoescaped, ``.md.j2`` not
    (Markdown templates escape with the ``md`` filter)."""
    env = jinja2.Environment(
        loader=jinja2.PackageLoader("dsec_replay.render", "templates"),
        autoescape=jinja2.select_autoescape(enabled_extensions=("html", "html.j2"), default_for_string=True),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        trim_blocks=True,
        lstrip_blocks=True,
    )
    env.filters["md"] = md_escape
    env.filters["data_uri"] = data_uri
    env.globals["tool_version"] = __version__
    return env


def render(template: str, **context: Any) -> str:
    """Render one template by name with ``context``."""
    return environment().get_template(template).render(**context)
