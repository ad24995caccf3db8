"""GRASPS.json, the contact planner's file (``gpgrasp plan``, the pipeline's ``grasps.json``)::

    {"schema": 1, "kind": "gpgrasp-grasps", "settings": {...}, "summary": {...}, "meta": {...},
     "grasps": [<GraspCandidate.to_dict()>, ...], "starts": [<StartRecord>, ...]}

A grasp record is :meth:`GraspCandidate.to_dict` (contacts and normals in metres, the normalized
contacts, variances, friction weights phi, quality, the solver's figures); fields added since the
first version (the normal's uncertainty) are optional on reading.
"""

from __future__ import annotations

import os
from dataclasses import asdict

from .._io import read_json, write_json
from ..planning.planner import GraspCandidate, PlanResult

__all__ = ["GRASPS_KIND", "GRASPS_SCHEMA", "grasps_document", "load_grasps", "save_grasps"]

GRASPS_KIND = "gpgrasp-grasps"
GRASPS_SCHEMA = 1


def grasps_document(result: PlanResult) -> dict:
    """The GRASPS.json content of a planning run."""
    return {
        "schema": GRASPS_SCHEMA,
        "kind": GRASPS_KIND,
        "settings": result.settings,
        "summary": result.summary(),
        "meta": result.meta,
        "grasps": [g.to_dict() for g in result.grasps],
        "starts": [asdict(r) for r in result.starts],
    }


def save_grasps(path: str | os.PathLike, result: PlanResult) -> None:
    """Write ``result`` as GRASPS.json (atomically: a temporary file renamed into place)."""
    write_json(path, grasps_document(result))


def load_grasps(path: str | os.PathLike) -> list[GraspCandidate]:
    """The grasps of a GRASPS.json.

    The kind, the schema (where the file states one: a hand-written file may leave it out) and
    every record are checked; a ``ValueError`` names the file and, for a bad record, its index.
    """
    doc = read_json(path, what="grasps file")
    if not isinstance(doc, dict) or doc.get("kind") != GRASPS_KIND or not isinstance(doc.get("grasps"), list):
        raise ValueError(f"{path} is not a gpgrasp grasps file (kind {GRASPS_KIND!r} with a grasps list)")
    if doc.get("schema", GRASPS_SCHEMA) != GRASPS_SCHEMA:
        raise ValueError(
            f"{path} has grasps schema {doc['schema']!r}; this gpgrasp reads schema {GRASPS_SCHEMA}"
        )
    grasps = []
    for i, g in enumerate(doc["grasps"]):
        try:
            grasps.append(GraspCandidate.from_dict(g))
        except ValueError as exc:
            raise ValueError(f"{path}: grasp {i}: {exc}") from None
    ks = sorted({g.k for g in grasps})
    if len(ks) > 1:
        raise ValueError(f"{path} mixes grasps of {ks} contacts")
    return grasps
