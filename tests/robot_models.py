"""Robot models written by the tests: a small MJCF arm with one mesh, and zips of it.

``TINY_ARM`` is a 4-DOF arm (shoulder pitch/roll, elbow, wrist) of capsules, with a box mesh
(``meshes/hand.obj``) on the hand: position servos with a forcerange on the shoulder, plain
motors on the rest, no keyframe (a registration gives the home posture). Its parts are
small enough to convert and simulate in a fraction of a second.
"""

from __future__ import annotations

import io
import zipfile
from pathlib import Path
from typing import Any

HOME = (0.3, 0.2, 1.2, 0.3)

TINY_ARM = """<mujoco model="tiny_arm">
  <compiler angle="radian" meshdir="meshes"/>
  <option timestep="0.002"/>
  <asset><mesh name="hand" file="hand.obj"/></asset>
  <worldbody>
    <body name="base" pos="0 0 0.5">
      <geom type="cylinder" size="0.06 0.05" contype="0" conaffinity="0"/>
      <body name="upper" pos="0 0 0.05">
        <joint name="shoulder_pitch" axis="0 1 0" range="-2 2" damping="0.2"/>
        <geom type="sphere" size="0.04" mass="0.4"/>
        <body name="upper_roll">
          <joint name="shoulder_roll" axis="1 0 0" range="-1.5 1.5" damping="0.2"/>
          <geom type="capsule" fromto="0 0 0 0.25 0 0" size="0.03" mass="1.5"/>
          <body name="fore" pos="0.25 0 0">
            <joint name="elbow" axis="0 1 0" range="0 2.5" damping="0.1"/>
            <geom type="capsule" fromto="0 0 0 0.22 0 0" size="0.025" mass="1.0"/>
            <body name="hand" pos="0.22 0 0">
              <joint name="wrist" axis="0 1 0" range="-1.5 1.5" damping="0.05"/>
              <geom type="mesh" mesh="hand" mass="0.3"/>
              <site name="tool" pos="0.05 0 0"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position joint="shoulder_pitch" kp="300" forcerange="-40 40"/>
    <position joint="shoulder_roll" kp="300" forcerange="-40 40"/>
    <motor joint="elbow" ctrlrange="-25 25"/>
    <motor joint="wrist" ctrlrange="-8 8"/>
  </actuator>
</mujoco>
"""

#: A 4 x 3 x 2 cm box as OBJ text (8 vertices, 12 triangles).
HAND_OBJ = "\n".join(
    [f"v {x} {y} {z}" for x in (0, 0.04) for y in (-0.015, 0.015) for z in (-0.01, 0.01)]
    + [
        "f 1 2 4", "f 1 4 3", "f 5 7 8", "f 5 8 6", "f 1 5 6", "f 1 6 2",
        "f 3 4 8", "f 3 8 7", "f 1 3 7", "f 1 7 5", "f 2 6 8", "f 2 8 4",
    ]
) + "\n"  # fmt: skip


def write_tiny_arm(folder: Path, xml: str = TINY_ARM) -> Path:
    """The arm as files: ``folder/tiny_arm.xml`` and ``folder/meshes/hand.obj``."""
    (folder / "meshes").mkdir(parents=True, exist_ok=True)
    (folder / "meshes" / "hand.obj").write_text(HAND_OBJ)
    path = folder / "tiny_arm.xml"
    path.write_text(xml)
    return path


def zip_of(files: dict[str, bytes | str]) -> bytes:
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as archive:
        for name, data in files.items():
            archive.writestr(name, data)
    return out.getvalue()


def tiny_arm_zip(xml: str = TINY_ARM) -> bytes:
    return zip_of({"tiny_arm.xml": xml, "meshes/hand.obj": HAND_OBJ})


#: The arms of ../shared a user brings (robots/README.md there gives the UR5e's and the
#: Kinova Gen3's home postures; the Panda's is its Menagerie keyframe), as registered.
SHARED = Path(__file__).resolve().parents[2] / "shared"
SHARED_ARMS: dict[str, dict[str, Any]] = {
    "panda": {"menagerie": "franka_emika_panda:panda_nohand", "ee_body": "attachment"},
    "ur5e": {
        "mjcf": SHARED / "robots" / "ur5e" / "robot.xml",
        "ee_body": "right_hand",
        "home": (-0.470, -1.735, 2.480, -2.275, -1.590, -1.991),
    },
    "kinova3": {
        "mjcf": SHARED / "robots" / "kinova3" / "robot.xml",
        "ee_body": "right_hand",
        "home": (0.000, 0.650, 0.000, 1.890, 0.000, 0.600, -1.571),
    },
}


def shared_arm_path(name: str) -> Path:
    """The MJCF file of a shared arm (the Panda's through MENAGERIE_ROOT); skips the test
    when it is not on this machine."""
    import os

    import pytest

    arm = SHARED_ARMS[name]
    if "mjcf" in arm:
        path = Path(arm["mjcf"])
    else:
        root = os.environ.get("MENAGERIE_ROOT")
        if not root:
            pytest.skip("MENAGERIE_ROOT unset (make test sets it to ../shared/menagerie)")
        robot, _, model = str(arm["menagerie"]).partition(":")
        path = Path(root) / robot / f"{model}.xml"
    if not path.is_file():
        pytest.skip(f"{path} is not on this machine")
    return path


def shared_arm_cli_args(name: str) -> list[str]:
    """``cmpdb robots add NAME ...`` arguments that register a shared arm."""
    arm = SHARED_ARMS[name]
    shared_arm_path(name)  # skips when absent
    args = [name, "--ee-body", str(arm["ee_body"])]
    if "mjcf" in arm:
        args += ["--mjcf", str(arm["mjcf"])]
    else:
        args += ["--menagerie", str(arm["menagerie"])]
    if "home" in arm:
        args += [f"--home={','.join(str(q) for q in arm['home'])}"]
    return args
