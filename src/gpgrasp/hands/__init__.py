"""Robot hands: MuJoCo models plus a spec, batched kinematics, self-collision, sampling.

The groundwork of the learned hand inverse kinematics (paper Sec. 4, 6.3) and of simulated
execution. Built-in hands: ``barrett`` (BH8-282, 4 DOF), ``allegro`` and ``leap`` (16 DOF); any
other hand comes from an MJCF or URDF model and a spec file (:meth:`Hand.from_files`).
"""

from .grasp_like import GraspLike, pad_opposition
from .hand import BUILTIN_HANDS, Hand, HandSamples, HandSurface
from .spec import CouplingSpec, FingerSpec, HandSpec, load_spec

__all__ = [
    "BUILTIN_HANDS",
    "CouplingSpec",
    "FingerSpec",
    "GraspLike",
    "Hand",
    "HandSamples",
    "HandSpec",
    "HandSurface",
    "load_spec",
    "pad_opposition",
]
