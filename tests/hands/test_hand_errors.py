"""Bad input gives one clear ValueError naming the problem: specs, models, joint vectors."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

from gpgrasp.hands import BUILTIN_HANDS, Hand, load_spec
from gpgrasp.hands.hand import MODELS_DIR

BARRETT_SPEC = (MODELS_DIR / "barrett.toml").read_text()


def spec_with(tmp_path, old: str, new: str, text: str = BARRETT_SPEC):
    assert old in text
    path = tmp_path / "hand.toml"
    path.write_text(text.replace(old, new).replace('"barrett.xml"', f'"{MODELS_DIR}/barrett.xml"'))
    return path


def test_builtins_load():
    assert BUILTIN_HANDS == ("barrett", "allegro", "leap")
    assert Hand.load("barrett").dof == 4 and Hand.load("allegro").dof == 16
    assert Hand.load("leap").dof == 16


def test_unknown_hand_and_missing_files(tmp_path):
    with pytest.raises(ValueError, match="neither a built-in hand"):
        Hand.load("shadow")
    with pytest.raises(ValueError, match="is a model, not a spec"):
        Hand.load(MODELS_DIR / "barrett.xml")
    with pytest.raises(ValueError, match=r"hand spec .* does not exist"):
        Hand.from_files(MODELS_DIR / "barrett.xml", tmp_path / "none.toml")
    with pytest.raises(ValueError, match=r"model file .*nothere\.xml does not exist"):
        Hand.from_files(tmp_path / "nothere.xml", MODELS_DIR / "barrett.toml")
    path = spec_with(tmp_path, 'model = "barrett.xml"\n', "")
    with pytest.raises(ValueError, match="names no model"):
        Hand.load(path)


def test_spec_naming_what_the_model_lacks(tmp_path):
    cases = [
        ("f3_prox", "f3_flex", "actuated joint 'f3_flex' is not a joint"),  # every mention
        ('joint = "f1_dist"', 'joint = "f1_tip"', "coupled joint 'f1_tip' is not a joint"),
        ('body = "f2_distal"', 'body = "f2_tip_link"', "'f2_tip_link' is not a body"),
        ('palm = "palm"', 'palm = "hand_base"', "palm 'hand_base' is neither a body nor a site"),
        ('touch_sensor = "f3_touch"', 'touch_sensor = "f3_tactile"', "'f3_tactile' is not in"),
    ]
    for old, new, msg in cases:
        with pytest.raises(ValueError, match=msg):
            Hand.load(spec_with(tmp_path, old, new))


def test_spec_contradicting_the_model(tmp_path):
    with pytest.raises(ValueError, match=r"coupling of 'f2_dist'.*ratio 0\.5"):
        Hand.load(
            spec_with(
                tmp_path,
                'follows = "f2_prox"\nratio = 0.33333333',
                'follows = "f2_prox"\nratio = 0.5',
            )
        )
    with pytest.raises(ValueError, match="reach outside the model's range"):
        Hand.load(spec_with(tmp_path, "f3_prox = [0.0, 2.44]", "f3_prox = [0.0, 2.6]"))
    # dropping a coupling leaves a hand joint unaccounted for
    text = BARRETT_SPEC.replace(
        '[[couplings]]\njoint = "f3_dist"\nfollows = "f3_prox"\nratio = 0.33333333\n', ""
    )
    with pytest.raises(ValueError, match="'f3_dist' of the hand is neither actuated nor coupled"):
        Hand.load(spec_with(tmp_path, "", "", text))


EXTENT = "pad_extent_m = [-0.037, 0.001, -0.0085, 0.0085]"


def test_malformed_specs(tmp_path):
    cases = [
        ("[joints]", "[joints", "not valid TOML"),
        ('name = "barrett"', 'name = "barrett"\ncolour = "red"', "unknown keys \\['colour'\\]"),
        ("spread = [0.0, 3.14159265]", "spread = [3.0, 1.0]", "lower limit 3.0 must be below"),
        ("spread = [0.0, 3.14159265]", "spread = [0.0]", "limits must be \\[lower, upper\\]"),
        ("tip_m = [0.048, 0.0, 0.0095]", "tip_m = [0.048, 0.0]", "'tip_m' must be three numbers"),
        ("pad_normal = [0.0, 0.0, 1.0]", "pad_normal = [0.0, 0.0, 0.0]", "non-zero length"),
        ('contact_fingers = ["f1", "f2", "f3"]', 'contact_fingers = ["f1", "f4"]', "'f4' is not"),
        ('follows = "f1_prox"', 'follows = "f1_dist"', "not an actuated joint"),
        ('pad_shape = "flat"', 'pad_shape = "cube"', "'pad_shape' must be one of"),
        ("pad_axis = [1.0, 0.0, 0.0]", "pad_axis = [0.0, 0.0, 2.0]", "not be parallel to 'pad_normal'"),
        ("pad_axis = [1.0, 0.0, 0.0]", "pad_axis = [1.0, 0.0]", "'pad_axis' must be three numbers"),
        (
            "pad_extent_m = [-0.037, 0.001, -0.0085, 0.0085]",
            "pad_extent_m = [0.01, 0.02, -0.01, 0.01]",
            "lo <= 0",
        ),
        ("pad_extent_m = [-0.037, 0.001, -0.0085, 0.0085]", "pad_extent_m = [-0.01, 0.01]", "lo <= 0"),
        ('pad_shape = "flat"', 'pad_shape = "sphere"', "belong to a flat pad"),
    ]
    for old, new, msg in cases:
        with pytest.raises(ValueError, match=msg):
            load_spec(spec_with(tmp_path, old, new))


def test_unreadable_model(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body name='palm'><geom size='1'/></worldbody></mujoco>")
    with pytest.raises(ValueError, match="cannot be read"):
        Hand.from_files(bad, MODELS_DIR / "barrett.toml")


def test_joint_vectors(barrett, allegro):
    for bad in (np.zeros(3), np.zeros((2, 5)), np.zeros((2, 2, 4))):
        with pytest.raises(ValueError, match=r"\(4,\) or \(n, 4\) for the 4 actuated joints"):
            barrett.fk(bad)
    with pytest.raises(ValueError, match=r"\(16,\) or \(n, 16\)"):
        allegro.jacobian(np.zeros(4), "thumb")
    with pytest.raises(ValueError, match="must be finite"):
        barrett.fk([0.0, np.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match="empty"):
        barrett.fk(np.zeros((0, 4)))
    with pytest.raises(ValueError, match="numeric array"):
        barrett.fk(["a", "b", "c", "d"])
    with pytest.raises(ValueError, match="no finger 'f4'"):
        barrett.jacobian(np.zeros(4), "f4")
    with pytest.raises(ValueError, match="no finger 'pinky'"):
        allegro.fk(allegro.zero_pose, fingers=["thumb", "pinky"])


def test_limits_enforced_where_a_pose_is_realised(barrett, allegro):
    out = np.array([0.0, 2.5, 0.0, 0.0])  # f1 flexion past 2.44 rad
    msg = r"q\[0, 1\] = 2.5 is outside the limits \[0, 2.44\] of joint 'f1_prox'"
    for call in (barrett.check_joints, barrett.self_collision, barrett.actuator_targets):
        with pytest.raises(ValueError, match=msg):
            call(out)
    barrett.fk(out)  # kinematics may be probed outside the limits
    barrett.jacobian(out, "f1")
    np.testing.assert_array_equal(barrett.clip(out), [[0.0, 2.44, 0.0, 0.0]])
    with pytest.raises(ValueError, match="thumb_j0"):
        allegro.check_joints(np.zeros(16))  # the thumb's joint 0 starts at 0.263 rad
    allegro.check_joints(allegro.zero_pose)


def test_spec_exclude_pairs_and_actuator_gains(tmp_path):
    text = textwrap.dedent(
        """
        palm = "palm"
        exclude = [["palm", "nope"]]
        [joints]
        j = "model"
        [fingers.f]
        body = "link"
        tip_m = [0.0, 0.0, 0.0]
        pad_normal = [1.0, 0.0, 0.0]
        """
    )
    model = tmp_path / "m.xml"
    model.write_text(
        "<mujoco><worldbody><body name='palm'><geom size='0.01'/>"
        "<body name='link'><joint name='j' range='0 1'/><geom size='0.01'/></body>"
        "</body></worldbody></mujoco>"
    )
    (tmp_path / "s.toml").write_text(text)
    with pytest.raises(ValueError, match="excluded body 'nope' is not a body"):
        Hand.from_files(model, tmp_path / "s.toml")
    (tmp_path / "s.toml").write_text(text.replace('"nope"', '"link"') + "[actuators]\nkp = -1\n")
    with pytest.raises(ValueError, match=r"actuators\.kp must be a positive number"):
        Hand.from_files(model, tmp_path / "s.toml")
    (tmp_path / "s.toml").write_text(text.replace('"nope"', '"link"'))
    h = Hand.from_files(model, tmp_path / "s.toml")
    assert h.dof == 1 and h.model.nu == 1 and h.model.actuator(0).name == "j_gpgrasp"
    with pytest.raises(ValueError, match="no limits in the model"):
        model.write_text(model.read_text().replace(" range='0 1'", ""))
        Hand.from_files(model, tmp_path / "s.toml")


def test_servo_range_must_cover_the_limits(tmp_path):
    xml = (MODELS_DIR / "barrett.xml").read_text()
    assert '<position ctrlrange="0 2.44"/>' in xml
    (tmp_path / "b.xml").write_text(
        xml.replace('<position ctrlrange="0 2.44"/>', '<position ctrlrange="0 2.0"/>')
    )
    with pytest.raises(ValueError, match=r"ctrlrange \[0, 2\], which does not cover .* \[0, 2.44\]"):
        Hand.from_files(tmp_path / "b.xml", MODELS_DIR / "barrett.toml")
