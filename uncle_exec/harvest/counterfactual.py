"""Counterfactual outcomes: what would have happened had an abstaining decision attempted its best grasp.

In simulation the world can be copied: :class:`WorldSnapshot` saves the PyBullet state (every body's
pose and velocity, joint states) together with the Python-side state the physics step keeps (simulated
time, peduncle constraints and their overload timers) and the backend's motor commands; after a
throw-away pick it puts everything back, re-creating any peduncle constraint the pick broke exactly as
PyBullet described it at the snapshot (``getConstraintInfo``) and re-activating the plant's spring joints. The harvest then continues from exactly the
state the decision saw, so an abstention's outcome becomes known without changing what follows.

A counterfactual pick is the factual pick's code (``Harvester._execute_pick``: planning with the same
fallback grasps, trajectory, execution, verification) on the grasp the decision would have executed
(``Decision.best_grasp`` then ``Decision.alternatives``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class WorldSnapshot:
    """A restorable copy of a simulated world and its PyBullet backend (see the module docstring)."""

    world: Any
    backend: Any
    state_id: int
    sim_time: float
    attached: dict[int, bool]
    over_time: dict[int, float]
    backend_state: dict[str, Any] = field(default_factory=dict)

    _BACKEND_FIELDS = ("_finger_target", "_finger_force", "_q_cmd", "_qd_cmd", "_phase")

    @classmethod
    def take(cls, world: Any, backend: Any) -> WorldSnapshot:
        import pybullet as p

        sid = p.saveState(physicsClientId=world.client)
        bstate = {k: _copy(getattr(backend, k)) for k in cls._BACKEND_FIELDS if hasattr(backend, k)}
        bstate["target_fruit_id"] = backend.target_fruit_id
        bstate["holding"] = bool(getattr(backend.monitor, "holding", False))
        # each attached fruit's breakable constraint as PyBullet holds it (bodies, pivots, frames, max force), so a
        # constraint the pick breaks is re-created exactly; and which plant spring joints are active
        bstate["constraints"] = {f.fruit_id: p.getConstraintInfo(f.constraint_id, physicsClientId=world.client)
                                 for f in world.fruits if f.constraint_id is not None}
        plant = getattr(world, "plant", None)
        bstate["joints_active"] = [bool(j.active) for j in plant.joints] if plant is not None else []
        return cls(world, backend, sid, float(world.sim_time),
                   {f.fruit_id: f.constraint_id is not None for f in world.fruits},
                   {f.fruit_id: float(f._over_time) for f in world.fruits}, bstate)

    def restore(self) -> None:
        """Put the world and the backend back as they were at :meth:`take` (the snapshot stays usable)."""
        import pybullet as p

        w, cid = self.world, self.world.client
        p.restoreState(stateId=self.state_id, physicsClientId=cid)
        plant = getattr(w, "plant", None)
        for f in w.fruits:
            if self.attached[f.fruit_id] and f.constraint_id is None:
                f.constraint_id = _recreate(self.backend_state["constraints"][f.fruit_id], cid)
                if plant is not None and f.fruit_id in plant.joint_of:
                    plant.joint_of[f.fruit_id].constraint_id = f.constraint_id
            elif not self.attached[f.fruit_id] and f.constraint_id is not None:  # pragma: no cover - cannot re-attach
                p.removeConstraint(f.constraint_id, physicsClientId=cid)
                f.constraint_id = None
            f._over_time = self.over_time[f.fruit_id]
        if plant is not None:
            for j, active in zip(plant.joints, self.backend_state["joints_active"]):
                j.active = active
        w.sim_time = self.sim_time
        b = self.backend
        b.target_fruit_id = self.backend_state["target_fruit_id"]
        b.monitor.holding = self.backend_state["holding"]
        for k in self._BACKEND_FIELDS:
            if k in self.backend_state:
                setattr(b, k, _copy(self.backend_state[k]))
        if hasattr(b, "_drive"):  # the motors' targets are not part of PyBullet's saved state
            b._drive(b._q_cmd, b._qd_cmd)

    def close(self) -> None:
        import pybullet as p

        p.removeState(self.state_id, physicsClientId=self.world.client)


def _copy(v: Any) -> Any:
    return v.copy() if isinstance(v, np.ndarray) else v


def counterfactual_pick(harvester: Any, fid: int, grasps: list, observations: dict[int, Any], rec: Any) -> dict[str, Any]:
    """Execute ``grasps`` (best first, the planner's fallbacks after) on fruit ``fid`` in a copy of the world.

    ``rec``: a fresh ``FruitRecord`` the throw-away pick fills in. Returns the JSON-able outcome
    ``{"outcome", "reason", "obstacle_hits", "damage", "in_basket", "seconds"}``; the harvester's world and
    backend are restored before returning, whatever happened.
    """
    t0 = time.perf_counter()
    snap = WorldSnapshot.take(harvester.world, harvester.backend)
    # the pick's hold until still perceives (harvest/settle.py): its noise draws and last frame are the copy's too
    rng_state, reuse = harvester.rng.bit_generator.state, getattr(harvester, "_reuse", None)
    try:
        harvester._execute_pick(fid, grasps, observations, rec, {})
    except Exception as exc:  # noqa: BLE001 - a failing counterfactual is recorded, never ends the harvest
        rec.outcome, rec.reason = "failed", f"error: {type(exc).__name__}: {exc}"
    finally:
        snap.restore()
        snap.close()
        harvester.rng.bit_generator.state, harvester._reuse = rng_state, reuse
    return {"outcome": rec.outcome, "reason": rec.reason, "obstacle_hits": list(rec.obstacle_hits),
            "damage": bool(rec.damage), "in_basket": bool(rec.in_basket), "seconds": time.perf_counter() - t0}


def _recreate(info: tuple, client: int) -> int:
    """A constraint like the one ``p.getConstraintInfo`` described (parent, child, type, axis, pivots, frames,
    max force); returns its new id."""
    import pybullet as p

    parent, parent_link, child, child_link, ctype, axis, piv_p, piv_c, orn_p, orn_c, max_force = info[:11]
    new = p.createConstraint(parent, parent_link, child, child_link, ctype, list(axis), list(piv_p), list(piv_c),
                             list(orn_p), list(orn_c), physicsClientId=client)
    p.changeConstraint(new, maxForce=max_force, physicsClientId=client)
    return new
