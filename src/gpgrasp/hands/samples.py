"""Sampled hand configurations (paper Sec. 6.3): the rejection sampler and its versioned file.

:func:`sample_hand` draws actuated joint vectors uniformly within the limits and keeps the
self-collision-free ones (and, with a :class:`~gpgrasp.hands.grasp_like.GraspLike`, only the
grasp-like ones): what the learned hand inverse kinematics trains on.
:class:`HandSamples` holds them with their fingertips and provenance and is saved as a
versioned ``.npz`` (kind :data:`SAMPLES_KIND`, schema :data:`SAMPLES_SCHEMA`; plain arrays).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

import numpy as np

from .._io import load_versioned_npz, save_versioned_npz
from .._validation import check_int

__all__ = ["SAMPLES_KIND", "SAMPLES_SCHEMA", "HandSamples", "sample_hand"]

SAMPLES_KIND = "hand_samples"
SAMPLES_SCHEMA = 1


@dataclass(frozen=True, eq=False)  # arrays: compare fields, not objects
class HandSamples:
    """Self-collision-free configurations of a hand with their fingertips (paper Sec. 6.3).

    ``joints`` (n, dof) actuated joints; ``tips`` (n, F, 3) fingertip contact points and
    ``normals`` (n, F, 3) unit pad normals in the palm frame, for ``fingers`` in order.
    ``meta`` holds the provenance: the generator's starting state, the attempts made, the
    fraction rejected, the seconds taken.
    """

    hand: str
    joint_names: tuple[str, ...]
    fingers: tuple[str, ...]
    joints: np.ndarray
    tips: np.ndarray
    normals: np.ndarray
    seed: int | None = None
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.joints.shape[0])

    @property
    def rejected_fraction(self) -> float:
        return float(self.meta.get("rejected_fraction", float("nan")))

    def save(self, path: str | os.PathLike) -> None:
        """Write a versioned ``.npz`` (atomically; plain arrays, no pickles)."""
        meta = dict(self.meta)
        meta.update(
            hand=self.hand,
            joint_names=list(self.joint_names),
            fingers=list(self.fingers),
            seed=self.seed,
        )
        arrays = {"joints": self.joints, "tips": self.tips, "normals": self.normals}
        save_versioned_npz(path, SAMPLES_KIND, SAMPLES_SCHEMA, arrays, meta)

    @classmethod
    def load(cls, path: str | os.PathLike) -> HandSamples:
        """Read a file written by :meth:`save`; a clear ``ValueError`` if it is not one."""
        arrays, meta = load_versioned_npz(path, SAMPLES_KIND, SAMPLES_SCHEMA)
        try:
            joints = np.asarray(arrays["joints"], dtype=np.float64)
            tips = np.asarray(arrays["tips"], dtype=np.float64)
            normals = np.asarray(arrays["normals"], dtype=np.float64)
            hand, names, fingers = meta.pop("hand"), meta.pop("joint_names"), meta.pop("fingers")
            seed = meta.pop("seed", None)
        except KeyError as exc:
            raise ValueError(f"{path} lacks {exc} of a hand samples file") from None
        n, F = joints.shape[0], len(fingers)
        if joints.shape != (n, len(names)) or tips.shape != (n, F, 3) or normals.shape != tips.shape:
            raise ValueError(
                f"{path} holds inconsistent shapes: joints {joints.shape}, tips {tips.shape}, "
                f"normals {normals.shape} for {len(names)} joints and {F} fingers"
            )
        return cls(hand, tuple(names), tuple(fingers), joints, tips, normals, seed, meta)

    def to_dict(self) -> dict:
        """A JSON-ready summary (no arrays)."""
        return {
            "hand": self.hand,
            "samples": len(self),
            "joint_names": list(self.joint_names),
            "fingers": list(self.fingers),
            "seed": self.seed,
            **{k: v for k, v in self.meta.items() if k != "rng_state"},
        }


def _as_generator(rng):
    """``(Generator, seed or None)`` from a Generator or an int seed."""
    seed = None
    if isinstance(rng, int | np.integer) and not isinstance(rng, bool):
        seed = int(rng)
        rng = np.random.default_rng(seed)
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator or an int seed, got {rng!r}")
    return rng, seed


def _grasp_like_fingers(hand, grasp_like):
    """The fingers ``grasp_like`` tests on ``hand`` (checked), or None without a test."""
    if grasp_like is None:
        return None
    from .grasp_like import GraspLike

    if not isinstance(grasp_like, GraspLike):
        raise ValueError(f"grasp_like must be a GraspLike, got {grasp_like!r}")
    fingers = grasp_like.fingers or hand.contact_fingers
    for f in fingers:
        hand.check_finger(f)
    return fingers


class _Draws:
    """The rejection loop's state: kept batches, counts, the running acceptance rate."""

    def __init__(self, hand, n: int, grasp_like, test_fingers):
        self.hand, self.n, self.grasp_like, self.test_fingers = hand, n, grasp_like, test_fingers
        self.checker = hand.collision_checker(0.0)
        self.kept, self.count, self.drawn, self.accept = [], 0, 0, 0.7
        self.passed_test, self.tested = 0, 0

    def accepted(self, q, tick, bar) -> np.ndarray:
        """Indices of the rows of ``q`` that pass every test."""
        hand, gl = self.hand, self.grasp_like
        if gl is None:
            return np.flatnonzero(~self.checker.check(hand.qpos(q), callback=tick))
        tips_t, nrm_t = hand.fk(q, self.test_fingers)
        cand = np.flatnonzero(gl.accept(tips_t, nrm_t))
        self.tested += len(q)
        self.passed_test += len(cand)
        free = np.ones(len(cand), dtype=bool)
        if len(cand):
            free = ~self.checker.check(hand.qpos(q[cand]))
        ok = cand[free]
        if gl.hold_fraction is not None and len(ok):
            ok = ok[gl.holds(hand, q[ok], self.test_fingers)]
        bar.update(min(len(ok), self.n - bar.n))
        return ok

    def add(self, q, ok) -> None:
        need = self.n - self.count
        if len(ok) >= need:
            self.drawn += int(ok[need - 1]) + 1
            ok = ok[:need]
        else:
            self.drawn += len(q)
        self.kept.append(q[ok])
        self.count += len(ok)
        self.accept = max(self.count / self.drawn, 1e-3)
        if self.count == 0 and self.drawn >= 100_000 and self.grasp_like is None:
            raise ValueError(
                f"all of the first {self.drawn} samples of {self.hand.name} self-collide: check the "
                "collision geometry and the excluded pairs of the model"
            )
        if self.count == 0 and self.drawn >= 1_000_000:
            raise ValueError(
                f"none of the first {self.drawn} samples of {self.hand.name} is both grasp-like "
                f"({self.grasp_like.to_dict()}; {self.passed_test} passed that test) and free of "
                "self-collision: loosen the test"
            )


def sample_hand(hand, n: int, rng, progress: bool = True, grasp_like=None) -> HandSamples:
    """``n`` configurations of ``hand`` uniform in the actuated joint space, self-colliding ones
    rejected (:meth:`gpgrasp.hands.Hand.sample`, which documents the arguments)."""
    n = check_int("n", n, minimum=1)
    test_fingers = _grasp_like_fingers(hand, grasp_like)
    rng, seed = _as_generator(rng)
    state = rng.bit_generator.state
    from tqdm import tqdm

    lo, hi = hand.joint_limits[:, 0], hand.joint_limits[:, 1]
    draws = _Draws(hand, n, grasp_like, test_fingers)
    t0 = time.perf_counter()
    desc = f"sampling {hand.name}" + (" (grasp-like)" if grasp_like is not None else "")
    with tqdm(total=n, desc=desc, unit="cfg", disable=not progress) as bar:

        def tick(_start, flags):
            bar.update(min(int(np.count_nonzero(~flags)), n - bar.n))

        while draws.count < n:
            m = int(min(max((n - draws.count) / draws.accept * 1.05, 1024), 262_144))
            q = lo + (hi - lo) * rng.random((m, hand.dof))
            draws.add(q, draws.accepted(q, tick, bar))
    joints = np.vstack(draws.kept)
    tips, normals = hand.fk(joints)
    meta = {
        "drawn": draws.drawn,
        "rejected_fraction": 1.0 - n / draws.drawn,
        "seconds": time.perf_counter() - t0,
        "rng_state": state,
        "joint_limits": hand.joint_limits.tolist(),
        "spec": str(hand.spec.path) if hand.spec.path else None,
    }
    if grasp_like is not None:
        meta["grasp_like"] = {**grasp_like.to_dict(), "fingers": list(test_fingers)}
        meta["grasp_like_fraction"] = draws.passed_test / max(draws.tested, 1)
    return HandSamples(hand.name, hand.joint_names, hand.fingers, joints, tips, normals, seed, meta)
