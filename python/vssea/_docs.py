"""The documentation files (``docs/*.md`` of the source tree), for a pip user as for a clone.

The wheel ships them as ``vssea/docs/`` (the build backend adds them); a source checkout or an
editable install reads the repository's ``docs/``. Docstrings, messages and the report refer to
them as ``docs/NAME.md``; ``vssea docs NAME`` (or ``python -m vssea docs NAME``) prints one.
"""

from __future__ import annotations

import pathlib

__all__ = ["folder", "names", "path"]


def folder() -> pathlib.Path | None:
    """The folder holding the documentation files: the installed package's ``docs/`` or, in a
    source checkout, the repository's; None if neither is there."""
    here = pathlib.Path(__file__).resolve().parent
    for candidate in (here / "docs", here.parent.parent / "docs"):
        if (candidate / "mechanics.md").is_file():
            return candidate
    return None


def names() -> list[str]:
    """The documents, by name without ``.md`` (``mechanics``, ``dynamics``, ...)."""
    d = folder()
    return sorted(p.stem for p in d.glob("*.md")) if d is not None else []


def path(name: str) -> pathlib.Path:
    """The file of document ``name`` (``"dynamics"``, ``"dynamics.md"`` or ``"docs/dynamics.md"``).

    Raises:
        FileNotFoundError: No such document (the message lists the ones there are).
    """
    stem = pathlib.PurePath(name).name.removesuffix(".md")
    d = folder()
    if d is None or not (d / f"{stem}.md").is_file():
        raise FileNotFoundError(f"no document {name!r}; documents: {', '.join(names()) or 'none installed'}")
    return d / f"{stem}.md"
