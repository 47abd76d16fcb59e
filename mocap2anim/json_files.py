"""The tool's own small JSON files (camera, tag board): read one, or fail with one error line."""

from __future__ import annotations

import json
import os
from pathlib import Path

from .errors import InputError

__all__ = ["read_json_document"]


def read_json_document(path: str | os.PathLike, what: str, format_name: str, version: int = 1) -> dict:
    """The document of a JSON file that says it is ``format_name``, version ``version``.

    Parameters
    ----------
    path : path-like
    what : str
        How the messages name the file (e.g. ``"camera file"``).
    format_name, version : the ``format`` and ``version`` fields expected.

    Raises
    ------
    InputError
        Missing, not JSON, another format or version (the message names the file and the field).
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{what} {str(path)!r} does not exist")
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{what} {str(path)!r} is not valid JSON ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != format_name:
        found = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise InputError(f"{what} {str(path)!r}: format is {found!r}, expected {format_name!r}")
    if doc.get("version") != version:
        raise InputError(f"{what} {str(path)!r}: version is {doc.get('version')!r}, expected {version}")
    return doc
