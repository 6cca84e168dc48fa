"""Passwords out of anything satpose prints or saves.

A storage URL such as ``postgresql://user:password@host/db`` is shown as
``postgresql://user:***@host/db`` in every message, log line and file; the password
itself is better passed through PostgreSQL's own means (``PGPASSWORD``, a password
file) and left out of the URL.
"""

from __future__ import annotations

import re
from urllib.parse import unquote

MASK = "***"

# Hand-written rather than SQLAlchemy's URL.render_as_string(hide_password=True): that
# parses one well-formed URL, while this masks every URL inside any text (a command
# line, a driver's error message), also ones that do not parse, and a password given
# as a query parameter (``?password=...``).
_USERINFO = re.compile(r"(?P<head>[A-Za-z][A-Za-z0-9+.\-]*:/{0,3}[^\s:/@]*:)(?P<pw>[^\s/]*)@")
_QUERY = re.compile(r"(?P<head>[?&;](?:password|passwd|pwd)=)(?P<pw>[^&;\s]*)", re.IGNORECASE)


def _passwords(text: str) -> set[str]:
    found = {m["pw"] for m in _USERINFO.finditer(text)} | {m["pw"] for m in _QUERY.finditer(text)}
    return {p for p in found | {unquote(p) for p in found} if p and p != MASK}


def redact(text: str, *urls: str) -> str:
    """``text`` with the password of every URL in it masked; the passwords of ``urls``
    (e.g. the URL a driver's error message is about) are masked wherever they appear,
    also bare."""
    text = str(text)
    secrets: set[str] = set()
    for url in urls:
        secrets |= _passwords(str(url))
    text = _USERINFO.sub(lambda m: f"{m['head']}{MASK if m['pw'] else ''}@", text)
    text = _QUERY.sub(lambda m: f"{m['head']}{MASK if m['pw'] else ''}", text)
    for s in sorted(secrets, key=len, reverse=True):
        text = text.replace(s, MASK)
    return text


def mask_url(url: str) -> str:
    """A storage URL as it may be shown: its password masked
    (``postgresql://user:***@host/db``); URLs without one are unchanged."""
    return redact(url)


__all__ = ["MASK", "mask_url", "redact"]
