"""Choosing things by name, and versioned file formats: the shared checks."""

from __future__ import annotations


def lookup(registry: dict, name: str, what: str):
    """``registry[name]``; an unknown name is a ValueError listing the known ones."""
    try:
        return registry[name]
    except KeyError:
        msg = f"unknown {what} {name!r}; known: {sorted(registry)}"
        raise ValueError(msg) from None


def check_format(meta: dict, fmt: str, version: int, where: str, what: str, error=ValueError) -> None:
    """Raise ``error`` unless ``meta`` declares format ``fmt`` at ``version``."""
    if meta.get("format") != fmt:
        msg = f"{where}: not an envmatte {what} (format={meta.get('format')!r}, expected {fmt!r})"
        raise error(msg)
    if meta.get("version") != version:
        msg = f"{where}: {what} format version {meta.get('version')!r}, this envmatte reads version {version}"
        raise error(msg)
