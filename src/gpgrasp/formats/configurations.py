"""CONFIGS.json, the hand stage's file (``gpgrasp ik``, the pipeline's ``configs.json``)::

    {"schema": 1, "kind": "gpgrasp-configurations", "hand": NAME, "model": MODEL_PATH,
     "grasps_file": GRASPS_PATH, "ik_model": {...},
     "grasps": [{"index": i, "grasp": <GraspCandidate dict>, "feasible": bool, "seconds": s,
                 "configurations": [<HandConfiguration dicts>, best first],
                 "assignments": k!, "feasible_assignments": n, "colliding": n,
                 "self_colliding": n, "refined": n, "inaccurate": n, "misaligned": n,
                 "duplicates": n}, ...]}

(the last four counts, and a configuration's ``pad_angle_deg`` and ``depth_m``, are new in
this version; readers default them when absent).
"""

from __future__ import annotations

import os

from .._io import read_tagged_json, write_json
from ..ik.configure import GraspConfigurations
from ..ik.learning import IKModel

__all__ = [
    "CONFIGS_KIND",
    "CONFIGS_SCHEMA",
    "configurations_document",
    "load_configurations",
    "save_configurations",
]

CONFIGS_KIND = "gpgrasp-configurations"
CONFIGS_SCHEMA = 1


def configurations_document(
    results, hand, *, model_path=None, grasps_file=None, ik_model: IKModel | None = None
) -> dict:
    """The CONFIGS.json content (see the module docstring) for ``results`` of ``hand``."""
    name = hand if isinstance(hand, str) else hand.name
    return {
        "schema": CONFIGS_SCHEMA,
        "kind": CONFIGS_KIND,
        "hand": name,
        "model": None if model_path is None else str(model_path),
        "grasps_file": None if grasps_file is None else str(grasps_file),
        "ik_model": None if ik_model is None else ik_model.summary(),
        "grasps": [r.to_dict() for r in results],
    }


def save_configurations(
    path: str | os.PathLike,
    results,
    hand,
    *,
    model_path=None,
    grasps_file=None,
    ik_model: IKModel | None = None,
    extra: dict | None = None,
) -> None:
    """Write CONFIGS.json for ``results`` of ``hand`` (atomically); ``extra`` adds header fields."""
    doc = configurations_document(
        results, hand, model_path=model_path, grasps_file=grasps_file, ik_model=ik_model
    )
    write_json(path, {**doc, **(extra or {})})


def load_configurations(path: str | os.PathLike) -> tuple[dict, list[GraspConfigurations]]:
    """Read a CONFIGS.json: ``(header, results)``; the header is the document without ``grasps``."""
    doc = read_tagged_json(path, CONFIGS_KIND, CONFIGS_SCHEMA, name="configurations")
    if not isinstance(doc.get("grasps"), list) or not isinstance(doc.get("hand"), str):
        raise ValueError(f"{path} is not a valid configurations file: it needs a hand name and a grasps list")
    results = []
    for i, g in enumerate(doc["grasps"]):
        try:
            r = GraspConfigurations.from_dict(g)
            for cfg in r.configurations:
                if cfg.hand != doc["hand"]:
                    raise ValueError(f"the configuration is for hand {cfg.hand!r}, not {doc['hand']!r}")
                if len(cfg.fingers) != r.grasp.k or len(set(cfg.fingers)) != len(cfg.fingers):
                    raise ValueError(
                        f"fingers {list(cfg.fingers)} do not place {r.grasp.k} distinct contacts"
                    )
        except ValueError as exc:
            raise ValueError(f"{path}: grasp entry {i}: {exc}") from None
        results.append(r)
    header = {k: v for k, v in doc.items() if k != "grasps"}
    return header, results
