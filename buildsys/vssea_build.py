"""The PEP 517 build backend of vssea: maturin's, with the wheel's platform tag chosen here.

maturin's own PEP 517 hook builds with ``--compatibility off`` (a ``linux_x86_64`` wheel that
needs the build machine's glibc) unless the build arguments say otherwise, and it ignores
``[tool.maturin] compatibility`` on that path. So that ``pip install .``, ``pip wheel .`` and
``python -m build`` all make the same portable wheel, this hook adds ``--zig --compatibility
manylinux_2_28``: zig (the ``ziglang`` build requirement) links against glibc 2.28's symbol
versions, so the wheel loads on any Linux with glibc >= 2.28 (Debian 10, RHEL 8, Ubuntu 18.10 and
later) and ``auditwheel show`` accepts the tag.

Build arguments given explicitly win: ``pip install . --config-settings=build-args="..."`` or
``MATURIN_PEP517_ARGS="..."`` (e.g. ``--compatibility off`` for a quick local build without
zig) are passed to maturin unchanged.

The wheel also carries the repository's ``docs/*.md`` as ``vssea/docs/`` (listed in its RECORD),
so the files the docstrings, messages and the report refer to are on a pip user's disk too
(``vssea docs NAME`` prints one). maturin's ``include`` cannot place them inside the package: it
keeps paths relative to the project root, which would put a top-level ``docs/`` in site-packages.
"""

from __future__ import annotations

import base64
import hashlib
import os
import pathlib
import shutil
import tempfile
import zipfile
from collections.abc import Mapping
from typing import Any

import maturin
from maturin import (  # noqa: F401  (the hooks this backend does not change)
    build_sdist,
    get_requires_for_build_editable,
    get_requires_for_build_sdist,
    get_requires_for_build_wheel,
    prepare_metadata_for_build_wheel,
)

#: What a build gets unless its caller gives its own build arguments.
DEFAULT_ARGS = "--zig --compatibility manylinux_2_28"


def _settings(config_settings: Mapping[str, Any] | None) -> dict[str, Any]:
    settings = dict(config_settings or {})
    given = "maturin.build-args" in settings or "build-args" in settings or os.environ.get("MATURIN_PEP517_ARGS")
    if not given:
        settings["maturin.build-args"] = DEFAULT_ARGS
    return settings


#: The documentation shipped in the wheel, from the project root.
DOCS = pathlib.Path(__file__).resolve().parent.parent / "docs"


def _record_line(name: str, data: bytes) -> str:
    digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
    return f"{name},sha256={digest},{len(data)}"


def add_docs(wheel: pathlib.Path, docs: pathlib.Path = DOCS) -> list[str]:
    """Rewrite ``wheel`` with every ``docs/*.md`` added as ``vssea/docs/*.md`` and the RECORD
    updated (PEP 376 hashes); returns the names added."""
    added = {f"vssea/docs/{p.name}": p.read_bytes() for p in sorted(docs.glob("*.md"))}
    tmp = pathlib.Path(tempfile.mkdtemp(dir=wheel.parent)) / wheel.name
    with zipfile.ZipFile(wheel) as zin, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
        record = next(n for n in zin.namelist() if n.endswith(".dist-info/RECORD"))
        for info in zin.infolist():
            if info.filename != record and info.filename not in added:
                zout.writestr(info, zin.read(info.filename))
        for name, data in added.items():
            zout.writestr(name, data)
        lines = [ln for ln in zin.read(record).decode().splitlines() if ln and ln.split(",")[0] not in added]
        rows = [ln for ln in lines if ln.split(",")[0] != record] + [_record_line(n, d) for n, d in added.items()]
        rows.append(f"{record},,")  # the RECORD lists itself without a hash
        zout.writestr(record, "\n".join(rows) + "\n")
    shutil.move(tmp, wheel)
    tmp.parent.rmdir()
    return list(added)


def build_wheel(
    wheel_directory: str, config_settings: Mapping[str, Any] | None = None, metadata_directory: str | None = None
) -> str:
    name = maturin.build_wheel(wheel_directory, _settings(config_settings), metadata_directory)
    wheel = pathlib.Path(wheel_directory) / name
    add_docs(wheel)
    keep_copy(wheel)
    return name


def keep_copy(wheel: pathlib.Path) -> pathlib.Path | None:
    """Put the finished wheel (docs included) over maturin's own copy in its output folder
    (``target/wheels/``, or ``$CARGO_TARGET_DIR/wheels/``), so the wheel ``pip install .`` installed
    can be checked afterwards (``.ci/run``) without a second build: pip builds in a fresh isolated
    environment each time, and cargo then rebuilds every crate."""
    folder = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", "target")) / "wheels"
    if not folder.is_dir():
        return None
    copy = folder / wheel.name
    shutil.copy2(wheel, copy)
    return copy


def build_editable(
    wheel_directory: str, config_settings: Mapping[str, Any] | None = None, metadata_directory: str | None = None
) -> str:
    return maturin.build_editable(wheel_directory, _settings(config_settings), metadata_directory)
