"""Fixtures for the hand tests: the built-in hands, loaded once, and random poses."""

from __future__ import annotations

import numpy as np
import pytest

from gpgrasp.hands import Hand


@pytest.fixture(scope="session", params=["barrett", "allegro", "leap"])
def hand(request, barrett, allegro, leap) -> Hand:
    return {"barrett": barrett, "allegro": allegro, "leap": leap}[request.param]


@pytest.fixture
def poses():
    """``poses(hand, n, seed)``: ``n`` joint vectors uniform within the hand's limits."""

    def draw(hand: Hand, n: int, seed: int = 0) -> np.ndarray:
        lo, hi = hand.joint_limits[:, 0], hand.joint_limits[:, 1]
        return lo + (hi - lo) * np.random.default_rng(seed).random((n, hand.dof))

    return draw
