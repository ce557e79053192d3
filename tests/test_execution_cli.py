"""``uncle-exec time-parameterize`` and ``uncle-exec execute`` end to end."""

import json
import sys

import numpy as np
import pytest

from uncle_exec.cli import main
from uncle_exec.planning.trajectory import JointTrajectory

Q0 = [0.0, 1.5, -1.0, -0.5, 0.0, 0.0]
Q1 = [0.4, 1.2, -0.7, -0.2, 0.3, 0.5]


def _traj(tmp_path, dt, path=(Q0, Q1, Q0)):
    src = tmp_path / "path.json"
    src.write_text(json.dumps([list(q) for q in path]))
    out = tmp_path / f"traj_{dt:.5f}.json"
    assert main(["time-parameterize", str(src), "--dt", str(dt), "-o", str(out), "--json"]) == 0
    return out


def test_time_parameterize_writes_a_trajectory(tmp_path, capsys):
    out = _traj(tmp_path, 0.002)
    res = json.loads(capsys.readouterr().out)
    tr = JointTrajectory.from_json(out)
    assert res["samples"] == len(tr) and tr.dt == 0.002
    np.testing.assert_array_equal(tr.q[0], Q0)
    assert res["max_velocity"] <= 3.1415 + 1e-9


def test_z1_dry_run_and_missing_sdk(tmp_path, capsys, monkeypatch):
    out = _traj(tmp_path, 0.002)
    capsys.readouterr()
    assert main(["execute", str(out), "--backend", "z1", "--dry-run", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["ok"] and res["n_violations"] == 0 and res["commands"] == len(JointTrajectory.from_json(out))
    # a stream 3× too fast: refused in the dry run, with the violations listed
    tr = JointTrajectory.from_json(out)
    n = len(tr.q[::3])
    fast = JointTrajectory(tr.t[:n], tr.q[::3], tr.qd[::3] * 3, tr.qdd[::3] * 9, tr.dt)
    bad = tmp_path / "fast.json"
    fast.to_json(bad)
    assert main(["execute", str(bad), "--backend", "z1", "--dry-run", "--json"]) == 1
    res = json.loads(capsys.readouterr().out)
    assert not res["ok"] and res["n_violations"] > 0 and "velocity" in {v["kind"] for v in res["violations"]}
    # clamping instead: it runs, with clamps counted
    assert main(["execute", str(bad), "--backend", "z1", "--dry-run", "--on-violation", "clamp", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["clamped"] > 0
    # the real arm without z1_sdk: a clear message, exit 2
    monkeypatch.delitem(sys.modules, "unitree_arm_interface", raising=False)
    assert main(["execute", str(out), "--backend", "z1"]) == 2
    assert "z1_sdk" in capsys.readouterr().err


def test_sim_execute(tmp_path, capsys):
    out = _traj(tmp_path, 1 / 240)
    capsys.readouterr()
    assert main(["execute", str(out), "--backend", "sim", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["ok"] and res["max_tracking_error_rad"] <= 0.02 and res["tcp_error_m"] < 0.005


def test_bad_files_are_user_errors(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text('{"t": [0, 1]}')
    assert main(["execute", str(bad)]) == 2
    assert main(["execute", str(tmp_path / "missing.json")]) == 2
    src = tmp_path / "p.json"
    src.write_text(json.dumps([[9.0] * 6, [0.0] * 6]))
    assert main(["time-parameterize", str(src), "-o", str(tmp_path / "o.json")]) == 2
    err = capsys.readouterr().err
    assert "outside" in err and "not a joint trajectory" in err


@pytest.mark.parametrize("bench", ["trajectory", "sim"])
def test_benchmarks_run(bench, capsys):
    args = ["bench", bench, "--json", "--seeds", "1", "--max-picks", "1"] + (["--repeat", "1"] if bench == "trajectory" else [])
    assert main(args) == 0
    res = json.loads(capsys.readouterr().out)
    if bench == "trajectory":
        assert res["picks"] >= 1 and res["modes"]["phase@500Hz"]["median_ms"] > 0
    else:
        assert res["median_rtf"] > 0 and all(r["max_error_rad"] <= 0.02 for r in res["runs"])
