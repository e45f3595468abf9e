"""Check a built wheel is what the project ships: abi3, tagged ``manylinux_2_28``, accepted by
``auditwheel show`` for that policy or an older one, and carrying the documentation.

Usage: ``python buildsys/check_wheel.py WHEEL [--installed]``; ``--installed`` also checks that
the vssea of this Python was installed from exactly this wheel (every file's hash in its RECORD
matches the installed file's). ``.ci/run`` runs it on the wheel its ``pip install ".[test]"``
built. Exits 1 with the reason otherwise.
"""

from __future__ import annotations

import re
import subprocess
import sys
import zipfile


def _installed_differs(wheel: str) -> list[str]:
    """Files of ``wheel`` whose installed copy (this Python's vssea) differs or is missing."""
    import importlib.metadata

    dist = importlib.metadata.distribution("vssea")
    bad = []
    with zipfile.ZipFile(wheel) as z:
        for name in z.namelist():
            if ".dist-info/" in name:
                continue
            path = dist.locate_file(name)
            if not path.is_file() or path.read_bytes() != z.read(name):
                bad.append(name)
    return bad


def main(argv: list[str]) -> int:
    installed = "--installed" in argv
    (wheel,) = [a for a in argv if a != "--installed"]
    name = wheel.rsplit("/", 1)[-1]
    problems = []
    if "-abi3-" not in name:
        problems.append(f"{name} is not an abi3 wheel")
    if not name.endswith("manylinux_2_28_x86_64.whl"):
        problems.append(f"{name} is not tagged manylinux_2_28_x86_64")
    show = subprocess.run([sys.executable, "-m", "auditwheel", "show", wheel], capture_output=True, text=True)
    print(show.stdout.strip())
    m = re.search(r'consistent with\s+the following platform tag:\s*"manylinux_(\d+)_(\d+)_x86_64"', show.stdout)
    if show.returncode != 0 or not m:
        problems.append(f"auditwheel show does not accept it: {show.stdout.strip()} {show.stderr.strip()}")
    elif (int(m.group(1)), int(m.group(2))) > (2, 28):
        problems.append(f"it needs manylinux_{m.group(1)}_{m.group(2)}, newer than the tag's 2_28")
    with zipfile.ZipFile(wheel) as z:
        docs = [n for n in z.namelist() if n.startswith("vssea/docs/") and n.endswith(".md")]
    if "vssea/docs/mechanics.md" not in docs:
        problems.append("the documentation (vssea/docs/*.md) is missing")
    if installed:
        differ = _installed_differs(wheel)
        if differ:
            problems.append(f"the installed vssea is not this wheel: {len(differ)} files differ ({', '.join(differ[:3])} ...)")
    for p in problems:
        print(f"check_wheel: {p}", file=sys.stderr)
    if not problems:
        print(f"check_wheel: {name}: abi3, manylinux_2_28 (auditwheel: manylinux_{m.group(1)}_{m.group(2)}), {len(docs)} docs")
    return 1 if problems else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
