"""GAINS.json, the tuned controller parameters (``gpgrasp tune-controllers``)::

    {"schema": 1, "kind": "gpgrasp-controller-gains",
     "controllers": {"uncertainty": {"alpha_p": ..., ...}, "position": {"k_iso": ..., ...}},
     "procedure": {...}, "tuning_set": {...}, "candidates": {...}, "winners": {...}, ...}

``controllers`` holds, per controller, the values that replace
:class:`~gpgrasp.execution.controller.ControllerParams`' defaults in its trials; the rest records
how they were found (the search, its ranges and budget, the tuning set and its seeds, every
candidate's score) and is carried into the reproduction's output as it is.
"""

from __future__ import annotations

import math
import os

from .._io import read_tagged_json, write_json

__all__ = ["GAINS_KIND", "GAINS_SCHEMA", "controller_overrides", "load_gains", "save_gains"]

GAINS_KIND = "gpgrasp-controller-gains"
GAINS_SCHEMA = 1


def save_gains(path: str | os.PathLike, doc: dict) -> None:
    """Write a gains document (its ``controllers`` checked first), atomically."""
    doc = {"schema": GAINS_SCHEMA, "kind": GAINS_KIND, **doc}
    controller_overrides(doc, source=str(path))
    write_json(path, doc)


def load_gains(path: str | os.PathLike) -> dict:
    """A GAINS.json document, its kind, schema and every controller's values checked; a
    ``ValueError`` names the file."""
    doc = read_tagged_json(path, GAINS_KIND, GAINS_SCHEMA, name="gains")
    controller_overrides(doc, source=str(path))
    return doc


def controller_overrides(doc: dict, *, source: str = "gains") -> dict[str, dict]:
    """``{controller: {parameter: value}}`` of a gains document, each a valid
    :class:`~gpgrasp.execution.controller.ControllerParams` over the defaults."""
    from ..execution.controller import CONTROLLERS, ControllerParams

    ctls = doc.get("controllers")
    if not isinstance(ctls, dict) or not ctls:
        raise ValueError(f"{source}: 'controllers' must map controller names to their parameters")
    out = {}
    for name, values in ctls.items():
        if name not in CONTROLLERS:
            raise ValueError(f"{source}: unknown controller {name!r} (known: {', '.join(CONTROLLERS)})")
        if not isinstance(values, dict):
            raise ValueError(f"{source}: the parameters of {name!r} must be an object")
        for key, v in values.items():
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ValueError(f"{source}: {name}.{key} must be a finite number, got {v!r}")
        try:
            ControllerParams.from_dict(values)
        except ValueError as exc:
            raise ValueError(f"{source}: {name}: {exc}") from None
        out[name] = dict(values)
    return out
