"""Which way in: the grasp variants a pick tries, screened and ranked before any IK.

Frames: grasp poses in the world frame (TCP: x jaw-closing, z approach, origin at the jaw centre),
screened sweeps in the robot base frame; m, rad.

Order of the variants (:func:`ordered_variants`):

1. the grasp as given, turned by π and by the profile's rolls (:func:`grasp_rolls`);
2. either the fixed tilts of ``approach_tilts`` (:func:`~.grasp_screen.grasp_variants`) or, with the
   profile's ``approach_search``, a search of the approach cone (a · a₀ ≥ θ_dot), the jaw roll
   (|x · z| ≤ θ_vert) and the grasp depth (:func:`cone_variants`), ranked by the gripper's clearance to the
   modelled obstacles, roomiest first.

The pre-grasp standoff and the detach pull follow each variant's own approach axis
(:func:`~.pick.grasp_poses`), so they stay compatible with the chosen direction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .grasp_screen import ROOMY, GraspVariant, grasp_variants, screen_sweeps
from .profile import PlannerProfile

SCREEN_STEP = 0.005
"""m between the gripper poses screened along a variant's approach line (twice that on the lift and retreat
lines, where the gripper moves away from the fruit). A collision between screened poses is left to the full
check that follows; a screened collision is a real one."""


@dataclass(frozen=True)
class ConeVariant:
    """A searched grasp: approach tilted by ``polar`` from the given one towards ``azimuth`` (about the given
    approach, from its jaw axis), jaw turned by ``roll``, centre moved ``depth`` m along the new approach
    (negative = shallower); ``T_world`` (4, 4) the TCP pose; ``lift_up`` [m] the rise of its detach pull
    (the search's ``lift_ups``: the pull goes back along the variant's own approach, and up by this)."""

    polar: float
    azimuth: float
    roll: float
    depth: float
    T_world: np.ndarray
    lift_up: float = 0.0

    @property
    def tilted(self) -> bool:
        return True

    def label(self) -> str:
        return (f"cone {self.polar:.2f} rad at {self.azimuth:+.2f}, roll {self.roll:+.2f} rad, "
                f"depth {self.depth * 1000:+.0f} mm, lift up {self.lift_up * 1000:.0f} mm")


def grasp_rolls(profile: PlannerProfile) -> list[float]:
    """Rolls [rad] about the approach axis tried for a grasp, in order.

    The parallel jaw is symmetric: a grasp and the same grasp turned by π about its approach axis
    close on the same contacts, so π comes right after the grasp as given, and every profile roll is
    tried on both sides. The two can need very different wrist angles (joint6 spans ±160°, not ±180°).
    """
    extra = [r for r in profile.approach_rolls if r != 0.0]
    return [0.0, np.pi] + [a for r in extra for a in (r, np.pi + r)]


def cone_variants(T_world_grasp: np.ndarray, profile: PlannerProfile) -> list[ConeVariant]:
    """Candidate grasps of the profile's ``approach_search`` for the world TCP pose ``T_world_grasp`` (4, 4).

    Approaches on rings of ``polar`` angle about the given approach a₀ (``azimuths`` per ring; angles whose
    cosine is below ``min_approach_dot`` are dropped), plus a₀ itself with the non-zero depths. The jaw axis
    is the given one projected onto the plane normal to the new approach, then turned by every roll of
    the search's ``rolls``; variants with |x · z_world| > ``max_jaw_vertical`` are dropped.
    """
    s = profile.approach_search
    if s is None:
        return []
    T0 = np.asarray(T_world_grasp, dtype=float)
    x0, y0, a0, c = T0[:3, 0], T0[:3, 1], T0[:3, 2], T0[:3, 3]
    dirs = [(0.0, 0.0, a0)]
    for polar in s.polar:
        if np.cos(polar) < profile.min_approach_dot - 1e-9:
            continue
        for k in range(s.azimuths):
            phi = 2.0 * np.pi * k / s.azimuths
            dirs.append((float(polar), float(phi), np.cos(polar) * a0 + np.sin(polar) * (np.cos(phi) * x0 + np.sin(phi) * y0)))
    rolls = np.asarray(list(s.rolls), dtype=float)
    A = np.array([d[2] for d in dirs])
    A /= np.linalg.norm(A, axis=1, keepdims=True)
    X = x0[None] - (A @ x0)[:, None] * A  # the given jaw axis projected onto each approach's normal plane
    weak = np.linalg.norm(X, axis=1) < 1e-6
    if weak.any():
        X[weak] = np.cross([0.0, 0.0, 1.0], A[weak])
    X /= np.linalg.norm(X, axis=1, keepdims=True)
    AxX = np.cross(A, X)
    # every jaw axis at once: (D, R, 3), as cos(roll) x + sin(roll) (a × x) per direction
    XR = np.cos(rolls)[None, :, None] * X[:, None] + np.sin(rolls)[None, :, None] * AxX[:, None]
    YR = np.cross(np.broadcast_to(A[:, None], XR.shape), XR)
    depths = np.asarray(list(s.depths), dtype=float)
    C = c[None, None] + depths[None, :, None] * A[:, None]  # (D, K, 3) grasp centres
    ups = list(s.lift_ups) if s.lift_ups else [profile.lift_up]
    keep = []  # (direction, roll, depth, lift up) in the order of the loops
    for i, (polar, _, _) in enumerate(dirs):
        for r in range(len(rolls)):
            if abs(XR[i, r, 2]) > profile.max_jaw_vertical + 1e-12:
                continue
            for k, depth in enumerate(s.depths):
                for up in ups:
                    if polar == 0.0 and depth == 0.0 and up == profile.lift_up:
                        continue  # the given approach at the given depth: the rolls of step 1
                    keep.append((i, r, k, up))
    if not keep:
        return []
    ii, rr, kk = (np.array([t[j] for t in keep], dtype=int) for j in range(3))
    T = np.zeros((len(keep), 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2] = XR[ii, rr], YR[ii, rr], A[ii]
    T[:, :3, 3] = C[ii, kk]
    T[:, 3, 3] = 1.0
    return [ConeVariant(dirs[i][0], dirs[i][1], float(rolls[r]), float(s.depths[k]), T[n], float(up))
            for n, (i, r, k, up) in enumerate(keep)]


PRESCREEN = 5
"""The cone search screens exactly only this many times ``max_candidates`` candidates: the ones whose gripper
has the most room at four key poses by the screen's vectorised distance bounds."""


def _prescreen(group, T_bw, profile, screen, cap: float, keep: int):
    """The ``keep`` variants of ``group`` whose gripper parts keep the largest lower-bound distance to the
    obstacles at the pre-grasp pose, halfway along the approach, the grasp and the end of the lift (base
    frame, all variants at once; ties keep the order)."""
    T = np.array([v.T_world for v in group])
    a = T[:, :3, 2]
    key = np.repeat(T[:, None], 4, axis=1)
    key[:, 0, :3, 3] -= profile.standoff * a
    key[:, 1, :3, 3] -= 0.5 * profile.standoff * a
    key[:, 3, :3, 3] -= profile.lift_back * a
    key[:, 3, 2, 3] += np.array([getattr(v, "lift_up", profile.lift_up) for v in group])
    key = T_bw @ key.reshape(-1, 4, 4)
    lb = screen.triples(key, cap).pose_min(len(key)).reshape(len(group), -1).min(axis=1)
    order = np.argsort(-np.minimum(lb, cap), kind="stable")[:keep]
    return [group[i] for i in sorted(order)]


def _screen_group(group, T_bw, profile, screen, world, cap: float, screened_out: list):
    """Screen a group of variants at once; returns [(clearance, index, variant)] of those that pass (the
    gripper keeps the margin everywhere), recording the others in ``screened_out``."""
    sweeps = screen_sweeps(np.array([v.T_world for v in group]), T_bw, profile, SCREEN_STEP,
                           np.array([getattr(v, "lift_up", profile.lift_up) for v in group]))
    starts = np.concatenate([[0], np.cumsum([len(sw) for sw, _ in sweeps])])
    every = np.concatenate([sw for sw, _ in sweeps])
    tri_all = screen.tighten(every, screen.triples(every, cap))
    pose_min = tri_all.pose_min(int(starts[-1]))  # (n,) nothing within cap: inf
    passed = []
    for i, (var, (poses, ends)) in enumerate(zip(group, sweeps)):
        tri = tri_all.poses(int(starts[i]), int(starts[i + 1]))
        pm = pose_min[starts[i]:starts[i + 1]]
        # the pre-grasp pose alone first (its own failure reason), then the three lines
        c = cap
        blocked = False
        for sl in (slice(0, 1), slice(1, None)):
            if pm[sl].min() >= cap:  # no part within cap of any obstacle: the clearance is the cap
                continue
            a = sl.start
            ci, near, at = screen.clearance(poses[sl], cap, world.margin,
                                            triples=tri.poses(a, a + len(poses[sl])))
            if ci < world.margin:
                if sl.start == 0:
                    stage, reason, where = "pregrasp", "goal_in_collision", "pre-grasp pose"
                else:  # the earliest blocked line names the failure
                    k = int(np.searchsorted(ends[1:] - 1, at, side="right"))
                    for j in range(k):
                        sj = slice(int(ends[j]), int(ends[j + 1]))
                        cj, nj, _ = screen.clearance(poses[sj], cap, world.margin,
                                                     triples=tri.poses(sj.start, sj.stop))
                        if cj < world.margin:
                            k, near = j, nj
                            break
                    stage = ("approach", "lift", "retreat")[min(k, 2)]
                    reason, where = "in_collision", f"{stage} line"
                screened_out.append((var.label(), (stage, reason, f"gripper at the {where} hits {near}")))
                blocked = True
                break
            c = min(c, ci)
        if not blocked:
            passed.append((c, i, var))
    return passed


def ordered_variants(T_grasp, T_bw, profile: PlannerProfile, screen, world, screened_out: list[tuple[str, tuple]]):
    """Yield the grasp variants worth an IK, best first.

    Each variant is screened (gripper-only, exact distances) at its pre-grasp pose and along its approach /
    lift / retreat lines. One whose gripper comes closer than the margin is skipped and recorded in
    ``screened_out`` as (label, (stage, reason, detail)), like a failed attempt. Untilted variants (the
    given grasp and its rolls): one with ``ROOMY`` more room is yielded at once, tighter ones after the
    roomy ones, the roomiest first. Then the tilts, likewise, or, with ``approach_search``, the cone
    candidates ranked by clearance up to ``rank_cap`` (at most ``max_candidates`` of them).
    """
    search = profile.approach_search
    rolls = grasp_rolls(profile)
    untilted = grasp_variants(T_grasp, rolls, [], profile.max_jaw_vertical, profile.min_approach_dot)
    tilted = cone_variants(T_grasp, profile) if search is not None else [
        v for v in grasp_variants(T_grasp, rolls, list(profile.approach_tilts), profile.max_jaw_vertical,
                                  profile.min_approach_dot) if v.tilted]
    if screen is None:
        yield from untilted
        yield from tilted[: search.max_candidates] if search is not None else tilted
        return
    for g, group in enumerate((untilted, tilted)):
        if not group:
            continue
        ranked = g == 1 and search is not None
        cap = world.eff_margin + (search.rank_cap if ranked else ROOMY)
        if ranked and len(group) > PRESCREEN * search.max_candidates:
            group = _prescreen(group, T_bw, profile, screen, cap, PRESCREEN * search.max_candidates)
        passed = _screen_group(group, T_bw, profile, screen, world, cap, screened_out)
        if ranked:
            for _, _, var in sorted(passed, key=lambda t: (-t[0], t[1]))[: search.max_candidates]:
                yield var
            continue
        tight = []
        for c, i, var in passed:
            if c >= cap:
                yield var
            else:
                tight.append((-c, i, var))
        for _, _, var in sorted(tight, key=lambda t: (t[0], t[1])):
            yield var


__all__ = ["ConeVariant", "GraspVariant", "SCREEN_STEP", "cone_variants", "grasp_rolls", "ordered_variants"]
