"""An arm with a gripper served through `--robot NAME=FILE,tip=LINK`: `RobotInfo` gives the tip
and its offset, and PyBullet (loading the same unedited file) puts the tip at the same place."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pybullet
import pybullet_data
import pytest

from linkavoid import Client
from linkavoid.server import ServerProcess

PANDA = Path(pybullet_data.getDataPath()) / "franka_panda" / "panda.urdf"


def _pybullet_tip_in_link(urdf: Path, link: str, tip: str) -> tuple[np.ndarray, np.ndarray]:
    """The frame of `tip` in the frame of `link` (both URDF link frames), from PyBullet at q = 0."""
    physics = pybullet.connect(pybullet.DIRECT)
    try:
        body = pybullet.loadURDF(str(urdf), useFixedBase=True, physicsClientId=physics)
        names = {
            pybullet.getJointInfo(body, j, physicsClientId=physics)[12].decode(): j
            for j in range(pybullet.getNumJoints(body, physicsClientId=physics))
        }
        frames = [
            pybullet.getLinkState(body, names[n], physicsClientId=physics)[4:6] for n in (link, tip)
        ]
        inverse = pybullet.invertTransform(*frames[0])
        position, orientation = pybullet.multiplyTransforms(*inverse, *frames[1])
        return np.array(position), np.array(orientation)
    finally:
        pybullet.disconnect(physics)


@pytest.mark.parametrize("tip", ["panda_hand", "panda_link8"])
def test_robot_info_gives_the_tip_and_its_offset(tip: str) -> None:
    with (
        ServerProcess(extra_args=["--robot", f"panda={PANDA},tip={tip}"]) as server,
        Client(server.target) as client,
    ):
        robot = client.robot_info("panda")
    assert robot.dof == 7
    assert robot.end_effector == tip
    assert robot.links[robot.end_effector_link] == "panda_link7"
    position, orientation = _pybullet_tip_in_link(PANDA, "panda_link7", tip)
    np.testing.assert_allclose(robot.end_effector_offset_position, position, atol=1e-9)
    # q and -q are one rotation.
    sign = np.sign(np.dot(robot.end_effector_offset_orientation, orientation))
    np.testing.assert_allclose(robot.end_effector_offset_orientation, sign * orientation, atol=1e-9)
