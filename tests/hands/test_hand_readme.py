"""The README's worked "Add your own hand" example loads and behaves as described."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from gpgrasp.hands import Hand

README = Path(__file__).resolve().parents[2] / "README.md"


def _section_blocks(lang: str) -> list[str]:
    text = README.read_text()
    start = text.index("## Add your own hand")
    end = text.find("\n## ", start + 1)
    section = text[start : end if end > 0 else None]
    return re.findall(rf"```{lang}\n(.*?)```", section, flags=re.S)


def test_readme_tripod_example(tmp_path):
    (xml,) = _section_blocks("xml")
    (toml,) = _section_blocks("toml")
    (tmp_path / "tripod.xml").write_text(xml)
    (tmp_path / "tripod.toml").write_text(toml)
    hand = Hand.load(tmp_path / "tripod.toml")
    assert hand.dof == 3 and hand.fingers == ("a", "b", "c")
    np.testing.assert_allclose(hand.joint_limits, [[0, 1.5], [0, 1.5], [0, np.pi / 2]])
    tips, normals = hand.fk(hand.zero_pose)
    # finger a points along +y: knuckle 35 mm out, links 50 + 30 mm, pad 9 mm up
    np.testing.assert_allclose(tips[0, 0], [0, 0.115, 0.009], atol=1e-12)
    np.testing.assert_allclose(normals[0, :, 2], 1.0, atol=1e-12)
    assert not hand.self_collision(hand.zero_pose)[0]
    assert hand.info()["added_to_model"]["couplings"] == []  # the model has its equalities
    s = hand.sample(200, 0, progress=False)
    assert not hand.self_collision(s.joints).any()
    np.testing.assert_allclose(hand.actuator_targets(s.joints), s.joints)


def test_readme_names_the_allegro_default():
    text = README.read_text()
    assert "## Hands" in text
    assert re.search(r"three-contact default.*thumb, index and middle", text, flags=re.S)
    assert Hand.load("allegro").contact_fingers == ("thumb", "index", "middle")


@pytest.mark.parametrize("hand_name", ["barrett", "allegro", "leap"])
def test_readme_joint_table_matches(hand_name):
    hand = Hand.load(hand_name)
    row = next(line for line in README.read_text().splitlines() if line.startswith(f"| `{hand_name}`"))
    assert f"| {hand.dof} |" in row
