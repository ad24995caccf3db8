"""Shared fixtures: seeded generators and the optional shared object meshes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gpgrasp.hands import Hand

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
SHARED_OBJECTS = SHARED / "objects"
SHARED_HANDS = SHARED / "reference-hands"


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture
def shared_object():
    """A function giving the path of a mesh under ../shared/objects, skipping where it is absent."""

    def get(relpath: str) -> Path:
        p = SHARED_OBJECTS / relpath
        if not p.is_file():
            pytest.skip(f"{p} not present (../shared/objects is optional)")
        return p

    return get


@pytest.fixture(scope="session")
def barrett() -> Hand:
    return Hand.load("barrett")


@pytest.fixture(scope="session")
def allegro() -> Hand:
    return Hand.load("allegro")


@pytest.fixture(scope="session")
def leap() -> Hand:
    return Hand.load("leap")
