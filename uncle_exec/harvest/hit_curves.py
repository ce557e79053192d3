"""``uncle-exec bench hit-curves``: what a contact before the jaws close costs the target, from the physics.

One target and one truss-mate hang from one compliant truss (the ``clustered`` scene's plant, seed = first seed +
trial), the neighbour beside the target along the row. The grasp is the paper's centroid grasp on the target's true
centroid (approach frontal from the robot, tilted down by ``pitch``, jaws horizontal), planned with the ``naive``
profile (neighbouring fruit not modelled) and run by the harvest's own pick (transit, approach, close, lift,
retreat, place, release). The neighbour is hung so that the finger on its side passes it at a set **overlap**:
how far the neighbour's true surface reaches into the band the finger sweeps on its way in (TCP frame at the
grasp, before any motion: the points of the neighbour with ``|y| ≤`` half the pad width and ``z ≤`` the finger
tip; overlap = the finger's outer face ``w/2 + pad thickness`` minus the nearest such point along the jaw axis;
> 0: the finger must push the neighbour; ≤ 0: it passes clear). The overlap is set by the gap the layout leaves
between the two fruit (found in up to :data:`MAX_ITER` builds, since the fruit shapes and the settle move them);
a fruit pair that cannot give the overlap even touching (gap 0) keeps the largest it can, and the achieved
overlap is what each record reports.

Per trial, all from the simulated contact: whether the neighbour was touched before the jaws held the target
(:mod:`uncle_exec.harvest.hit_phase`), the target's displacement between planning and closing, the grasp offset at
closing (target centre in the TCP frame, x = jaw axis), whether both jaws held the target, slip, mis-capture,
detachment, in the basket, the paper's criterion and the secure lift (the criterion without its collision clause).
Rates with Wilson 95 % intervals; the same seeds at every overlap (a paired design: the same fruit pair, moved).
World frame, m; reported in mm.
"""

from __future__ import annotations

import argparse
import platform
import time
from contextlib import contextmanager
from dataclasses import replace

import numpy as np

from ..console import emit, progress
from ..errors import UserError

OVERLAPS_MM = (-5.0, 0.0, 2.0, 4.0, 6.0, 8.0, 10.0)
PAD_THICKNESS = 0.008  # m, finger pad along the jaw axis (urdf/harvest_gripper_w40.urdf, w60 the same)
PAD_HALF_WIDTH = 0.010  # m, half the 20 mm pad width (TCP y)
TIP_AHEAD = 0.015  # m, finger tips ahead of the TCP along the approach (z)
MAX_ITER = 4  # layout builds to reach the overlap
TOLERANCE = 0.0005  # m: an overlap this close to the set one is reached
START_GAP = 0.010  # m, first gap tried
START_LATERAL = 0.040  # m, first lateral offset tried for a neighbour in front


def finger_overlap(world, target: int, neighbour: int, T_grasp: np.ndarray, open_width: float,
                   n_points: int = 3000) -> tuple[float, int]:
    """Overlap [m] of ``neighbour``'s true surface with the swept band of the finger on its side (module
    docstring), for jaws ``open_width`` [m] wide at grasp pose ``T_grasp`` (4, 4, world); and that side (±1 along
    the TCP x axis). −inf when no point of the neighbour lies in the band's height and reach."""
    from ..geometry import invert_pose

    pts = world.gt_surface_points(neighbour, n_points, np.random.default_rng(neighbour))
    local = (invert_pose(T_grasp) @ np.c_[pts, np.ones(len(pts))].T).T[:, :3]
    side = 1 if float(np.mean(local[:, 0])) >= 0.0 else -1
    band = (np.abs(local[:, 1]) <= PAD_HALF_WIDTH) & (local[:, 2] <= TIP_AHEAD) & (side * local[:, 0] > 0.0)
    if not band.any():
        return float("-inf"), side
    return float(open_width / 2.0 + PAD_THICKNESS - np.min(side * local[band, 0])), side


STEMS = ("scenario", "soft", "stiff")
"""``--stems``: the scenario's stem ranges, or every stem at the soft (lower) or stiff (upper) end of each stated range
(modulus, peduncle and truss diameter). No measured strawberry peduncle stiffness exists (PLANT_FACTS.md), so the
ends of the ranges are the sensitivity to report."""


def _scenario(base: str, gap: float, gripper: str, stems: str = "scenario"):
    from ..world import load_scenario

    sc = load_scenario(base)
    sc.fruit = sc.fruit.model_copy(update={"count": 2, "clusters": 1, "gap": (gap, gap), "y_span": 0.02})
    sc.plants = sc.plants.model_copy(update={"count": 1})
    if stems != "scenario":
        end = 0 if stems == "soft" else 1
        st = sc.stems
        sc.stems = st.model_copy(update={k: (getattr(st, k)[end],) * 2
                                         for k in ("modulus", "peduncle_diameter", "truss_diameter")})
    sc.robot.gripper = gripper
    return sc


def _grasp(world, pitch: float, profile):
    """The centred grasp on fruit 0 and the jaw opening the planner will approach with."""
    from ..planning.world_scene import centroid_grasp, fruit_centre

    width = min(world.robot.gripper_max_width, 2.0 * world.fruits[0].shape.max_radius)
    g = centroid_grasp(fruit_centre(world, 0), world.T_world_base, width=width, pitch=pitch)
    return g, min(world.robot.gripper_max_width, width + float(profile.pregrasp_opening))


@contextmanager
def _neighbour_at(depth: float, lateral: float):
    """While building: hang fruit 1 ``depth`` [m] nearer the robot than fruit 0 (−x; the robot faces the gutter
    along +x) and ``lateral`` [m] beside it along y (calyx to calyx, on the side the layout chose), at the height the
    layout gave it. The layout's own rules hang truss-mates side by side at one depth; this places a neighbour in
    front, partly across the target's way in."""
    from ..world import scene

    original = scene.place_fruit

    def place(sc, shapes, rng, cam):
        pl = original(sc, shapes, rng, cam)
        T0, T1 = pl[0].T_world_fruit, pl[1].T_world_fruit.copy()
        side = 1.0 if T1[1, 3] >= T0[1, 3] else -1.0
        T1[0, 3], T1[1, 3] = T0[0, 3] - depth, T0[1, 3] + side * lateral
        pl[1] = replace(pl[1], T_world_fruit=T1)
        return pl

    scene.place_fruit = place
    try:
        yield
    finally:
        scene.place_fruit = original


def _build(base: str, seed: int, overlap: float, gripper: str, pitch: float, profile, stems: str = "scenario",
           depth: float = 0.0):
    """The world whose neighbour (fruit 1) meets the finger at ``overlap`` [m], or as near as the fruit allow
    without touching through each other. Side by side (``depth`` 0) the layout's gap is varied; with the
    neighbour ``depth`` in front, its lateral offset."""
    from ..world import World

    param, lo, tried = (START_GAP, 0.0, []) if depth <= 0.0 else (START_LATERAL, 0.0, [])

    def make(v):
        sc = _scenario(base, v if depth <= 0.0 else START_GAP, gripper, stems)
        if depth <= 0.0:
            return World.build(sc, seed=seed)
        with _neighbour_at(depth, v):
            return World.build(sc, seed=seed)

    for i in range(MAX_ITER + 1):
        world = make(param)
        world.settle(1.0)
        if depth > 0.0 and i == 0:  # the fruit may not pass through each other: centre distance ≥ both radii + 1 mm
            r = world.fruits[0].shape.max_radius + world.fruits[1].shape.max_radius + 0.001
            lo = float(np.sqrt(max(0.0, r * r - depth * depth)))
        g, open_w = _grasp(world, pitch, profile)
        ov, side = finger_overlap(world, 0, 1, g.pose, open_w)
        tried.append((param, ov))
        nxt = max(lo, param + (ov - overlap))
        done = abs(ov - overlap) <= TOLERANCE or not np.isfinite(ov) or (param == lo and nxt == lo)
        if done or i == MAX_ITER:
            return world, g, param, ov, side, tried
        world.close()
        param = nxt
    raise AssertionError("unreachable")  # pragma: no cover


def hit_trial(base: str, seed: int, overlap_m: float, gripper: str = "w40", pitch: float = 0.35,
              profile: str = "naive", stems: str = "scenario", depth: float = 0.0) -> dict:
    """One naive centroid pick of the target past its neighbour at ``overlap_m``; the outcome record."""
    from ..planning import load_profile
    from .hit_phase import secure_lift
    from .loop import FruitRecord, Harvester, HarvestSettings

    prof = load_profile(profile)
    world, g, gap, ov, side, tried = _build(base, seed, overlap_m, gripper, pitch, prof, stems, depth)
    try:
        fr = world.fruits
        surface_gap = _surface_gap(world)
        h = Harvester(world, HarvestSettings(method="centroid-completed", profile=profile, max_passes=1, max_grasps=1),
                      np.random.default_rng(seed), neighbour_clouds="truth")
        rec = FruitRecord(fruit_id=0, pass_index=0, order=0, outcome="failed", reason="", attempted=True)
        h._execute_pick(0, [g], {}, rec, {})
        planned = rec.plan.get("status") == "ok"
        before = [x for x in rec.hit_log if x["before_close"]]
        moved = {m["fruit_id"]: m for m in rec.execution.get("measured_contacts", [])}.get(1, {})
        out = {"seed": seed, "overlap_set_mm": 1e3 * overlap_m, "overlap_mm": 1e3 * ov, "side": side,
               "depth_mm": 1e3 * depth, ("lateral_mm" if depth > 0 else "gap_layout_mm"): 1e3 * gap, "surface_gap_mm": 1e3 * surface_gap, "builds": len(tried),
               "target_width_mm": 2e3 * fr[0].shape.max_radius, "neighbour_width_mm": 2e3 * fr[1].shape.max_radius,
               "break_force_n": fr[0].break_force, "gripper": gripper, "stems": stems, "planned": planned, "outcome": rec.outcome,
               "reason": rec.reason, "grasp_roll_changed": bool(rec.plan.get("grasp_roll_changed", False)),
               "hit_before_close": bool(before), "hit_any": bool(rec.obstacle_hits),
               "hit_phases": rec.hit_phases, "peak_force_before_close_n": max((x["peak_force_n"] for x in before), default=0.0),
               "target_displacement_mm": rec.target_displacement_mm, "grasp_offset_mm": rec.grasp_offset_mm,
               "grip": rec.execution.get("grip"), "held": rec.execution.get("hold_t_s") is not None,
               "neighbour_push_mm": 1e3 * float(moved.get("displacement_push_m", 0.0)),
               "slip": bool(rec.slip), "slip_max_mm": rec.execution.get("slip_max_mm"),
               "mis_capture": list(rec.mis_capture), "detached": bool(rec.detached), "in_basket": bool(rec.in_basket),
               "paper_success": bool(rec.paper_success), "knocked_off": list(rec.knocked_off),
               "neighbour_damage": list(rec.neighbour_damage), "events": dict(rec.events)}
        out["secure"] = secure_lift(out)
        return out
    finally:
        world.close()


def _surface_gap(world) -> float:
    """Horizontal gap [m] between the two fruit's widest sections now (centre distance in xy minus both radii)."""
    from ..planning.world_scene import fruit_centre

    d = fruit_centre(world, 0)[:2] - fruit_centre(world, 1)[:2]
    return float(np.linalg.norm(d) - world.fruits[0].shape.max_radius - world.fruits[1].shape.max_radius)


RATE_KEYS = ("hit_before_close", "held", "mis_capture", "slip", "detached", "in_basket", "secure", "paper_success")


def summarise(rows: list[dict]) -> dict:
    """Rates (Wilson 95 %) and medians over the executed picks of one overlap (``planned``: the share of trials whose
    pick could be planned; the naive planner still keeps clear of stems, a neighbour's peduncle among them)."""
    from .compare import wilson

    k_plan = sum(1 for r in rows if r.get("planned", True))
    lo, hi = wilson(k_plan, len(rows))
    out: dict = {"trials": len(rows), "planned": {"k": k_plan, "rate": k_plan / len(rows) if rows else float("nan"),
                                                  "ci95": [lo, hi]}}
    rows = [r for r in rows if r.get("planned", True)]
    n = len(rows)
    out["n"] = n
    for key in RATE_KEYS:
        k = sum(1 for r in rows if r[key])
        lo, hi = wilson(k, n)
        out[key] = {"k": k, "rate": k / n if n else float("nan"), "ci95": [lo, hi]}

    def med(vals):
        v = [float(x) for x in vals if x is not None]
        return float(np.median(v)) if v else None

    out["overlap_mm_median"] = med(r["overlap_mm"] for r in rows)
    out["surface_gap_mm_median"] = med(r["surface_gap_mm"] for r in rows)
    out["target_displacement_mm_median"] = med(r["target_displacement_mm"] for r in rows)
    out["target_displacement_mm_max"] = max((r["target_displacement_mm"] or 0.0 for r in rows), default=None)
    out["offset_x_mm_median"] = med(abs(r["grasp_offset_mm"][0]) for r in rows if r.get("grasp_offset_mm"))
    out["neighbour_push_mm_median"] = med(r["neighbour_push_mm"] for r in rows)
    out["peak_force_before_close_n_median"] = med(r["peak_force_before_close_n"] for r in rows if r["hit_before_close"])
    return out


def register_bench(bench_sub) -> None:
    p = bench_sub.add_parser("hit-curves", help="what a neighbour touched before the jaws close costs the target "
                             "(one truss-mate at a set finger overlap, naive centroid pick)")
    p.add_argument("--scenario", default="clustered", help="scene whose plant, fruit and camera are used")
    p.add_argument("--trials", type=int, default=10, help="fruit pairs (seeds) per overlap")
    p.add_argument("--seed", type=int, default=4000)
    p.add_argument("--gripper", choices=("w40", "w60"), default="w40")
    p.add_argument("--pitch", type=float, default=0.35, help="approach tilted down by this [rad]")
    p.add_argument("--overlaps", type=float, nargs="+", default=list(OVERLAPS_MM),
                   help="finger overlap with the neighbour [mm] (≤ 0: passes clear)")
    p.add_argument("--profile", default="naive", help="planner profile (naive: neighbours not modelled)")
    p.add_argument("--depth", type=float, default=0.0,
                   help="hang the neighbour this much nearer the robot than the target [mm] (0: side by side, the "
                        "layout's truss-mates)")
    p.add_argument("--stems", choices=STEMS, default="scenario",
                   help="stem stiffness: the scenario's ranges, or all stems at the soft / stiff end of them")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_hit_curves)


def cmd_hit_curves(args: argparse.Namespace) -> int:
    if args.trials < 1:
        raise UserError("--trials must be at least 1")
    if any(not (-30.0 <= o <= 30.0) for o in args.overlaps):
        raise UserError("--overlaps must lie in -30 … 30 mm")
    if not 0.0 <= args.depth <= 60.0:
        raise UserError("--depth must lie in 0 … 60 mm")
    from ..planning import load_profile
    from ..world import load_scenario

    try:
        load_profile(args.profile)
        load_scenario(args.scenario)
    except Exception as exc:  # ConfigError / UserError with the file and key
        raise UserError(str(exc)) from None
    t0 = time.perf_counter()
    jobs = [(o, args.seed + i) for o in args.overlaps for i in range(args.trials)]
    records = []
    for o, seed in progress(jobs, "hit curves", enabled=not args.json):
        try:
            records.append(hit_trial(args.scenario, seed, o / 1e3, args.gripper, args.pitch, args.profile, args.stems, args.depth / 1e3))
        except UserError as exc:  # a pair that cannot be hung: recorded, not fatal
            records.append({"seed": seed, "overlap_set_mm": o, "error": str(exc)})
    ok = [r for r in records if "error" not in r]
    curve = [{"overlap_set_mm": o, **summarise([r for r in ok if r["overlap_set_mm"] == o])} for o in args.overlaps]
    pooled = {"hit_before_close": summarise([r for r in ok if r["hit_before_close"] and r["planned"]]),
              "no_hit_before_close": summarise([r for r in ok if not r["hit_before_close"] and r["planned"]])}  # executed
    result = {"machine": f"{platform.machine()} {platform.processor() or ''}".strip(), "scenario": args.scenario,
              "gripper": args.gripper, "pitch": args.pitch, "profile": args.profile, "stems": args.stems, "depth_mm": args.depth, "trials": args.trials,
              "first_seed": args.seed, "wall_s": time.perf_counter() - t0, "curve": curve, "pooled": pooled,
              "records": records, "errors": [r for r in records if "error" in r]}

    def fmt(d):
        ok = d and "rate" in d and d["rate"] == d["rate"]  # NaN: no executed pick
        return f'{d["rate"]:.2f} [{d["ci95"][0]:.2f}, {d["ci95"][1]:.2f}] ({d["k"]})' if ok else "-"

    def num(v):
        return "-" if v is None else f"{v:.1f}"

    rows = [[c["overlap_set_mm"], num(c["overlap_mm_median"]), num(c["surface_gap_mm_median"]), f'{c["n"]}/{c["trials"]}',
             fmt(c["hit_before_close"]), num(c["target_displacement_mm_median"]), num(c["offset_x_mm_median"]),
             fmt(c["held"]), fmt(c["mis_capture"]), fmt(c["slip"]), fmt(c["in_basket"]), fmt(c["secure"]),
             fmt(c["paper_success"])] for c in curve]
    rows += [[f"pooled: {k.replace('_', ' ')}", num(v["overlap_mm_median"]), num(v["surface_gap_mm_median"]), f'{v["n"]}/{v["trials"]}',
              fmt(v["hit_before_close"]), num(v["target_displacement_mm_median"]), num(v["offset_x_mm_median"]),
              fmt(v["held"]), fmt(v["mis_capture"]), fmt(v["slip"]), fmt(v["in_basket"]), fmt(v["secure"]),
              fmt(v["paper_success"])] for k, v in pooled.items()]
    emit(result, args.json, f"hit curves: {args.scenario}, one truss-mate, gripper {args.gripper}, profile "
         f"{args.profile}, stems {args.stems}, neighbour {args.depth:g} mm in front (centroid grasp; Wilson 95 %)",
         ["overlap set mm", "overlap mm (median)", "gap mm (median)", "executed / trials", "hit before close", "target moved mm (median)",
          "|offset x| mm (median)", "both jaws held", "mis-capture", "slip", "in basket", "secure lift",
          "paper criterion"], rows)
    return 0
