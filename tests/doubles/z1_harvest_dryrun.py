"""A whole harvest of a recording on the real-arm path, through the SDK and controller doubles.

Runs :func:`uncle_exec.real.cli.run_real_harvest` without ``--dry-run`` against the controller double
(started PASSIVE at home, as after power-on), so the full sequence runs in wall time — start-up, leaving
home, every pick and place, the holds while perceiving and planning and until the plant is still after each
pick, the return home — and summarises the packet log the controller double kept (:func:`z1_controller_double.summarise`).

    PYTHONPATH=$PWD .venv/bin/python tests/doubles/z1_harvest_dryrun.py greenhouse [--recording DIR] [--json]

Without ``--recording`` a 2-frame recording of the scenario is rendered first (simulator frames).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402


def run_through_double(scenario: str, recording: Path | None, out_dir: Path, method: str = "centroid-partial",
                       passes: int = 1) -> dict[str, Any]:
    """Harvest ``recording`` (rendered from ``scenario`` when None) on the doubles; return the summary."""
    import unitree_arm_interface as sdk
    import z1_controller_double as ctl

    from uncle_exec.real.cli import run_real_harvest
    from uncle_exec.real.harvest import RealHarvestSettings
    from uncle_exec.real.perception import record_sim_scene
    from uncle_exec.world import load_scenario

    sc = load_scenario(scenario)
    if recording is None:
        recording = record_sim_scene(sc, out_dir / "frames", frames=2)
    ctrl = sdk.start_controller()
    asked: list[str] = []
    settings = RealHarvestSettings(method=method, detector="sim", neighbour_clouds="partial", dry_run=False,
                                   max_passes=passes)
    t0 = time.monotonic()
    try:
        result, h = run_real_harvest(sc, f"recorded:{recording}", settings, out_dir / "run",
                                     confirm=lambda msg: asked.append(msg) or True)
        wall = time.monotonic() - t0
        log = ctl.summarise(ctrl, stream_windows=h.backend.stream_windows)
        arm = h.backend.arm
        calls = [r for r in arm.records if r.name != "backToStart"]
        streams = [s for r in result.records for s in (r.execution.get("streams") or {}).values()]
        return {
            "scenario": scenario, "method": method, "wall_s": wall, "confirmations": len(asked),
            "outcomes": [(r.fruit_id, r.outcome) for r in result.records], "streams": len(streams),
            "holds": [r.execution["settle"] for r in result.records if "settle" in r.execution],
            "transfers": [r.execution["transfer"] for r in result.records if "transfer" in r.execution],
            "streams_ok": sum(1 for s in streams if s["ok"]),
            "stream_commands": sum(int(s["n_commands"]) for s in streams) + 0,
            "max_tracking_error_rad": max((float(s["max_tracking_error"]) for s in streams), default=0.0),
            "robot_time_s": float(result.summary.robot_time_s), "stopped": result.config.get("stopped"),
            "longest_sdk_call_s": max(r.t_end - r.t for r in calls),
            "back_to_start_s": [round(r.t_end - r.t, 3) for r in arm.records if r.name == "backToStart"],
            "session": [(round(t - t0, 3), m) for t, m in h.backend.session.events],
            "packet_log": log,
        }
    finally:
        sdk.shutdown()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default="greenhouse")
    ap.add_argument("--recording", type=Path, default=None)
    ap.add_argument("--method", default="centroid-partial")
    ap.add_argument("--passes", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        s = run_through_double(args.scenario, args.recording, Path(tmp), args.method, args.passes)
    if args.json:
        print(json.dumps(s, indent=2, default=lambda o: o.tolist() if isinstance(o, np.ndarray) else str(o)))
        return 0
    pl = s.pop("packet_log")
    for k, v in {**s, **pl}.items():
        print(f"{k:36s} {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
