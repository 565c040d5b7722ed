"""A co-simulation that closes the loop: a Python master steps the FMU (goal mode) and a
PyBullet iiwa in turn, in the report's scenario, and the arm reaches the target with no link
touching the obstacle.

The scenario (report, section 3.1.3 and Figure 1): the end effector goes from (0.4, -0.3, 0.45)
to (0.4, 0.3, 0.45) m, at x = 0.4 as in the report, past a sphere of 5 cm radius at
(0.3, 0, 0.55) m, beside the path where the forearm sweeps. PyBullet loads the shipped
`urdf/iiwa14.urdf` (DIRECT), is velocity-controlled with the FMU's qdot, and is the collision
truth: `getClosestPoints` between the arm and the sphere, with contact forces off so that a
collision is recorded rather than bounced off. The same loop with the FMU told of no obstacle
touches the sphere: the scenario really puts the sphere in a link's way.
"""

from __future__ import annotations

import numpy as np
import pybullet
import pytest
from conftest import URDF
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

START = np.array([0.4, -0.3, 0.45])
TARGET = np.array([0.4, 0.3, 0.45])
SPHERE_CENTER = np.array([0.3, 0.0, 0.55])
SPHERE_RADIUS = 0.05
REST = np.array([0.0, 0.6, 0.0, -1.5, 0.0, 0.9, 0.0])
DT = 1.0 / 240.0
DURATION = 6.0


class Arm:
    """The PyBullet side: the iiwa (velocity control) and the sphere (no contact forces)."""

    def __init__(self):
        self.client = pybullet.connect(pybullet.DIRECT)
        pybullet.setTimeStep(DT, physicsClientId=self.client)
        self.robot = pybullet.loadURDF(
            str(URDF), useFixedBase=True, physicsClientId=self.client
        )
        n = pybullet.getNumJoints(self.robot, physicsClientId=self.client)
        info = [
            pybullet.getJointInfo(self.robot, j, physicsClientId=self.client)
            for j in range(n)
        ]
        self.joints = [i[0] for i in info if i[2] == pybullet.JOINT_REVOLUTE]
        self.ee = next(i[0] for i in info if i[12].decode() == "iiwa_link_ee")
        shape = pybullet.createCollisionShape(
            pybullet.GEOM_SPHERE, radius=SPHERE_RADIUS, physicsClientId=self.client
        )
        self.sphere = pybullet.createMultiBody(
            0.0, shape, -1, SPHERE_CENTER.tolist(), physicsClientId=self.client
        )
        for link in [-1, *range(n)]:
            pybullet.setCollisionFilterPair(
                self.robot, self.sphere, link, -1, 0, physicsClientId=self.client
            )

    def close(self):
        pybullet.disconnect(self.client)

    def set_q(self, q):
        for j, v in zip(self.joints, q):
            pybullet.resetJointState(
                self.robot, j, float(v), 0.0, physicsClientId=self.client
            )

    def q(self) -> np.ndarray:
        states = pybullet.getJointStates(
            self.robot, self.joints, physicsClientId=self.client
        )
        return np.array([s[0] for s in states])

    def ee_position(self) -> np.ndarray:
        s = pybullet.getLinkState(
            self.robot, self.ee, computeForwardKinematics=1, physicsClientId=self.client
        )
        return np.array(s[4])

    def solve(self, position) -> np.ndarray:
        """Damped least-squares IK from the rest pose, with the rest pose in the null space."""
        q = REST.copy()
        for _ in range(300):
            self.set_q(q)
            error = position - self.ee_position()
            if np.linalg.norm(error) < 1e-6:
                break
            zero = [0.0] * len(q)
            jac, _ = pybullet.calculateJacobian(
                self.robot, self.ee, [0, 0, 0], q.tolist(), zero, zero,
                physicsClientId=self.client,
            )  # fmt: skip
            j = np.array(jac)
            j_pinv = j.T @ np.linalg.inv(j @ j.T + 0.05**2 * np.eye(3))
            q = (
                q
                + j_pinv @ np.clip(error, -0.05, 0.05)
                + 0.1 * (np.eye(7) - j_pinv @ j) @ (REST - q)
            )
        self.set_q(q)
        return q

    def command(self, qdot):
        pybullet.setJointMotorControlArray(
            self.robot, self.joints, pybullet.VELOCITY_CONTROL, targetVelocities=list(qdot),
            forces=[500.0] * len(qdot), physicsClientId=self.client,
        )  # fmt: skip
        pybullet.stepSimulation(physicsClientId=self.client)

    def clearance(self) -> float:
        """Smallest distance between a moving link and the sphere (the base cannot move)."""
        points = pybullet.getClosestPoints(
            self.robot, self.sphere, 1.0, physicsClientId=self.client
        )
        return min((p[8] for p in points if p[3] >= 0), default=1.0)


class Fmu:
    """The master's view of either FMU: set q, step, read qdot and diagnostics."""

    def __init__(self, version, path, unzip_dir, n_obstacles):
        md = read_model_description(str(path))
        self.version = version
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        cls = FMU2Slave if version == 2 else FMU3Slave
        self.s = cls(
            guid=md.guid, unzipDirectory=unzip_dir,
            modelIdentifier=md.coSimulation.modelIdentifier, instanceName=f"cosim{version}",
        )  # fmt: skip
        self.s.instantiate()
        if version == 2:
            self.s.setupExperiment(startTime=0.0)
            self.s.enterInitializationMode()
            self.s.setBoolean([self.vr["use_goal"]], [True])
            self.s.setReal([self.vr[f"goal[{i + 1}]"] for i in range(3)], list(TARGET))
            self.s.setInteger([self.vr["n_obstacles"]], [n_obstacles])
            self.s.setReal(
                [self.vr[f"obstacle[1].center[{i + 1}]"] for i in range(3)],
                list(SPHERE_CENTER),
            )
            self.s.setReal([self.vr["obstacle[1].radius"]], [SPHERE_RADIUS])
            self.q_vrs = [self.vr[f"q[{i + 1}]"] for i in range(7)]
            self.qdot_vrs = [self.vr[f"qdot[{i + 1}]"] for i in range(7)]
        else:
            self.s.enterInitializationMode(startTime=0.0)
            self.s.setBoolean([self.vr["use_goal"]], [True])
            self.s.setFloat64([self.vr["goal"]], list(TARGET))
            self.s.setInt32([self.vr["n_obstacles"]], [n_obstacles])
            centers = np.zeros(48)
            centers[:3] = SPHERE_CENTER
            radii = np.full(16, 0.05)
            radii[0] = SPHERE_RADIUS
            self.s.setFloat64([self.vr["obstacle_center"]], list(centers))
            self.s.setFloat64([self.vr["obstacle_radius"]], list(radii))

    def start(self, q):
        self.set_q(q)
        self.s.exitInitializationMode()

    def set_q(self, q):
        if self.version == 2:
            self.s.setReal(self.q_vrs, list(q))
        else:
            self.s.setFloat64([self.vr["q"]], list(q))

    def qdot(self) -> np.ndarray:
        if self.version == 2:
            return np.array(self.s.getReal(self.qdot_vrs))
        return np.array(self.s.getFloat64([self.vr["qdot"]], 7))

    def n_active(self) -> int:
        vr = [self.vr["n_active_points"]]
        return (self.s.getInteger(vr) if self.version == 2 else self.s.getInt32(vr))[0]

    def close(self):
        self.s.terminate()
        self.s.freeInstance()


def run(version, path, unzip_dir, n_obstacles):
    arm = Arm()
    try:
        q0 = arm.solve(START)
        assert np.linalg.norm(arm.ee_position() - START) < 1e-3
        fmu = Fmu(version, path, unzip_dir, n_obstacles)
        try:
            fmu.start(q0)
            t, clearance, active, errors = 0.0, [], 0, []
            while t < DURATION:
                # The master's turn: the arm's q in, one communication step, qdot out.
                fmu.set_q(arm.q())
                fmu.s.doStep(t, DT)
                qdot = fmu.qdot()
                assert np.all(np.isfinite(qdot))
                active += fmu.n_active() > 0
                # PyBullet's turn: the command for [t, t + DT].
                arm.command(qdot)
                t += DT
                clearance.append(arm.clearance())
                errors.append(np.linalg.norm(arm.ee_position() - TARGET))
        finally:
            fmu.close()
        return np.array(clearance), np.array(errors), active
    finally:
        arm.close()


@pytest.mark.parametrize("version", [2, 3])
def test_the_arm_reaches_the_target_with_no_link_touching_the_sphere(
    unzipped, fmu2, fmu3, version
):
    path = {2: fmu2, 3: fmu3}[version]
    clearance, errors, active = run(version, path, unzipped[version], n_obstacles=1)
    assert clearance.min() > 0.0, f"a link touched the sphere: {clearance.min():.4f} m"
    assert errors[-1] < 0.01, (
        f"the end effector stopped {errors[-1]:.3f} m from the target"
    )
    assert active > 0


def test_told_of_no_obstacle_the_same_loop_touches_the_sphere(unzipped, fmu2):
    clearance, errors, _ = run(2, fmu2, unzipped[2], n_obstacles=0)
    assert errors[-1] < 0.01
    assert clearance.min() <= 0.0, (
        f"the sphere was never in the way: {clearance.min():.4f} m"
    )
