"""CLI and benchmark of the decision layer, end to end (world → perception → decision → picture)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from uncle_exec.cli import main


def test_strategies_json(capsys):
    assert main(["grasp", "strategies", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in rows][-1] == "uncle-grasp" and len(rows) == 6


def test_decide_end_to_end_writes_picture(tmp_path, capsys):
    pic = tmp_path / "d.png"
    rc = main(["grasp", "decide", "greenhouse", "--fruit", "0", "--completion", "oracle", "--picture", str(pic), "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert pic.is_file() and pic.stat().st_size > 10_000
    assert out["method"] == "uncle-grasp" and len(out["eps_k"]) == 20
    assert out["attempt"] == (out["lcb"] > 0)
    if out["attempt"]:
        pose = np.array(out["grasp"]["pose"])
        assert np.allclose(pose[:3, :3].T @ pose[:3, :3], np.eye(3), atol=1e-9)


def test_decide_bad_fruit_and_method_are_user_errors(capsys):
    assert main(["grasp", "decide", "greenhouse", "--fruit", "999", "--completion", "oracle"]) == 2
    assert "--fruit" in capsys.readouterr().err
    assert main(["grasp", "decide", "greenhouse", "--fruit", "0", "--method", "magic", "--completion", "oracle"]) == 2
    assert "unknown grasp method" in capsys.readouterr().err


def test_bench_decide_small_json(capsys):
    assert main(["bench", "decide", "--repeats", "2", "--k", "3", "--m", "60", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["K"] == 3 and r["median_s"] > 0
    assert sum(r["stage_share"].values()) == pytest.approx(1.0, abs=0.1)
