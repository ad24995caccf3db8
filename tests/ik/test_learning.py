"""The shipped models, their provenance, a quick retrain with their recipe, and model files."""

from __future__ import annotations

import shlex

import numpy as np
import pytest

from gpgrasp import __version__
from gpgrasp._io import load_versioned_npz, save_versioned_npz
from gpgrasp.cli import build_parser
from gpgrasp.ik.learning import (
    IK_KIND,
    IK_SCHEMA,
    MODELS_DIR,
    IKModel,
    TrainRecipe,
    joint_mae,
    train_ik,
    training_data,
)

HELD_OUT = 3000  # fresh configurations (another seed than any training run) to compare models on


@pytest.fixture(scope="module")
def fresh():
    """G of fresh samples per hand, drawn with a seed no model was trained with, from the shipped
    model's own distribution (its grasp-like test)."""
    from gpgrasp.hands import Hand

    out = {}
    for name in ("barrett", "allegro", "leap"):
        hand = Hand.load(name)
        test = IKModel.for_hand(hand).grasp_like
        s = hand.sample(HELD_OUT, np.random.default_rng(2024), progress=False, grasp_like=test)
        out[name] = training_data(hand, s)
    return out


def test_shipped_models_load_with_their_provenance(hand_ik):
    hand, model = hand_ik
    meta = model.meta
    assert model.hand == hand.name and model.fingers == hand.contact_fingers
    assert model.n_components == meta["components"]
    assert meta["gpgrasp_version"] == __version__
    assert meta["samples"] == meta["n_train"] + meta["n_test"]
    assert meta["command"].startswith(f"gpgrasp train-ik --hand {hand.name} ")
    assert len(meta["bic"]) >= 5 and min(meta["bic"], key=meta["bic"].get) == str(model.n_components)
    assert set(meta["mae_rad"]) == set(model.joint_names)
    assert meta["seconds"]["total"] < 15 * 60  # the training budget on 2 cores
    # the command line is this command's: parsing it gives back the recorded recipe
    args = build_parser().parse_args(shlex.split(meta["command"])[1:])
    recipe = meta["recipe"]
    assert args.command == "train-ik" and args.hand == hand.name
    assert (args.samples, args.seed, args.bic_samples) == (
        recipe["samples"],
        recipe["seed"],
        recipe["bic_samples"],
    )
    assert args.fit_samples == recipe["fit_samples"] and args.train_fraction == recipe["train_fraction"]
    assert args.out.endswith(f"ik/models/{hand.name}.npz")
    # the shipped models learned from grasp-like configurations (Sec. 6.3's guided sampling)
    assert meta["sampling"]["kind"] == "grasp-like" and args.grasp_like
    assert model.grasp_like.to_dict() == {**meta["sampling"]["test"]}
    assert recipe["grasp_like"]["max_pad_angle_deg"] == args.pad_angle


@pytest.mark.slow
def test_recorded_errors_hold_on_fresh_data(hand_ik, fresh):
    hand, model = hand_ik
    mae, _ = joint_mae(model, fresh[hand.name])
    recorded = np.array([model.meta["mae_rad"][n] for n in model.joint_names])
    np.testing.assert_allclose(mae, recorded, rtol=0.15, atol=0.01)


@pytest.mark.slow
def test_the_recipe_reproduces_the_quality_on_a_small_sample(hand_ik, fresh):
    """A quick retrain with the recorded recipe (seed, split, regularization, the chosen m; 25,000
    samples instead of 10^6 and no BIC sweep) comes within 20 % of the shipped model's held-out MAE."""
    hand, model = hand_ik
    r = model.meta["recipe"]
    recipe = TrainRecipe(
        samples=25_000,
        train_fraction=r["train_fraction"],
        components=model.n_components,
        reg_covar=r["reg_covar"],
        seed=r["seed"],
        fingers=r["fingers"],
        grasp_like=model.grasp_like,
    )
    small = train_ik(hand, recipe, progress=False)
    G = fresh[hand.name]
    shipped, _ = joint_mae(model, G)
    quick, _ = joint_mae(small, G)
    assert quick.mean() < 1.2 * shipped.mean(), (quick, shipped)
    # and better than answering the middle of every joint's range: much better for the Barrett,
    # whose joints (L, N) determine; the Allegro's 12 joints are not determined by the 6 numbers
    # of (L, N) and its error is near what any regressor of (L, N) can do (benchmarks/bench_ik.py)
    middle = np.abs(G[:, : len(model.joint_index)] - model.joint_limits.mean(1)).mean()
    assert shipped.mean() < {"barrett": 0.4, "allegro": 0.85, "leap": 0.9}[hand.name] * middle


def test_save_load_round_trip(tmp_path, barrett_ik):
    path = tmp_path / "m.npz"
    barrett_ik.save(path)
    m2 = IKModel.load(path)
    for f in ("weights", "means", "covariances", "joint_index", "joint_limits"):
        np.testing.assert_array_equal(getattr(m2, f), getattr(barrett_ik, f))
    assert (m2.hand, m2.fingers, m2.joint_names) == (
        barrett_ik.hand,
        barrett_ik.fingers,
        barrett_ik.joint_names,
    )
    assert m2.meta["command"] == barrett_ik.meta["command"]
    q = np.random.default_rng(0).normal(size=(5, 6))
    for a, b in zip(m2.query(q), barrett_ik.query(q), strict=True):
        np.testing.assert_array_equal(a, b)


def test_bad_model_files(tmp_path, barrett, allegro_ik, barrett_ik):
    with pytest.raises(ValueError, match="is for hand 'allegro', not 'barrett'"):
        allegro_ik.check_hand(barrett)
    arrays, meta = load_versioned_npz(MODELS_DIR / "barrett.npz", IK_KIND, IK_SCHEMA)
    other = tmp_path / "other.npz"
    save_versioned_npz(other, IK_KIND, IK_SCHEMA + 1, arrays, meta)
    with pytest.raises(ValueError, match=f"schema {IK_SCHEMA + 1}"):
        IKModel.load(other)
    samples = tmp_path / "samples.npz"
    barrett.sample(10, 0, progress=False).save(samples)
    with pytest.raises(ValueError, match="holds a gpgrasp 'hand_samples', not a 'ik_model'"):
        IKModel.load(samples)
    broken = tmp_path / "broken.npz"
    save_versioned_npz(broken, IK_KIND, IK_SCHEMA, {k: v for k, v in arrays.items() if k != "means"}, meta)
    with pytest.raises(ValueError, match="not a complete IK model"):
        IKModel.load(broken)
    text = tmp_path / "x.npz"
    text.write_text("not a zip")
    with pytest.raises(ValueError, match="not a readable gpgrasp ik_model file"):
        IKModel.load(text)
    with pytest.raises(ValueError, match="does not exist"):
        IKModel.load(tmp_path / "missing.npz")


def test_no_builtin_model_for_other_fingers(allegro):
    with pytest.raises(ValueError, match="no built-in IK model for hand 'allegro' with fingers"):
        IKModel.for_hand(allegro, ["thumb", "index", "ring"])
    with pytest.raises(ValueError, match="at least 3 fingers"):
        IKModel.for_hand(allegro, ["thumb", "index"])


def test_train_arguments(barrett):
    with pytest.raises(ValueError, match="train_fraction must be < 1"):
        train_ik(barrett, TrainRecipe(samples=100, train_fraction=1.5, components=2), progress=False)
    with pytest.raises(ValueError, match="components must be an integer"):
        train_ik(barrett, TrainRecipe(samples=100, components="many"), progress=False)
    with pytest.raises(ValueError, match="no finger 'thumb'"):
        train_ik(
            barrett, TrainRecipe(samples=100, components=2, fingers=("thumb", "f1", "f2")), progress=False
        )
