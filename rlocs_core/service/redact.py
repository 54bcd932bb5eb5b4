"""What the service tells a client about its files: names, never absolute paths.

A plugin's error (``RlocsError``) names the file at fault by its full path, and plugin
parameters in the recipe can hold paths (weights, precomputed features). A client has no
use for the server's directory layout (user names, mount points), so each absolute path in
an answer is cut to its last component; the server's log keeps the full message.
"""

from __future__ import annotations

import re
from typing import Any

# An absolute POSIX, home (~/) or Windows (C:\) path: not inside a word, a URL (://) or a
# relative path, and up to the next space, quote or bracket.
_ABSOLUTE_PATH = re.compile(r"""(?<![\w:/.~-])(?:~|[A-Za-z]:)?[/\\][^\s'"`,;()\[\]{}<>]+""")


def public_text(text: str) -> str:
    """``text`` with every absolute path replaced by its file or directory name."""
    return _ABSOLUTE_PATH.sub(_name_of, text)


def public_value(value: Any) -> Any:
    """A JSON value (a recipe) with ``public_text`` applied to every string in it."""
    if isinstance(value, str):
        return public_text(value)
    if isinstance(value, dict):
        return {key: public_value(item) for key, item in value.items()}
    if isinstance(value, list):
        return [public_value(item) for item in value]
    return value


def _name_of(match: re.Match[str]) -> str:
    path = match.group(0)
    stripped = path.rstrip(".:")  # a sentence's full stop is not part of the name
    name = re.split(r"[/\\]", stripped.rstrip("/\\"))[-1]
    return (name or "/") + path[len(stripped):]
