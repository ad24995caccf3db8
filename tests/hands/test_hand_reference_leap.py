"""Cross-check of the built-in LEAP hand against its published kinematics.

Source of the numbers below: the LEAP hand's URDF, github.com/leap-hand/LEAP_Hand_Sim,
``assets/leap_hand/robot.urdf`` (commit e8fc513): each revolute joint's ``<origin xyz rpy>`` in
its parent link, every axis ``0 0 -1``, and the joint limits; the fingertip ends are the
``*_tip_head`` frames that the LEAP URDF with tip heads adds to the fingertip links (``0 -0.048
0.015``, thumb ``0 -0.06 -0.015``; as in whats-lab/dexterous-hand-urdf,
``leap_hand/leap_hand_right.urdf``). No reference model of the LEAP hand is in
../shared/reference-hands, so the published chain is composed here by hand (URDF convention:
``T = T_origin(xyz, rpy) . Rot(axis, q)``, ``rpy`` about fixed x, y, z) and the built-in model must
put the fingertip ends within 5 mm of it, at the zero pose and at random poses. Where a LEAP
URDF or MJCF is found at ../shared/reference-hands/leap, it is compared as well.

The palm frame is the published palm link ``palm_lower`` turned half a turn about its x axis,
its origin at (-0.05, -0.03689, -0.0345) m in that link (leap.xml). Documented deviation: the
built-in fingers end on the plane of their abduction axes, which the published tip heads miss
by 0.9 mm (fingers) and 0.3 mm (thumb).
"""

from __future__ import annotations

import os
from pathlib import Path

import mujoco
import numpy as np
import pytest

REFERENCE_HANDS = Path(
    os.environ.get(
        "GPGRASP_REFERENCE_HANDS",
        Path(__file__).resolve().parents[3] / "shared" / "reference-hands",
    )
)
TOL_M = 0.005
H = np.pi / 2

# published joint number -> (xyz, rpy) of its origin in the parent link; parent of each
# finger's first joint is palm_lower, then the chain runs in the listed order
PUBLISHED = {
    "index": [
        (1, (-0.0070952, 0.0230578, -0.0187224), (H, H, 0.0)),
        (0, (-0.0122, 0.0381, 0.0145), (-H, 0.0, H)),
        (2, (0.015, 0.0143, -0.013), (H, -H, 0.0)),
        (3, (0.0, -0.0361, 0.0002), (0.0, 0.0, 0.0)),
    ],
    "middle": [
        (5, (-0.0070952, -0.0223922, -0.0187224), (H, H, 0.0)),
        (4, (-0.0122, 0.0381, 0.0145), (-H, 0.0, H)),
        (6, (0.015, 0.0143, -0.013), (H, -H, 0.0)),
        (7, (0.0, -0.0361, 0.0002), (0.0, 0.0, 0.0)),
    ],
    "ring": [
        (9, (-0.0070952, -0.0678422, -0.0187224), (H, H, 0.0)),
        (8, (-0.0122, 0.0381, 0.0145), (-H, 0.0, H)),
        (10, (0.015, 0.0143, -0.013), (H, -H, 0.0)),
        (11, (0.0, -0.0361, 0.0002), (0.0, 0.0, 0.0)),
    ],
    "thumb": [
        (12, (-0.0693952, -0.0012422, -0.0216224), (0.0, H, 0.0)),
        (13, (0.0, 0.0143, -0.013), (H, -H, 0.0)),
        (14, (0.0, 0.0145, -0.017), (-H, 0.0, 0.0)),
        (15, (0.0, 0.0466, 0.0002), (0.0, 0.0, np.pi)),
    ],
}
TIP_HEAD = {"index": (0, -0.048, 0.015), "middle": (0, -0.048, 0.015), "ring": (0, -0.048, 0.015)}
TIP_HEAD["thumb"] = (0.0, -0.06, -0.015)
LIMITS = {0: (-1.047, 1.047), 1: (-0.314, 2.23), 2: (-0.506, 1.885), 3: (-0.366, 2.042)}
LIMITS |= {12: (-0.349, 2.094), 13: (-0.47, 2.443), 14: (-1.2, 1.9), 15: (-1.34, 1.88)}
# published joint number -> gpgrasp joint; all axes agree in sense, so the angles are the same
NAMES = {12: "thumb_swing", 13: "thumb_roll", 14: "thumb_mcp", 15: "thumb_ip"}
for _base, _f in ((0, "index"), (4, "middle"), (8, "ring")):
    NAMES |= {_base: f"{_f}_side", _base + 1: f"{_f}_mcp", _base + 2: f"{_f}_pip", _base + 3: f"{_f}_dip"}
# fingertip end in gpgrasp's distal bodies (leap.xml: sites *_end)
END_LOCAL = {"thumb": (0.0, 0.0, 0.06), "index": (0.0, 0.0, 0.048)}
END_LOCAL |= {"middle": END_LOCAL["index"], "ring": END_LOCAL["index"]}
LOWER2PALM_R = np.diag([1.0, -1.0, -1.0])
PALM_ORIGIN_IN_LOWER = np.array([-0.05, -0.03689, -0.0345])


def _rpy(r, p, y):
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def _about_minus_z(q):
    c, s = np.cos(q), np.sin(q)
    return np.array([[c, s, 0], [-s, c, 0], [0, 0, 1.0]])  # Rot(-z, q)


def published_tip(finger: str, q_by_number: dict) -> np.ndarray:
    """The published fingertip end (tip head) of ``finger`` in gpgrasp's palm frame."""
    R, p = np.eye(3), np.zeros(3)
    for n, xyz, rpy in PUBLISHED[finger]:
        p = p + R @ np.asarray(xyz)
        R = R @ _rpy(*rpy) @ _about_minus_z(q_by_number.get(n, 0.0))
    tip_lower = p + R @ np.asarray(TIP_HEAD[finger], dtype=float)
    return LOWER2PALM_R @ (tip_lower - PALM_ORIGIN_IN_LOWER)


def model_ends(hand, q) -> np.ndarray:
    """(B, 4, 3) fingertip ends of the built-in model, palm frame, in hand.fingers' order."""
    _, R, p = hand.body_frames(q, [hand.spec.finger(f).body for f in hand.fingers])
    local = np.array([END_LOCAL[f] for f in hand.fingers])
    return p + np.einsum("bkij,kj->bki", R, local)


def _by_number(hand, q):
    return {n: float(q[hand.joint_names.index(name)]) for n, name in NAMES.items()}


def test_published_limits_and_joint_order(leap):
    for n, name in NAMES.items():
        lo, hi = LIMITS[n] if n in LIMITS else LIMITS[n % 4]
        np.testing.assert_allclose(leap.joint_limits[leap.joint_names.index(name)], (lo, hi), atol=1e-9)
    assert leap.fingers == ("thumb", "index", "middle", "ring")
    assert leap.contact_fingers == ("thumb", "index", "middle")


def test_zero_pose_fingertips_match_published(leap):
    ends = model_ends(leap, leap.zero_pose)[0]
    for k, f in enumerate(leap.fingers):
        want = published_tip(f, {})
        err = np.linalg.norm(ends[k] - want)
        assert err < TOL_M, f"{f}: {err * 1e3:.2f} mm from the published tip {want}"
    # the published hand at zero: fingers straight along +x, 45.45 mm apart; thumb out sideways
    tips = np.array([published_tip(f, {}) for f in ("index", "middle", "ring")])
    np.testing.assert_allclose(tips[:, 0], 0.1801, atol=1e-4)
    np.testing.assert_allclose(np.diff(tips[:, 1]), 0.04545, atol=1e-4)
    assert published_tip("thumb", {})[1] == pytest.approx(-0.1735, abs=5e-4)


def test_random_poses_fingertips_match_published(leap, poses):
    q = poses(leap, 200, seed=5)
    ends = model_ends(leap, q)
    worst = 0.0
    for i in range(len(q)):
        qn = _by_number(leap, q[i])
        for k, f in enumerate(leap.fingers):
            worst = max(worst, float(np.linalg.norm(ends[i, k] - published_tip(f, qn))))
    assert worst < TOL_M, f"fingertip ends differ from the published chain by up to {worst * 1e3:.2f} mm"


def test_published_sense_of_closing(leap):
    """Positive MCP forward and thumb swing close towards +z of the palm frame (the pad side)."""
    q = leap.zero_pose.copy()
    q[leap.joint_names.index("index_mcp")] = 1.0
    q[leap.joint_names.index("thumb_swing")] = 1.0
    qn = _by_number(leap, q)
    assert published_tip("index", qn)[2] > 0.05 and published_tip("thumb", qn)[2] > 0.05
    ends = model_ends(leap, q)[0]
    assert ends[leap.fingers.index("index"), 2] > 0.05 and ends[0, 2] > 0.05


def _reference_file():
    base = REFERENCE_HANDS / "leap"
    found = sorted(base.glob("*.urdf")) + sorted(base.glob("*.xml")) if base.is_dir() else []
    if not found:
        pytest.skip(f"no LEAP reference model in {base}")
    return found[0]


def test_against_reference_model(leap, poses):
    """A published LEAP URDF/MJCF (joints named "0".."15", links palm_lower, fingertip, ...)."""
    path = _reference_file()
    spec = mujoco.MjSpec.from_file(str(path))
    spec.compiler.fusestatic = False
    ref = spec.compile()
    d = mujoco.MjData(ref)
    links = {"index": "fingertip", "middle": "fingertip_2", "ring": "fingertip_3", "thumb": "thumb_fingertip"}
    palm = ref.body("palm_lower").id
    q = np.vstack([leap.zero_pose, poses(leap, 50, seed=6)])
    ends = model_ends(leap, q)
    worst = 0.0
    for i in range(len(q)):
        d.qpos[:] = ref.qpos0
        for n, value in _by_number(leap, q[i]).items():
            d.qpos[ref.jnt_qposadr[ref.joint(str(n)).id]] = value
        mujoco.mj_kinematics(ref, d)
        Rp, pp = d.xmat[palm].reshape(3, 3), d.xpos[palm]
        for k, f in enumerate(leap.fingers):
            b = ref.body(links[f]).id
            tip_world = d.xpos[b] + d.xmat[b].reshape(3, 3) @ np.asarray(TIP_HEAD[f], dtype=float)
            tip = LOWER2PALM_R @ (Rp.T @ (tip_world - pp) - PALM_ORIGIN_IN_LOWER)
            worst = max(worst, float(np.linalg.norm(ends[i, k] - tip)))
    assert worst < TOL_M, f"{path.name}: fingertip ends differ by up to {worst * 1e3:.2f} mm"
