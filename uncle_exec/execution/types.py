"""Typed results shared by every execution backend, and the :class:`ArmBackend` interface.

Joint arrays are ``(6,)`` in rad / rad/s, joint order joint1 … joint6. Times are seconds since the
backend started (simulated time for PyBullet, monotonic wall time for the real arm).
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from ..planning.trajectory import JointTrajectory

ContactKind = Literal["obstacle_hit", "scene_contact", "damage", "detached", "dropped", "neighbour_damage", "slip",
                      "mis_capture", "knocked_off", "stuck_in_jaws"]


@dataclass
class ArmState:
    """Measured arm state: ``q``, ``qd`` ``(6,)``, gripper opening width [m], time [s]."""

    q: np.ndarray
    qd: np.ndarray
    gripper_width: float
    t: float


@dataclass
class ContactEvent:
    """Something the monitor saw during execution.

    kind: ``obstacle_hit`` (robot touched a non-target fruit), ``scene_contact`` (robot touched the
    gutter, a plant part, the table …), ``damage`` (grip force on the target above the damage
    threshold), ``detached`` (the target's peduncle broke), ``dropped`` (the target left the jaws
    after being gripped), ``neighbour_damage`` (compression on a non-target fruit at or above the bruise
    force for the bruise time), ``slip`` (the fruit slid in the jaws during the detach pull beyond the slip
    distance), ``mis_capture`` (the closed jaws hold a neighbour or a stem), ``knocked_off`` (a non-target
    fruit came off the plant during this attempt). ``fruit_id`` is the fruit concerned (None for scene contacts), ``body`` the
    scene body name or id, ``phase`` the trajectory segment, ``force`` [N] the normal force.
    """

    t: float
    kind: ContactKind
    fruit_id: int | None
    body: str
    phase: str
    force: float = 0.0
    link: str = ""


@dataclass
class GripperResult:
    """Outcome of a gripper command: final opening ``width`` [m], ``contact`` made, ``force`` [N]
    (the summed normal force on the target at the end), and why it stopped."""

    width: float
    contact: bool
    force: float
    reason: Literal["reached", "contact", "force_limit", "timeout", "dry_run"]


@dataclass
class ExecutionReport:
    """Outcome of one ``execute`` call.

    ``ok`` is False when the run was aborted (``reason`` says why: a safety trip, an e-stop, …).
    Tracking errors are the maximum over the run of |q_measured − q_commanded| per joint [rad].
    ``tcp_error`` [m] is the distance between the commanded and reached final TCP position where the
    backend can measure it.
    """

    ok: bool
    reason: str
    phase: str
    n_commands: int
    duration: float
    max_tracking_error: np.ndarray = field(default_factory=lambda: np.zeros(6))
    final_error: np.ndarray = field(default_factory=lambda: np.zeros(6))
    tcp_error: float | None = None
    events: list[ContactEvent] = field(default_factory=list)
    wall_time: float = 0.0
    clamped: int = 0

    @property
    def max_error(self) -> float:
        """Largest tracking error over all joints [rad]."""
        return float(np.max(self.max_tracking_error)) if len(self.max_tracking_error) else 0.0


class ArmBackend(abc.ABC):
    """One execution interface for the simulated and the real arm.

    ``dt`` is the backend's control period [s]; trajectories must be sampled at it.
    """

    dt: float

    @abc.abstractmethod
    def state(self) -> ArmState:
        """The measured state now."""

    @abc.abstractmethod
    def execute(self, trajectory: JointTrajectory, phase: str = "") -> ExecutionReport:
        """Track ``trajectory`` (through the safety layer) and report how it went."""

    @abc.abstractmethod
    def gripper(self, width: float, force: float) -> GripperResult:
        """Move the jaws to ``width`` [m], closing with at most ``force`` [N]."""

    @abc.abstractmethod
    def stop(self) -> None:
        """Bring the arm to rest now (damped), whatever it is doing."""

    def events(self) -> list[ContactEvent]:
        """All events seen since the backend was created."""
        return []
