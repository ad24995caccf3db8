"""Compare the packages installed in this environment with the committed lock.

Run by ``make test-latest`` after installing the newest versions that pyproject.toml's ranges allow:
it prints one line per package whose version differs from ``requirements/lock.txt`` (or that the
lock does not list), so that a failing suite can be traced to the release that broke it.

    python tools/lock_diff.py [requirements/lock.txt] [--json]
"""

from __future__ import annotations

import json
import re
import sys
from importlib import metadata
from pathlib import Path

from packaging.markers import Marker
from packaging.utils import canonicalize_name

_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;]+)\s*(?:;\s*(.+))?$")


def read_lock(path: Path) -> dict[str, str]:
    """The lock's ``name==version`` pins that apply to this interpreter and platform."""
    pins: dict[str, str] = {}
    for line in path.read_text().splitlines():
        m = _PIN.match(line.strip())
        if m is None:
            continue
        name, version, marker = m.groups()
        if marker and not Marker(marker).evaluate():
            continue
        pins[canonicalize_name(name)] = version
    if not pins:
        raise ValueError(f"{path}: no 'name==version' pins found")
    return pins


def installed() -> dict[str, str]:
    return {canonicalize_name(d.metadata["Name"]): d.version for d in metadata.distributions()}


def compare(lock: dict[str, str], have: dict[str, str]) -> list[dict]:
    rows = []
    for name in sorted(set(lock) | set(have)):
        if name in {"gpgrasp", "pip"}:
            continue
        a, b = lock.get(name), have.get(name)
        if a != b and b is not None:
            rows.append({"package": name, "lock": a, "installed": b})
    return rows


def main(argv: list[str]) -> int:
    args = [a for a in argv if a != "--json"]
    path = Path(args[0] if args else Path(__file__).resolve().parents[1] / "requirements" / "lock.txt")
    rows = compare(read_lock(path), installed())
    if "--json" in argv:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"{len(rows)} installed package(s) differ from {path.name}:")
    for r in rows:
        print(f"  {r['package']:<28} lock {r['lock'] or '(not in lock)':<22} installed {r['installed']}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
