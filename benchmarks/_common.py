"""Shared helpers for the benchmark scripts: argument parsing, the shared meshes, table printing."""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
from pathlib import Path

# ../shared/objects beside the checkout, or the folder named by GPGRASP_SHARED_OBJECTS (a git worktree
# lives elsewhere)
SHARED_OBJECTS = Path(
    os.environ.get("GPGRASP_SHARED_OBJECTS")
    or Path(__file__).resolve().parents[1].parent / "shared" / "objects"
)
SHARED_MESHES = {
    "bunny": SHARED_OBJECTS / "stanford_bunny.stl",
    "mustard": SHARED_OBJECTS / "ycb" / "YcbMustardBottle" / "textured_simple_reoriented.obj",
    "coffee_can": SHARED_OBJECTS / "ycb" / "YcbMasterChefCan" / "textured_simple_reoriented.obj",
    "cracker_box": SHARED_OBJECTS / "ycb" / "YcbCrackerBox" / "textured_simple_reoriented.obj",
}


def parser(description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    p.add_argument("--seed", type=int, default=0)
    return p


def shared_objects(names) -> list[tuple[str, str]]:
    """(label, path) of the shared meshes that exist; a note on stderr for those that do not."""
    out = []
    for name in names:
        path = SHARED_MESHES[name]
        if path.is_file():
            out.append((name, str(path)))
        else:
            print(f"note: {path} not found, {name} skipped", file=sys.stderr)
    return out


def machine() -> dict:
    return {"python": platform.python_version(), "cpus": os.cpu_count(), "machine": platform.machine()}


def emit(title: str, columns: list[str], rows: list[dict], as_json: bool, extra: dict | None = None) -> None:
    """Print ``rows`` as an aligned table, or everything as one JSON object."""
    if as_json:
        print(json.dumps({"benchmark": title, "machine": machine(), "rows": rows, **(extra or {})}, indent=2))
        return
    print(title)
    widths = [max(len(c), *(len(_fmt(r.get(c))) for r in rows)) for c in columns]
    print("  ".join(c.rjust(w) for c, w in zip(columns, widths, strict=True)))
    for r in rows:
        print("  ".join(_fmt(r.get(c)).rjust(w) for c, w in zip(columns, widths, strict=True)))
    for k, v in (extra or {}).items():
        print(f"{k}: {v}")


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return "" if v is None else str(v)
