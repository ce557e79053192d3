"""Test double of z1_sdk's ``unitree_arm_interface`` pybind module (the only double in the project).

It follows the published Python interface (``examples_py/arm_python_interface.cpp`` and
``unitree_arm_interface.pyi`` of unitreerobotics/z1_sdk): ``ArmInterface(hasGripper=True)`` with the
command attributes ``q, qd, tau, gripperQ, gripperQd, gripperTau``, ``lowstate`` (``getQ``,
``getQd``, ``getQdd``, ``getQTau``/``getTau``, ``getGripperQ``), ``_ctrlComp`` (``dt`` = 0.002 s,
``armModel``), ``setFsmLowcmd``, ``setFsm``, ``getCurrentState``, ``loopOn``/``loopOff``,
``backToStart``, ``setArmCmd(q, qd, tau)``, ``setGripperCmd(gripperPos, gripperW, gripperTau)``,
``sendRecv``.

Instead of talking UDP to z1_controller it records every call with a timestamp (``records``) and
moves the measured state to the command sent with each ``sendRecv`` in LOWCMD (one cycle of delay,
ideal tracking), plus ``plant_offset`` (rad, ``(6,)``) to inject a tracking fault.
Module-level knobs for tests: ``clock`` (timestamp source), ``initial_q``, ``instances``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

import numpy as np

clock = time.monotonic
initial_q = np.zeros(6)
instances: list[ArmInterface] = []


def postureToHomo(posture: np.ndarray) -> np.ndarray:
    """(roll, pitch, yaw, x, y, z) → 4×4 (R = Rz·Ry·Rx)."""
    r, p, y, x, yy, z = np.asarray(posture, float)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    T = np.eye(4)
    T[:3, :3] = np.array(
        [[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
         [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
         [-sp, cp * sr, cp * cr]]
    )
    T[:3, 3] = (x, yy, z)
    return T


def homoToPosture(T: np.ndarray) -> np.ndarray:
    T = np.asarray(T, float)
    R = T[:3, :3]
    pitch = np.arcsin(-np.clip(R[2, 0], -1, 1))
    return np.array([np.arctan2(R[2, 1], R[2, 2]), pitch, np.arctan2(R[1, 0], R[0, 0]), *T[:3, 3]])


class ArmFSMState(IntEnum):
    INVALID = 0
    PASSIVE = 1
    JOINTCTRL = 2
    CARTESIAN = 3
    MOVEJ = 4
    MOVEL = 5
    MOVEC = 6
    TEACH = 7
    TEACHREPEAT = 8
    TOSTATE = 9
    SAVESTATE = 10
    TRAJECTORY = 11
    LOWCMD = 12


@dataclass
class Record:
    """One call: ``t`` from :data:`clock`, the method ``name``, copies of its arguments."""

    t: float
    name: str
    args: tuple[Any, ...]


class LowlevelState:
    def __init__(self) -> None:
        self._q = np.array(initial_q, float)
        self._qd = np.zeros(6)
        self._qdd = np.zeros(6)
        self._tau = np.zeros(6)
        self._gripper_q = 0.0

    def getQ(self) -> np.ndarray:
        return self._q.copy()

    def getQd(self) -> np.ndarray:
        return self._qd.copy()

    def getQdd(self) -> np.ndarray:
        return self._qdd.copy()

    def getQTau(self) -> np.ndarray:
        return self._tau.copy()

    def getTau(self) -> np.ndarray:
        return self._tau.copy()

    def getGripperQ(self) -> np.ndarray:
        return np.array([self._gripper_q])


class Z1Model:
    """Only ``inverseDynamics`` is modelled (a deterministic stand-in: 2·sin(q) N·m per joint)."""

    def inverseDynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, Ftip: np.ndarray) -> np.ndarray:
        return 2.0 * np.sin(np.asarray(q, float))

    def getJointQMax(self) -> np.ndarray:
        return np.deg2rad([150, 170, 0, 87, 77, 160])

    def getJointQMin(self) -> np.ndarray:
        return np.deg2rad([-150, 0, -165, -87, -77, -160])

    def getJointSpeedMax(self) -> np.ndarray:
        return np.full(6, 3.1415)


class CtrlComponents:
    def __init__(self) -> None:
        self.armModel = Z1Model()
        self._dt = 0.002

    @property
    def dt(self) -> float:
        return self._dt


class ArmInterface:
    def __init__(self, hasGripper: bool = True) -> None:
        self.hasGripper = bool(hasGripper)
        self.q = np.zeros(6)
        self.qd = np.zeros(6)
        self.tau = np.zeros(6)
        self.gripperQ = 0.0
        self.gripperQd = 0.0
        self.gripperTau = 0.0
        self.lowstate = LowlevelState()
        self._ctrlComp = CtrlComponents()
        self._state = ArmFSMState.PASSIVE
        self._loop = False
        self._cmd: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._gcmd: tuple[float, float, float] | None = None
        self.records: list[Record] = []
        self.plant_offset = np.zeros(6)
        instances.append(self)

    def _rec(self, name: str, *args: Any) -> None:
        self.records.append(Record(clock(), name, tuple(np.array(a, float) if isinstance(a, np.ndarray) else a for a in args)))

    def setFsm(self, fsm: ArmFSMState) -> bool:
        self._rec("setFsm", fsm)
        self._state = ArmFSMState(fsm)
        return True

    def setFsmLowcmd(self) -> None:
        self._rec("setFsmLowcmd")
        self._state = ArmFSMState.LOWCMD

    def getCurrentState(self) -> ArmFSMState:
        return self._state

    def loopOn(self) -> None:
        self._rec("loopOn")
        self._loop = True

    def loopOff(self) -> None:
        self._rec("loopOff")
        self._loop = False

    def backToStart(self) -> None:
        self._rec("backToStart")
        self.lowstate._q = np.zeros(6)
        self._state = ArmFSMState.JOINTCTRL

    def setArmCmd(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> None:
        q, qd, tau = (np.asarray(a, float).reshape(6) for a in (q, qd, tau))
        self._rec("setArmCmd", q, qd, tau)
        self.q, self.qd, self.tau = q.copy(), qd.copy(), tau.copy()
        self._cmd = (q, qd, tau)

    def setGripperCmd(self, gripperPos: float, gripperW: float, gripperTau: float) -> None:
        self._rec("setGripperCmd", float(gripperPos), float(gripperW), float(gripperTau))
        self.gripperQ, self.gripperQd, self.gripperTau = float(gripperPos), float(gripperW), float(gripperTau)
        self._gcmd = (float(gripperPos), float(gripperW), float(gripperTau))

    def sendRecv(self) -> None:
        self._rec("sendRecv")
        if self._state is ArmFSMState.LOWCMD and self._cmd is not None:
            q, qd, tau = self._cmd
            self.lowstate._q = q + self.plant_offset
            self.lowstate._qd = qd.copy()
            self.lowstate._tau = tau.copy()
        if self._state is ArmFSMState.LOWCMD and self._gcmd is not None:
            self.lowstate._gripper_q = float(np.clip(self._gcmd[0], -np.pi / 2, 0.0))

    # high-level calls the adapter does not use (recorded only)
    def MoveJ(self, *args: Any) -> bool:
        self._rec("MoveJ", *args)
        return True

    def setWait(self, Y_N: bool) -> None:
        self._rec("setWait", Y_N)

    def startTrack(self, fsm: ArmFSMState) -> None:
        self._rec("startTrack", fsm)
