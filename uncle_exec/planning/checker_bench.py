"""Checks of the collision checker itself: its verdicts against a coal-only reference, and its speed.

The reference decides a configuration the slow, obvious way: outside the planning limits → colliding;
every moving collision primitive of the robot (and a held fruit, a sphere at the TCP) against every modelled
obstacle with coal at the world's effective margin (plus a hull's rounding radius), skipping what the context
lets touch; self-collision with ``pinocchio.computeCollisions`` at the world's resolution. The batched
checker must give the same answer for every state. Frames: robot base frame; m, rad.
"""

from __future__ import annotations

import time

import numpy as np

from .collision import CheckContext, CheckStats, CollisionWorld


def reference_flags(world: CollisionWorld, Q: np.ndarray, ctx: CheckContext) -> np.ndarray:
    """(N,) bool collision flags of ``Q`` (N, 6) by coal alone, one state and one primitive pair at a time."""
    import coal
    import pinocchio as pin

    geo, r = world.geo, world.robot
    moving = [g for g in range(len(geo.names)) if geo.joint[g] > 0]
    reqs = world._reqs
    gdata = pin.GeometryData(r.geom_model)
    for req in gdata.collisionRequests:
        req.security_margin = world.resolution
    out = np.zeros(len(Q), dtype=bool)
    for k, q in enumerate(np.asarray(Q, dtype=float)):
        if not _inside(world, q):
            out[k] = True
            continue
        F = world.kin.joint_frames(q[None])[0]
        hit = False
        for m, ob in enumerate(world.obstacles):
            name = world.names[m]
            if name in ctx.ignore_all_links:
                continue
            for g in moving:
                if geo.is_finger[g] and name in ctx.ignore:
                    continue
                T = F[geo.joint[g]] @ geo.placements[g]
                shape = r.geom_model.geometryObjects[g].geometry
                if coal.collide(shape, coal.Transform3s(T[:3, :3], T[:3, 3]), ob.shape, ob.transform, reqs[m],
                                coal.CollisionResult()):
                    hit = True
                    break
            if not hit and ctx.attached_radius is not None:
                T = F[6] @ world.tcp_in_j6
                hit = coal.collide(coal.Sphere(float(ctx.attached_radius)), coal.Transform3s(T[:3, :3], T[:3, 3]),
                                   ob.shape, ob.transform, reqs[m], coal.CollisionResult())
            if hit:
                break
        out[k] = hit or bool(pin.computeCollisions(r.pin_model, r.pin_data, r.geom_model, gdata, q, True))
    return out


def _inside(world: CollisionWorld, q: np.ndarray) -> bool:
    lim = world.limits
    return bool(np.all(q >= lim.lower - 1e-9) and np.all(q <= lim.upper + 1e-9))


def random_states(world: CollisionWorld, n: int, rng: np.random.Generator, around: np.ndarray | None = None,
                  spread: float = 0.6) -> np.ndarray:
    """(n, 6) configurations: half uniform within the planning limits, half normal about ``around`` (spread
    ``spread`` rad; where the planner works, close to the obstacles), clipped to the limits."""
    lim = world.limits
    half = n // 2
    U = rng.uniform(lim.lower, lim.upper, size=(half, 6))
    c = lim.clip(world.robot.q_ready) if around is None else np.asarray(around, dtype=float)
    N = np.clip(c + rng.normal(0.0, spread, size=(n - half, 6)), lim.lower, lim.upper)
    return np.concatenate([U, N])


def verdict_agreement(world: CollisionWorld, Q: np.ndarray, ctxs: list[CheckContext]) -> dict:
    """The batched checker against :func:`reference_flags` on ``Q`` (N, 6) in each context: counts per context
    and every disagreeing state's index."""
    out = {}
    for ctx in ctxs:
        got = world.check_states(Q, ctx)
        ref = reference_flags(world, Q, ctx)
        bad = np.nonzero(got != ref)[0]
        out[ctx.label] = {"states": int(len(Q)), "colliding": int(ref.sum()), "disagree": int(len(bad)),
                          "disagreeing_states": bad.tolist()[:20]}
    return out


def throughput(world: CollisionWorld, Q: np.ndarray, ctx: CheckContext, repeats: int = 5) -> dict:
    """States per second (wall and CPU) on ``Q`` of :meth:`CollisionWorld.check_states` (exact verdicts), of the
    compiled sphere-model screen alone (``screen``: FK, every link's spheres against every obstacle's distance
    bound and the self pairs' bounding spheres: each state found free or flagged for the exact test) and of the
    clearance bound (``sphere``: the same with distances kept, self pairs refined to their covering spheres)."""
    world.check_states(Q[:2], ctx)
    world.clearance(Q[:2], ctx)
    rates = {}
    for name, fn in (("exact", world.check_states), ("sphere", world.clearance),
                     ("screen", lambda Q, ctx: world._screen(np.ascontiguousarray(Q), ctx))):
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(repeats):
            fn(Q, ctx)
        rates[name] = (repeats * len(Q) / (time.perf_counter() - t0),
                       repeats * len(Q) / max(time.process_time() - c0, 1e-9))
    exact, sphere = rates["exact"][0], rates["sphere"][0]
    return {"exact_states_per_s": exact, "sphere_states_per_s": sphere, "exact_states_per_cpu_s": rates["exact"][1],
            "sphere_states_per_cpu_s": rates["sphere"][1], "screen_states_per_s": rates["screen"][0],
            "screen_states_per_cpu_s": rates["screen"][1], "states": int(len(Q)),
            "spheres": int(len(world.geo.spheres.radius)), "obstacles": int(len(world.obstacles))}


def scene_checks(world, scene, profile, n_states: int, seed: int) -> dict:
    """Verdicts (:func:`verdict_agreement`, ``n_states`` random states in the transit, approach and lift contexts)
    and :func:`throughput` of the collision world of the scene's first fruit (``world``: the simulated world,
    ``scene``: its :class:`~.pick.PlanningScene`)."""
    from .world_scene import fruit_centre
    from .worlds import _world_for

    f = world.fruits[0]
    w, target = _world_for(scene, profile, f.fruit_id, fruit_centre(world, f.fruit_id), f.shape.max_radius)
    held = (target,) if target else ()
    r = float(f.shape.max_radius)
    ctxs = [CheckContext(label="transit"), CheckContext(ignore=held, label="approach"),
            CheckContext(ignore_all_links=held, attached_radius=r, label="lift")]
    rng = np.random.default_rng(seed)
    Q = random_states(w, n_states, rng)
    return {"agreement": verdict_agreement(w, Q, ctxs),
            "throughput": throughput(w, random_states(w, 4096, rng), ctxs[0])}


TIMED = ("setup", "screening", "ik", "transit", "approach", "lift", "retreat", "contacts")
"""The stages ``plan_pick`` times itself (``PickPlan.timings``, each also as ``<stage>_cpu``)."""
STAGES = TIMED + ("other", "pick")


class StageTimes:
    """Time per planning stage over many queries (ms), wall and CPU: the stages ``plan_pick`` records
    (:data:`TIMED`: collision-world setup, grasp-variant screening and approach search, IK, the transit, the
    approach / lift / retreat lines, contact measurement), ``other`` what the query spent besides them, ``pick``
    the whole query. Timings without a ``screening`` entry (older records) count the remainder as screening."""

    def __init__(self):
        self.rows: list[dict[str, float]] = []
        self.cpu: list[dict[str, float]] = []
        self.methods: list[str | None] = []

    def add(self, timings: dict[str, float], wall: float, method: str | None, cpu: float = 0.0) -> None:
        """One query: its ``timings`` [s] (``PickPlan.timings`` / ``PlanFailure.timings``), wall time [s], the
        transit method (None for a failed query) and its CPU time [s]."""
        rest = "other" if "screening" in timings else "screening"
        for clock, total, out in (("", wall, self.rows), ("_cpu", cpu, self.cpu)):
            row = {k: float(timings.get(k + clock, 0.0)) for k in TIMED}
            row["pick"] = float(total)
            row[rest] = max(0.0, total - sum(row[k] for k in TIMED))
            row.setdefault("other", 0.0)
            out.append(row)
        self.methods.append(method)

    def summary(self) -> dict:
        """{"stages_ms": {stage: {median_ms, p95_ms, max_ms, mean_ms}} (wall), "stages_cpu_ms": the same in CPU
        time, "transit_ms_by_method": …}."""
        def stats(v):
            a = np.asarray(v, dtype=float) * 1000.0
            if len(a) == 0:
                return {"median_ms": 0.0, "p95_ms": 0.0, "max_ms": 0.0, "mean_ms": 0.0}
            return {"median_ms": float(np.median(a)), "p95_ms": float(np.percentile(a, 95)),
                    "max_ms": float(a.max()), "mean_ms": float(a.mean())}

        out = {"stages_ms": {k: stats([r[k] for r in self.rows]) for k in STAGES},
               "stages_cpu_ms": {k: stats([r[k] for r in self.cpu]) for k in STAGES}}
        out["stages_ms"]["pick_cpu"] = out["stages_cpu_ms"]["pick"]
        by: dict[str, list[float]] = {}
        for r, m in zip(self.rows, self.methods):
            if m is not None:
                by.setdefault(m, []).append(r["transit"])
        out["transit_ms_by_method"] = {m: {"queries": len(v), **stats(v)} for m, v in by.items()}
        return out


def plan_fingerprint(plan) -> dict:
    """What a pick query returned, to compare two versions of the planner on the same queries: a failure's stage,
    reason and detail, or a plan's transit method, neighbours, detach motion, finger width, planned contacts and a
    digest of every segment's joint path and the grasp pose (rounded to 1e-9 rad / m)."""
    import hashlib

    if not hasattr(plan, "segments"):
        return {"ok": False, "stage": plan.stage, "reason": plan.reason, "detail": plan.detail}
    h = hashlib.sha1()
    for seg in plan.segments:
        h.update(seg.name.encode())
        h.update(np.round(np.asarray(seg.q, dtype=float), 9).tobytes())
        h.update(repr(float(seg.speed_scale)).encode())
    h.update(np.round(np.asarray(plan.T_world_grasp, dtype=float), 9).tobytes())
    return {"ok": True, "method": plan.method, "neighbours": plan.neighbours, "detach": plan.detach,
            "finger_width": round(float(plan.finger_width), 9),
            "contacts": [[int(c.fruit_id), c.segment, round(float(c.displacement), 7)] for c in plan.contacts],
            "paths": h.hexdigest()}


def compare_fingerprints(got: dict, ref: dict) -> dict:
    """Queries (keys ``scenario/seed/profile/fruit/pitch``) in both ``got`` and ``ref`` ({key: fingerprint}):
    how many, how many identical, and the keys that differ (first 20) with both fingerprints."""
    both = sorted(set(got) & set(ref))
    bad = [k for k in both if got[k] != ref[k]]
    return {"compared": len(both), "identical": len(both) - len(bad), "differ": len(bad),
            "only_here": len(set(got) - set(ref)), "only_in_reference": len(set(ref) - set(got)),
            "differing": [{"query": k, "here": got[k], "reference": ref[k]} for k in bad[:20]]}


def forced_fallback(scene, profile, fruit_id: int, grasp, plan) -> dict:
    """The transit of a planned pick planned again, the default way (straight line, detours, OMPL: its CPU time)
    and with OMPL alone (no straight line, no detour: wall and CPU time [s], success, states checked, and whether
    the returned path passes :meth:`CollisionWorld.check_path`).

    ``scene``/``profile``/``grasp``: those of the ``plan_pick`` call; ``plan``: its :class:`~.pick.PickPlan`."""
    from .joint_planner import plan_joint_path
    from .worlds import _world_for

    T = np.asarray(getattr(grasp, "pose", grasp), dtype=float)
    w, _ = _world_for(scene, profile, fruit_id, T[:3, 3], float(grasp.width) / 2.0)
    ctx = CheckContext(label="transit")
    out = {}
    for key, straight in (("default", True), ("ompl", False)):
        st = CheckStats()
        t0, c0 = time.perf_counter(), time.process_time()
        res = plan_joint_path(w, np.asarray(scene.q_start, dtype=float), plan.q_pregrasp, ctx, profile.planner,
                              profile.time_budget, profile.simplify_time, profile.range, try_straight=straight,
                              seed=profile.seed, stats=st, via_samples=profile.via_samples)
        dt, dc = time.perf_counter() - t0, time.process_time() - c0
        out[key] = (res, dt, dc, st)
    res, dt, dc, st = out["ompl"]
    ok = res.path is not None
    return {"seconds": dt, "cpu_seconds": dc, "ok": ok, "states": st.states, "edges": st.edges,
            "default_cpu_seconds": out["default"][2], "default_method": out["default"][0].method,
            "rechecked_free": bool(ok and w.check_path(res.path, ctx))}
