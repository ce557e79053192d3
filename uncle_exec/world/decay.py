"""Free decay of the plant after a pick: how fast a truss-mate's swing dies out.

A fruit coming off releases its truss: the truss springs back and the other fruit on it swing on their
peduncles. This measures that swing on the plant alone, with no robot involved: a built world is settled,
one fruit's calyx joint is removed as a break removes it (the spring joint goes with it) and the fruit is
moved out of the way, then the plant steps freely for ``seconds``. For every other fruit on the truss the
centroid is sampled each step; its swing is the distance from where it comes to rest (the mean over the
last second), and the *envelope* is the peak of that distance in consecutive windows of ``window`` s.

The effective damping ratio of a truss-mate comes from the slope of ln(envelope) against time over the
windows whose envelope still stands above the noise floor (``floor`` m): an underdamped mode decays as
e^{−ζ ω t}, so ζ_eff = −slope / (2π f), f the swing frequency from the zero crossings. A swing that does not
decay (or grows) gives ζ_eff ≤ 0.

World frame, SI units (reported in mm, Hz).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .probe import centroid


@dataclass
class DecayResult:
    """One truss-mate's free swing after fruit ``removed`` came off."""

    removed: int
    fruit_id: int
    stated_zeta: float
    frequency_hz: float
    zeta_eff: float
    envelope_mm: list[float]  # peak distance from rest per window
    window_s: float
    rest_shift_mm: float  # rest position after the pick vs before

    def as_dict(self) -> dict:
        return asdict(self)


def _frequency(x: np.ndarray, dt: float) -> float:
    """Mean frequency [Hz] of the upward zero crossings of ``x`` (n,) sampled every ``dt`` s."""
    up = np.where((x[:-1] < 0.0) & (x[1:] >= 0.0))[0]
    return float(1.0 / (np.diff(up).mean() * dt)) if len(up) >= 2 else float("nan")


def decay_ratio(envelope: np.ndarray, window: float, freq: float, floor: float) -> float:
    """ζ_eff from a swing envelope (peaks per window, m): the least-squares slope of ln(envelope) against the
    window's mid time, over the windows from the largest peak on while the envelope stays above ``floor``;
    NaN with fewer than 3 such windows or no frequency."""
    env = np.asarray(envelope, float)
    if not np.isfinite(freq) or len(env) < 3:
        return float("nan")
    start = int(np.argmax(env))
    keep = [start]
    for k in range(start + 1, len(env)):
        if env[k] < floor:
            break
        keep.append(k)
    if len(keep) < 3:
        return float("nan")
    t = (np.array(keep) + 0.5) * window
    slope = float(np.polyfit(t, np.log(env[keep]), 1)[0])
    return -slope / (2.0 * np.pi * freq)


def free_decay(world, removed: int, seconds: float = 8.0, window: float = 0.6, settle: float = 3.0,
               floor: float = 0.1e-3) -> list[DecayResult]:
    """Remove fruit ``removed`` from its truss and measure its truss-mates' free swing (module docstring).

    The world is consumed: it is left without that fruit. ``window`` must exceed the longest swing period so
    each window holds a peak: 0.6 s exceeds the 0.37–0.59 s of the probe's hanging fruit (1.7–2.7 Hz), not the
    0.67 s of the 1.5 Hz swing seen after a pick before the plant fix (a window may then miss its peak and read
    low; pass a longer one)."""
    import pybullet as p

    world.settle(settle)
    fr = world.fruits[removed]
    mates = [f.fruit_id for f in world.fruits if f.cluster == fr.cluster and f.fruit_id != removed
             and f.constraint_id is not None]
    before = {m: centroid(world, m) for m in mates}
    if fr.constraint_id is not None:
        p.removeConstraint(fr.constraint_id, physicsClientId=world.client)
        fr.constraint_id = None
    world.plant.release(removed)
    p.resetBasePositionAndOrientation(fr.body_id, [0.0, 5.0 + removed, 5.0], [0, 0, 0, 1], physicsClientId=world.client)
    p.changeDynamics(fr.body_id, -1, mass=0.0, physicsClientId=world.client)  # parked out of the scene
    dt = world.scenario.physics.timestep
    n = int(round(seconds / dt))
    track = np.empty((n, len(mates), 3))
    for i in range(n):
        world.step()
        for k, m in enumerate(mates):
            track[i, k] = centroid(world, m)
    tail = int(round(1.0 / dt))
    per = int(round(window / dt))
    zeta = float(world.plant.params[fr.cluster]["damping_ratio"])
    out = []
    for k, m in enumerate(mates):
        rest = track[-tail:, k].mean(axis=0)
        d = track[:, k] - rest
        dist = np.linalg.norm(d, axis=1)
        env = np.array([dist[j:j + per].max() for j in range(0, n - per + 1, per)])
        axis = d[np.argmax(dist)] / max(float(dist.max()), 1e-12)  # the swing's main direction
        freq = _frequency(d @ axis, dt)
        out.append(DecayResult(removed, m, zeta, freq, decay_ratio(env, window, freq, floor),
                               [float(1e3 * e) for e in env], window, float(1e3 * np.linalg.norm(rest - before[m]))))
    return out
