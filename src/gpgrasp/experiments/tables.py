"""The paper's tables as data: rows of our figures with the paper's beside them, written as
Markdown and CSV with the machine and the seed recorded."""

from __future__ import annotations

import csv
import io
import math
import os
import platform
from dataclasses import dataclass, field
from pathlib import Path

from .._io import atomic_write

__all__ = ["PAPER", "Table", "machine_info", "rate_interval", "wilson_interval"]

#: The paper's published figures, by table.
PAPER = {
    "table3": {  # points kept, filtering s, modelling s (8 GB, 2.4 GHz machine)
        "cylinder": (59, 24.51, 0.34),
        "bunny": (71, 24.15, 0.51),
        "spray_bottle": (61, 22.62, 0.28),
        "jug": (71, 16.25, 0.31),
    },
    "table4": {  # grasps of 1000, s per trial, Q (cm)
        "cylinder": ("797", "17.51 +- 8.03", "0.065 +- 0.064"),
        "bunny": ("864", "18.31 +- 10.25", "0.0104 +- 0.029"),
        "spray_bottle": ("986", "8.46 +- 3.25", "0.013 +- 0.32"),
        "jug": ("914", "26.52 +- 13.58", "0.38 +- 0.75"),
    },
    "table5": {  # Barrett MAE (rad), overall
        "J1": "0.16 +- 0.01",
        "J2": "0.17 +- 0.01",
        "J3": "0.21 +- 0.007",
        "J4": "0.36 +- 0.02",
    },
    "table6": {  # % stable grasps, uncertainty-aware controller, real Allegro
        "cylinder": {0.03: 40.0, 0.06: 43.3, 0.10: 30.0},
        "spray_bottle": {0.03: 63.3, 0.06: 33.3, 0.10: 26.7},
        "jug": {0.03: 56.7, 0.06: 30.0, 0.10: 23.3},
    },
    "table7": {  # % stable grasps at S_thresh < 0.03: uncertainty-aware vs position control
        "cylinder": (40.0, 16.7),
        "spray_bottle": (63.3, 10.0),
        "jug": (56.7, 13.3),
    },
}


def wilson_interval(successes: int, trials: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval of a binomial rate (fractions; ``z`` 1.96: 95 %).

    ``(p + z^2/2n +- z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)`` with ``p = successes / trials``;
    unlike the normal approximation it stays inside [0, 1] and is not empty at 0 or n successes.
    ``(0, 1)`` for no trials.
    """
    k, n = int(successes), int(trials)
    if n < 0 or not 0 <= k <= max(n, 0):
        raise ValueError(f"need 0 <= successes <= trials, got {k} of {n}")
    if n == 0:
        return 0.0, 1.0
    p = k / n
    centre = p + z * z / (2 * n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    den = 1 + z * z / n
    return max(0.0, (centre - half) / den), min(1.0, (centre + half) / den)


def rate_interval(successes: int, trials: int) -> str:
    """A table cell for the Wilson 95 % interval in percent, ``"[38.2, 73.4]"`` (``"-"`` for none)."""
    if not trials:
        return "-"
    lo, hi = wilson_interval(successes, trials)
    return f"[{100 * lo:.1f}, {100 * hi:.1f}]"


def machine_info() -> dict:
    """The machine a table was made on."""
    from .. import __version__

    return {
        "gpgrasp": __version__,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
    }


@dataclass
class Table:
    """A reproduced table: ``rows`` (dicts in column order) and notes on how it was made."""

    name: str
    title: str
    rows: list[dict]
    notes: list[str] = field(default_factory=list)
    seed: int | None = None

    @property
    def columns(self) -> list[str]:
        cols: list[str] = []
        for r in self.rows:
            cols += [c for c in r if c not in cols]
        return cols

    def filled(self) -> bool:
        """Every row has every column."""
        cols = self.columns
        return bool(self.rows) and all(r.get(c) not in (None, "") for r in self.rows for c in cols)

    def to_markdown(self) -> str:
        cols = self.columns
        lines = [f"# {self.title}", ""]
        lines.append("| " + " | ".join(cols) + " |")
        lines.append("|" + "|".join(" --- " for _ in cols) + "|")
        for r in self.rows:
            lines.append("| " + " | ".join(_cell(r.get(c)) for c in cols) + " |")
        lines.append("")
        info = machine_info()
        lines.append(
            f"Machine: {info['processor']}, {info['cpus']} CPUs, {info['platform']}, Python "
            f"{info['python']}, gpgrasp {info['gpgrasp']}. Seed: {self.seed}."
        )
        lines += [f"- {n}" for n in self.notes]
        return "\n".join(lines) + "\n"

    def to_csv(self) -> str:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=self.columns, lineterminator="\n")
        w.writeheader()
        for r in self.rows:
            w.writerow({c: _cell(r.get(c)) for c in self.columns})
        return buf.getvalue()

    def write(self, folder: str | os.PathLike) -> list[Path]:
        folder = Path(folder)
        paths = [folder / f"{self.name}.md", folder / f"{self.name}.csv"]
        for path, text in zip(paths, (self.to_markdown(), self.to_csv()), strict=True):
            with atomic_write(path, "w", suffix=path.suffix) as fh:
                fh.write(text)
        return paths


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)
