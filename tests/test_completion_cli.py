"""The completion commands (train with checkpoints / resume, eval --json) and the benchmark."""

import argparse
import json

import numpy as np
import pytest
import torch

from uncle_exec.grasping.completion.bench import register_bench_completion, run_bench
from uncle_exec.grasping.completion.cli import register_completion


def _parser():
    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="command")
    register_completion(sub)
    bench = sub.add_parser("bench").add_subparsers(dest="bench")
    register_bench_completion(bench)
    return p


def _run(argv):
    args = _parser().parse_args(argv)
    return args.func(args)


TINY = "n_train: 24\nn_val: 4\nbatch_size: 4\ncheckpoint_every: 2\nval_every: 2\nloss_points: 256\nthreads: 1\n"


@pytest.fixture()
def tiny_config(tmp_path, monkeypatch):
    """Write a tiny training config (``TINY`` plus ``extra`` YAML lines) to ``tmp_path/name`` and return its path;
    the run's data cache lives in ``tmp_path``, and torch's thread count (training sets it) is restored afterwards."""
    monkeypatch.setenv("UNCLE_EXEC_CACHE", str(tmp_path / "cache"))
    threads = torch.get_num_threads()

    def write(extra: str = "", name: str = "tiny.yaml"):
        cfg = tmp_path / name
        cfg.write_text(TINY + extra)
        return cfg

    yield write
    torch.set_num_threads(threads)


def test_train_is_reproducible_and_resumable(tmp_path, tiny_config, capsys):
    cfg = tiny_config()
    assert _run(["completion", "train", "--config", str(cfg), "--steps", "4", "--out", str(tmp_path / "a"), "--json"]) == 0
    full = json.loads(capsys.readouterr().out)
    assert _run(["completion", "train", "--config", str(cfg), "--steps", "2", "--out", str(tmp_path / "b"), "--json"]) == 0
    capsys.readouterr()
    # continue b's run from its step-2 checkpoint up to 4 steps
    assert _run(["completion", "train", "--config", str(cfg), "--steps", "4", "--out", str(tmp_path / "b"),
                 "--resume", "--json"]) == 0
    resumed = json.loads(capsys.readouterr().out)
    assert full["steps"] == resumed["steps"] == 4
    wa = torch.load(tmp_path / "a" / "completion_pcn.pt", weights_only=True)["model"]
    wb = torch.load(tmp_path / "b" / "completion_pcn.pt", weights_only=True)["model"]
    for k in wa:
        torch.testing.assert_close(wa[k], wb[k], rtol=1e-5, atol=1e-6)
    assert full["val_cd_mm"] == pytest.approx(resumed["val_cd_mm"], rel=1e-4)


def test_resume_without_checkpoint_is_a_user_error(tmp_path, tiny_config):
    from uncle_exec.errors import UserError

    cfg = tiny_config()
    with pytest.raises(UserError, match="no checkpoint"):
        _run(["completion", "train", "--config", str(cfg), "--out", str(tmp_path / "x"), "--resume"])
    bad = tmp_path / "bad.yaml"
    bad.write_text("stepz: 3\n")
    with pytest.raises(UserError, match="stepz"):
        _run(["completion", "train", "--config", str(bad)])


def test_eval_json_and_figure(tmp_path, capsys):
    fig = tmp_path / "eval.png"
    rel = tmp_path / "rel.png"
    assert _run(["completion", "eval", "-n", "3", "-k", "4", "--figure", str(fig), "--reliability", str(rel), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert fig.is_file() and fig.stat().st_size > 1000 and rel.is_file()
    cal = out["calibration"]
    assert cal["n"] == 15 and -1 <= cal["spearman"] <= 1 and cal["spearman_ci95"][0] <= cal["spearman_ci95"][1]
    assert out["mc_dropout"] > 0
    assert [lv["alpha"] for lv in out["levels"]] == [0.0, 0.1, 0.2, 0.3, 0.4]
    for lv in out["levels"]:
        assert lv["n"] == 3 and lv["cd_completion"] > 0 and lv["U_mean_m"] > 0
        assert lv["U_mean_norm"] == pytest.approx(lv["U_mean_m"] / 0.02)


def test_bench(capsys):
    r = run_bench(k=4, repeats=2)
    assert r["mc_median_s"] > 0 and r["det_median_s"] > 0 and r["n_points"] > 0
    assert _run(["bench", "completion", "-k", "3", "--repeats", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["k"] == 3 and np.isfinite(out["mc_median_s"])


def test_calibrate_and_deltas_commands(tmp_path, capsys):
    import shutil

    from uncle_exec.grasping.completion.model import DEFAULT_WEIGHTS, CompletionModel

    w = tmp_path / "w.pt"
    shutil.copyfile(DEFAULT_WEIGHTS, w)
    assert _run(["completion", "calibrate", "--weights", str(w), "--rates", "0.1,0.3", "-n", "3", "-k", "4",
                 "--write", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["chosen_rate"] in (0.1, 0.3) and out["written"] and len(out["candidates"]) == 2
    assert CompletionModel.load(w).mc_rate == out["chosen_rate"]  # stored with the weights
    assert _run(["completion", "deltas", "--weights", str(w), "-n", "2", "-k", "4", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["delta_global"] > 0 and d["delta_local"] > 0 and d["mc_dropout"] == out["chosen_rate"]


def test_plateau_rule_on_hand_made_curves():
    from uncle_exec.grasping.completion.train import TrainConfig, plateaued

    cfg = TrainConfig(plateau_min_step=1000, plateau_evals=3, plateau_rel=0.01)
    curve = lambda vals: [{"step": 250 * (i + 1), "val_cd_mm": v} for i, v in enumerate(vals)]  # noqa: E731
    flat = curve([2.0, 1.5, 1.30, 1.30, 1.295, 1.29])  # best 1.29 vs 1.30 before: 0.8 % better
    assert plateaued(flat, cfg)
    assert not plateaued(curve([2.0, 1.5, 1.30, 1.30, 1.295, 1.28]), cfg)  # 1.5 % better: keeps going
    assert not plateaued(flat[:3], cfg)  # before plateau_min_step
    assert not plateaued(curve([1.3, 1.3, 1.3, 1.3]), TrainConfig(plateau_min_step=1000, plateau_evals=4))  # nothing before


def test_train_stops_on_a_plateau_and_a_resume_stays_stopped(tmp_path, tiny_config, capsys):
    # a 99 % improvement per validation is never reached: the run stops at the second validation (step 4)
    cfg = tiny_config("plateau_min_step: 2\nplateau_evals: 1\nplateau_rel: 0.99\n", name="plateau.yaml")
    assert _run(["completion", "train", "--config", str(cfg), "--steps", "10", "--out", str(tmp_path / "p"), "--json"]) == 0
    first = json.loads(capsys.readouterr().out)
    assert _run(["completion", "train", "--config", str(cfg), "--steps", "10", "--out", str(tmp_path / "p"),
                 "--resume", "--json"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert first["steps"] == again["steps"] == 4
    meta = torch.load(tmp_path / "p" / "completion_pcn.pt", weights_only=True)["meta"]
    assert meta["stopped"] == "plateau" and [h["step"] for h in meta["history"]] == [2, 4]


def test_warm_start_records_its_init_and_resumes(tmp_path, tiny_config, capsys):
    import hashlib

    from uncle_exec.errors import UserError

    cfg = tiny_config()
    assert _run(["completion", "train", "--config", str(cfg), "--steps", "2", "--out", str(tmp_path / "a"), "--json"]) == 0
    init = tmp_path / "a" / "completion_pcn.pt"
    w = ["completion", "train", "--config", str(cfg), "--init", str(init), "--out", str(tmp_path / "w"), "--json"]
    assert _run(w + ["--steps", "2"]) == 0
    assert _run(w + ["--steps", "4", "--resume"]) == 0  # the resumed run keeps its init (same config)
    capsys.readouterr()
    with pytest.raises(UserError, match="not found"):
        _run(["completion", "train", "--config", str(cfg), "--init", str(tmp_path / "none.pt"), "--out", str(tmp_path / "x")])
    other = tiny_config("net: {feat: 64, hidden: 64, n_coarse: 16, grid: 4, n_input: 128}\n", name="other.yaml")
    with pytest.raises(UserError, match="another network"):
        _run(["completion", "train", "--config", str(other), "--init", str(init), "--out", str(tmp_path / "y")])
    meta = torch.load(tmp_path / "w" / "completion_pcn.pt", weights_only=True)["meta"]
    assert meta["steps"] == 4
    assert meta["train_config"]["init_sha256"] == hashlib.sha256(init.read_bytes()).hexdigest()
