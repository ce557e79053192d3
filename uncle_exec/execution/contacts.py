"""Contact monitoring for the simulated arm: obstacle hits, scene contacts, grip force, detachment.

Every physics step :meth:`ContactMonitor.update` reads PyBullet's contact points of the robot body and
turns them into :class:`~uncle_exec.execution.types.ContactEvent` s:

* robot vs a fruit other than the target → ``obstacle_hit`` (with the fruit id and the phase);
* robot vs a static body (gutter, stem, leaf, table, basket, …) → ``scene_contact``;
* summed normal force of one jaw on the target above ``damage_force`` → ``damage``;
* the target's peduncle constraint gone → ``detached``; the target leaving both jaws while the
  gripper holds it closed → ``dropped``.

A contact episode (same kind, body, robot link and phase; gaps under 50 ms bridged) is reported
once, with its peak force.
Jaw forces for the damage check are averaged over ``FORCE_WINDOW`` (20 ms).

Damage threshold (default 15 N per jaw, averaged over 20 ms): 1.5 × the harvesting gripper's
10 N nominal jaw force. The gripper alone cannot squeeze harder than its motors, so a sustained jaw
force above it means the fruit is being wedged, pinched against something or dragged while held —
the situations that bruise ripe fruit. It is a stated parameter of the model, not a measured
bruising limit; pass ``damage_force`` to change it.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from .types import ContactEvent

log = logging.getLogger(__name__)

DAMAGE_FORCE = 15.0  # N per jaw (see the module docstring)
DROP_TIME = 0.1  # s without jaw contact while holding ⇒ dropped
EPISODE_GAP = 0.05  # s: contact lost for less than this is the same episode (solver flicker)
FORCE_WINDOW = 0.02  # s, averaging window of the jaw forces for the damage check


@dataclass
class GripContact:
    """Normal force [N] of the left and right jaw on the target this step."""

    left: float = 0.0
    right: float = 0.0

    @property
    def both(self) -> bool:
        return self.left > 0.0 and self.right > 0.0

    @property
    def any(self) -> bool:
        return self.left > 0.0 or self.right > 0.0


class ContactMonitor:
    """Watches the robot's contacts in a :class:`~uncle_exec.world.scene.World`.

    Args:
        world: the built world (``client``, ``arm``, ``fruits``, ``body_to_fruit``, ``static_bodies``).
        target_fruit_id: the fruit meant to be grasped (None: every fruit is an obstacle).
        damage_force: per-jaw normal force [N] counted as damage.
    """

    def __init__(self, world, target_fruit_id: int | None = None, damage_force: float = DAMAGE_FORCE):
        self.world = world
        self.client = world.client
        self.robot_body = world.arm.body_id
        self.target = target_fruit_id
        self.damage_force = float(damage_force)
        li = world.arm.link_index
        self.finger_left = li.get("finger_left", -2)
        self.finger_right = li.get("finger_right", -2)
        self.link_name = {v: k for k, v in li.items()}
        # links fixed to the world (the base, link00) rest on the pedestal: not events
        first_joint = int(min(world.arm.arm_joints))
        self.fixed_links = {v for v in li.values() if v < first_joint}
        self.static_name = {s.body_id: f"{s.kind}:{s.name}" for s in world.static_bodies}
        self.events: list[ContactEvent] = []
        self._open: dict[tuple, ContactEvent] = {}
        self._last_seen: dict[tuple, float] = {}
        self.grip = GripContact()
        self.holding = False
        self._no_grip_time = 0.0
        self._attached = target_fruit_id is not None and world.fruit_attached(target_fruit_id)
        self._peak_grip = 0.0
        self._hist: list[tuple[float, float]] = []
        self.grip_filtered = GripContact()

    @property
    def target_body(self) -> int | None:
        return None if self.target is None else self.world.fruits[self.target].body_id

    def update(self, t: float, phase: str, dt: float) -> list[ContactEvent]:
        """Read this step's contacts; return the events that started now."""
        import pybullet as p

        new: list[ContactEvent] = []
        seen: set[tuple] = set()
        grip = GripContact()
        for c in p.getContactPoints(bodyA=self.robot_body, physicsClientId=self.client):
            body_b, link_a, force = int(c[2]), int(c[3]), float(c[9])
            if body_b == self.robot_body or link_a in self.fixed_links:
                continue
            fid = self.world.body_to_fruit.get(body_b)
            if fid is not None and fid == self.target:
                if link_a == self.finger_left:
                    grip.left += force
                elif link_a == self.finger_right:
                    grip.right += force
                continue
            if fid is not None:
                key = ("obstacle_hit", body_b, link_a, phase)
                ev = ContactEvent(t, "obstacle_hit", fid, f"fruit:{fid}", phase, force, self.link_name.get(link_a, str(link_a)))
            else:
                key = ("scene_contact", body_b, link_a, phase)
                ev = ContactEvent(t, "scene_contact", None, self.static_name.get(body_b, str(body_b)), phase, force,
                                  self.link_name.get(link_a, str(link_a)))
            seen.add(key)
            if key in self._open:
                self._open[key].force = max(self._open[key].force, force)
            else:
                self._open[key] = ev
                self.events.append(ev)
                new.append(ev)
        for key in seen:
            self._last_seen[key] = t
        for key in [k for k in self._open if k not in seen and k[0] in ("obstacle_hit", "scene_contact")]:
            if t - self._last_seen.get(key, t) > EPISODE_GAP:
                del self._open[key]  # the episode ended; a new touch is a new event
        self.grip = grip
        if self.target is not None:
            new.extend(self._target_events(t, phase, dt, grip))
        return new

    def _target_events(self, t: float, phase: str, dt: float, grip: GripContact) -> list[ContactEvent]:
        new: list[ContactEvent] = []
        # damage is judged on the jaw force averaged over FORCE_WINDOW: bruising follows sustained
        # pressure, and single-step contact-solver impulses (a jaw arriving) are not forces on the fruit
        n = max(1, int(round(FORCE_WINDOW / dt)))
        self._hist.append((grip.left, grip.right))
        del self._hist[:-n]
        self.grip_filtered = GripContact(*np.mean(np.array(self._hist), axis=0))
        peak = max(self.grip_filtered.left, self.grip_filtered.right)
        key = ("damage", phase)
        if peak > self.damage_force:
            if key not in self._open:
                ev = ContactEvent(t, "damage", self.target, f"fruit:{self.target}", phase, peak, "fingers")
                self._open[key] = ev
                self.events.append(ev)
                new.append(ev)
            else:
                self._open[key].force = max(self._open[key].force, peak)
        else:
            self._open.pop(key, None)
        self._peak_grip = max(self._peak_grip, peak)
        attached = self.world.fruit_attached(self.target)
        if self._attached and not attached:
            ev = ContactEvent(t, "detached", self.target, f"fruit:{self.target}", phase, self.world.peduncle_force(self.target))
            self.events.append(ev)
            new.append(ev)
        self._attached = attached
        if self.holding:
            self._no_grip_time = 0.0 if grip.any else self._no_grip_time + dt
            if self._no_grip_time >= DROP_TIME:
                ev = ContactEvent(t, "dropped", self.target, f"fruit:{self.target}", phase, 0.0)
                self.events.append(ev)
                new.append(ev)
                self.holding = False
        return new


def summarize(events: list[ContactEvent]) -> dict[str, int]:
    """Count events by kind."""
    out: dict[str, int] = {}
    for e in events:
        out[e.kind] = out.get(e.kind, 0) + 1
    return out


def max_force(events: list[ContactEvent], kind: str) -> float:
    f = [e.force for e in events if e.kind == kind]
    return float(np.max(f)) if f else 0.0
