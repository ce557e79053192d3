"""Hold until the plant is still: the executor's wait after a pick (or a push) before it looks again.

A fruit coming free releases its truss: the truss springs back and its other fruit move to a new rest 1.7-17.5 mm
away (median 5.4 mm) and swing about it on their peduncles, as lightly damped pendulums (1.5-2.7 Hz): up to ~10 mm
from the rest in the first 0.6 s, below 0.5 mm after 3 s (``uncle-exec scene probe clustered --decay``, BENCHMARKS.md
"The swing after a pick"). A fixed short hold leaves them swinging when the next target is perceived, and the grasp
planned on that picture closes where the fruit no longer is ("not detached", "fruit missed the basket").
So the arm, its gripper open over the basket, holds while the camera watches: it perceives every
``period_s`` and goes on once every fruit still to pick has kept its perceived centre within
``tolerance_m`` over the last ``frames`` frames, or after ``max_wait_s``. The last frame is handed to the
next attempt as its perception (nothing moved since).

Only what a real system has is used: the robot's own camera (the perception stage) and its record of which
fruit it has taken or knocked off. :func:`wait_until_still` is the criterion itself, on any "perceive now"
callable and clock; :func:`hold_until_still` runs it in the simulated harvest and
:meth:`uncle_exec.real.harvest.RealHarvester.hold_until_still` on the real arm (camera frames, the arm's clock).
World frame, m, s.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SettleSettings:
    """When the plant counts as still (m, s).

    Attributes:
        hold_s: the first hold after the gripper opens, without looking (the fruit falls into the basket).
        period_s: between two frames.
        frames: consecutive frames whose perceived centres must agree.
        tolerance_m: the largest spread of one fruit's perceived centre over those frames.
        max_wait_s: the hold ends after this long, still or not (the record says which).
        far_factor: a window whose spread exceeds this many tolerances is followed by a hold of a whole window
            before the next frame.
    """

    # 0.5 s: the hold the executor always had (the fruit leaves the jaws and falls ~0.15 m into the basket).
    hold_s: float = 0.5
    # 3 frames 0.2 s apart span 0.4 s: at every swing period seen (0.37-0.67 s, 1.5-2.7 Hz) they fall 0.30-0.54
    # of a period apart, never twice per period (where samples of a swing can coincide), so three frames cannot
    # agree within the tolerance while a fruit swings by more than about it.
    period_s: float = 0.2
    frames: int = 3
    # 2 mm: the planner's own clearance on fruit models (planners/fruit_aware.yaml) and well above the perceived
    # centre's frame-to-frame noise (0.1-0.3 mm measured on a still scene, sim detector).
    tolerance_m: float = 0.002
    # 4 s: a 50 mm swing of a 2 Hz pendulum decays below 2 mm in ln(25) / (zeta omega) = 2.6 s at zeta = 0.1 and
    # 5.1 s at the lightest damping the scenes draw (zeta = 0.05): the hold covers zeta >= 0.065 and is bounded.
    # The swings measured on the plant (<= ~10 mm, decaying at >= the sampled zeta) need at most ln(5) / (zeta omega)
    # = 3.4 s at zeta = 0.05 and 1.5 Hz, within the 4 s.
    max_wait_s: float = 4.0
    # a spread beyond 4 x the tolerance is a swing, not noise: the next window starts after frames x period_s,
    # without frames in between (each frame is a full perception)
    far_factor: float = 4.0


SETTLE = SettleSettings()


#: ``perceive() -> (frame, centres)``: one perception now; ``centres`` maps each fruit to watch to its perceived
#: centre (3,) [m, world]; ``frame`` is whatever the caller hands on as the next attempt's perception.
PerceiveFn = Callable[[], tuple[Any, Mapping[int, np.ndarray]]]


def wait_until_still(perceive: PerceiveFn, now: Callable[[], float], sleep: Callable[[float], None],
                     settings: SettleSettings = SETTLE) -> tuple[dict, Any]:
    """Hold (``sleep``) until the watched fruit are still, as perceived; the one implementation of both executors.

    Frames are ``period_s`` apart on the ``now`` clock, counted from the time each one was taken (a perception
    that takes time, as on the real arm, does not stretch the spacing; in simulation it takes none).

    Args:
        perceive: one perception now (see :data:`PerceiveFn`); the fruit to watch are the caller's choice.
        now: the clock [s] (simulated time, or the real arm's clock).
        sleep: hold the arm for that many seconds (``backend.stop`` in simulation; the SDK's hold thread keeps
            the real arm stiff while the caller sleeps).
        settings: the stillness criterion.

    Returns:
        (``{"waited_s", "frames", "still", "spread_mm", "moving"}``, the last frame): the hold after ``hold_s``
        [s], frames perceived, whether the criterion was met (False: the hold ran to ``max_wait_s``), the largest
        spread over the last frames [mm] and the fruit it belongs to (None when still).
    """
    if settings.hold_s > 0.0:
        sleep(settings.hold_s)
    t0 = float(now())
    window: deque = deque(maxlen=max(2, int(settings.frames)))
    spread, moving, n = float("inf"), None, 0
    while True:
        t_frame = float(now())
        frame, centres = perceive()
        n += 1
        window.append({k: np.asarray(c, dtype=float) for k, c in centres.items()})
        hold = settings.period_s
        if len(window) == window.maxlen:
            spread, moving = _spread(list(window))
            if spread <= settings.tolerance_m:
                break
            if spread > settings.far_factor * settings.tolerance_m:  # far from still: look again a window later
                window.clear()
                hold = settings.period_s * settings.frames
        t = float(now())
        left = settings.max_wait_s - (t - t0)
        if left <= 1e-9:
            break
        wait = min(t_frame + hold - t, left)
        if wait > 0.0:
            sleep(wait)
    still = spread <= settings.tolerance_m
    out = {"waited_s": float(now()) - t0, "frames": n, "still": bool(still),
           "spread_mm": float(1e3 * spread) if np.isfinite(spread) else None, "moving": None if still else moving}
    log.info("settle: %.2f s, %d frames, %s (spread %.1f mm%s)", out["waited_s"], n, "still" if still else "still moving",
             1e3 * spread if np.isfinite(spread) else float("nan"), "" if still else f", fruit {moving}")
    return out, frame


def hold_until_still(h, exclude: set[int], settings: SettleSettings = SETTLE) -> dict:
    """The simulated executor's hold: :func:`wait_until_still` on the harvester's perception and simulated time.

    Args:
        h: the :class:`~uncle_exec.harvest.loop.Harvester` (its backend, world and perception).
        exclude: fruit ids not to watch (taken, dropped or knocked off: they may roll in the basket or on the floor).
        settings: the stillness criterion.

    Returns:
        The hold's record (see :func:`wait_until_still`). ``h._reuse`` is set to the last frame for the next
        perception.
    """
    world = h.world

    def perceive():
        obs = h._perceive()
        watched = {fid: o.centroid_world for fid, o in obs.items() if o.observed and fid not in exclude and fid < 1000}
        return obs, watched

    out, obs = wait_until_still(perceive, lambda: float(world.sim_time), h.backend.stop, settings)
    h._reuse = (world.sim_time, obs)  # the next attempt perceives nothing new: this frame is now
    return out


def _spread(frames: list[dict[int, np.ndarray]]) -> tuple[float, int | None]:
    """The largest distance [m] between two perceived centres of one fruit over ``frames`` (fruit seen in every
    frame), and that fruit; (0, None) when no fruit is seen in all of them."""
    common = set(frames[0]).intersection(*frames[1:])
    worst, who = 0.0, None
    for fid in sorted(common):
        c = np.array([f[fid] for f in frames])
        d = float(np.max(np.linalg.norm(c[:, None, :] - c[None, :, :], axis=-1)))
        if d > worst:
            worst, who = d, fid
    return worst, who
