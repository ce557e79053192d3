"""Bad output folders, bad run options and failed runs, one table each: every row is a command, the exit code and
the words of its message, with no traceback; an output folder is checked before any work and nothing already
written is lost or overwritten.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
import yaml

from bad_input_cases import check, run_cli

PROBE = "uncle_exec.experiments.probe:probe_trial"


def _experiment(tmp_path: Path, **over) -> Path:
    d = dict(name="runs", scenario="greenhouse", methods=["m-a"], alphas=[0.0], trials=1, fruit_per_trial=3,
             trial_fn=PROBE, timeout_s=120)
    d.update(over)
    p = tmp_path / f"{d['name']}.yaml"
    p.write_text(yaml.safe_dump(d))
    return p


def _results(tmp_path: Path) -> Path:
    rec = {"key": "e/uncle-grasp/a0.00/t000", "status": "ok", "attempts": 1, "error": None,
           "trial": {"experiment": "e", "scenario": "greenhouse", "method": "uncle-grasp", "alpha": 0.0,
                     "trial_index": 0, "seed": 0, "fruit_per_trial": 1, "profile": "fruit_aware"},
           "result": {"records": [], "summary": {"n_fruit": 1, "n_attempted": 1, "n_success": 1}}}
    folder = tmp_path / "sweep"
    folder.mkdir()
    (folder / "results.jsonl").write_text(json.dumps(rec) + "\n")
    return folder


# The commands that write an output folder; each builds its argument list for an --out.
COMMANDS = {
    "harvest": lambda tmp, out: ["harvest", "greenhouse", "--out", out],
    "harvest-real-dry-run": lambda tmp, out: ["harvest", "greenhouse", "--camera", "sim", "--dry-run", "--out", out],
    "compare": lambda tmp, out: ["compare", "fruit-aware", "--trials", "1", "--out", out],
    "sweep": lambda tmp, out: ["sweep", _experiment(tmp), "--out", out, "--no-progress"],
    "capture": lambda tmp, out: ["capture", "--source", "sim:greenhouse", "--out", out],
    "report": lambda tmp, out: ["report", _results(tmp), "--out", out],
}


@pytest.fixture
def unwritable(tmp_path):
    """A folder this process cannot write into (a read-only mode, or /proc/sys for root)."""
    if os.geteuid() != 0:
        d = tmp_path / "ro"
        d.mkdir()
        d.chmod(0o555)
        yield d
        d.chmod(0o755)
    elif not os.access("/proc/sys", os.W_OK):
        yield Path("/proc/sys")
    else:  # pragma: no cover
        pytest.skip("no unwritable folder for this user")


def _out_is_a_file(tmp: Path, _ro: Path) -> tuple[Path, tuple[str, ...]]:
    f = tmp / "taken"
    f.write_text("someone's notes\n")
    return f, ("taken is a file, not a folder",)


def _out_below_a_file(tmp: Path, _ro: Path) -> tuple[Path, tuple[str, ...]]:
    f = tmp / "taken"
    f.write_text("someone's notes\n")
    return f / "sub", ("cannot be created", "taken is a file")


def _out_unwritable(_tmp: Path, ro: Path) -> tuple[Path, tuple[str, ...]]:
    return ro / "out", ("is not writable",)


OUTS = {"existing-file": _out_is_a_file, "below-a-file": _out_below_a_file, "read-only": _out_unwritable}


@pytest.mark.parametrize("out_kind", OUTS)
@pytest.mark.parametrize("command", COMMANDS)
def test_unusable_output_folder_is_refused_before_any_work(tmp_path, capsys, unwritable, command, out_kind):
    out, words = OUTS[out_kind](tmp_path, unwritable)
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    check(run_cli(COMMANDS[command](tmp_path, out), capsys), 2, ("output folder", *words))
    after = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file() and p in before}
    assert after == before


HOLDING = [
    # command, the file it accumulates, the flag that continues / replaces it, the words
    ("compare", "compare.jsonl", "--resume", "already holds results (compare.jsonl): pass --resume to continue it"),
    ("sweep", "results.jsonl", "--resume", "already holds results (results.jsonl): pass --resume to continue it"),
    ("capture", "index.json", "--overwrite", "already holds a recording (index.json): pass --overwrite to replace it"),
]


@pytest.mark.parametrize("command,name,flag,words", HOLDING, ids=[h[0] for h in HOLDING])
def test_a_folder_holding_results_is_not_overwritten(tmp_path, capsys, command, name, flag, words):
    out = tmp_path / "out"
    out.mkdir()
    held = out / name
    held.write_text("".join(json.dumps({"scenario": "clustered", "seed": 1000 + i, "clouds": "partial",
                                        "profile": "naive"}) + "\n" for i in range(8)))
    before = held.read_bytes()
    check(run_cli(COMMANDS[command](tmp_path, out), capsys), 2, (words,))
    assert held.read_bytes() == before and sorted(p.name for p in out.iterdir()) == [name]


# ------------------------------------------------------------------ options caught before the run
OPTIONS = [
    ("compare-workers-0", ["compare", "fruit-aware", "--workers", "0", "--out", "{out}"], ("--workers must be at least 1",)),
    ("compare-negative-workers", ["compare", "fruit-aware", "--workers", "-2", "--out", "{out}"],
     ("--workers must be at least 1",)),
    ("compare-negative-seed", ["compare", "fruit-aware", "--seed", "-1", "--out", "{out}"], ("--seed must be >= 0",)),
    ("compare-bad-scenario", ["compare", "fruit-aware", "--scenarios", "no_such_scene", "--out", "{out}"],
     ("no_such_scene", "not found")),
    ("harvest-negative-seed", ["harvest", "greenhouse", "--seed", "-1", "--out", "{out}"], ("--seed must be >= 0",)),
    ("grasp-negative-seed", ["grasp", "decide", "greenhouse", "--fruit", "0", "--seed", "-1", "--picture", "{out}"],
     ("--seed must be >= 0",)),
    ("time-parameterize-output-folder", ["time-parameterize", "{path}", "-o", "{tmp}"], ("is a folder",)),
]


@pytest.mark.parametrize("argv,words", [o[1:] for o in OPTIONS], ids=[o[0] for o in OPTIONS])
def test_bad_options_are_refused_before_the_run(tmp_path, capsys, argv, words):
    path = tmp_path / "p.json"
    path.write_text("[[0, 0, 0, 0, 0, 0], [0.1, 0, 0, 0, 0, 0]]")
    argv = [a.format(path=path, tmp=tmp_path, out=tmp_path / "o") for a in argv]
    check(run_cli(argv, capsys), 2, words)
    assert not (tmp_path / "o").exists()


def test_sweep_workers_0_is_refused(tmp_path, capsys):
    check(run_cli(["sweep", _experiment(tmp_path), "--workers", "0", "--out", tmp_path / "o"], capsys), 2,
          ("--workers must be at least 1",))


def test_workers_are_capped_at_the_cores(capsys):
    from uncle_exec.results_io import check_workers

    cores = len(os.sched_getaffinity(0))
    assert check_workers(cores) == cores and "capped" not in capsys.readouterr().err
    assert check_workers(cores + 50) == cores
    assert f"--workers {cores + 50} capped at {cores}" in " ".join(capsys.readouterr().err.split())


# ------------------------------------------------------------------ failed runs exit non-zero, with a summary line
@pytest.mark.parametrize("as_json", [False, True], ids=["table", "json"])
def test_a_sweep_whose_trials_fail_exits_1(tmp_path, capsys, as_json):
    exp = _experiment(tmp_path, methods=["probe-raise"], retries=0)
    argv = ["sweep", exp, "--out", tmp_path / "o", "--no-progress", "--workers", "999"] + (["--json"] if as_json else [])
    ran = run_cli(argv, capsys)
    check(ran, 1, ("capped at", "1 of 1 trial(s) failed after retries", "runs/probe-raise/a0.00/t000", "results.jsonl"))
    if as_json:
        assert json.loads(ran.out)["n_failed"] == 1  # stdout stays one JSON document
    rec = json.loads((tmp_path / "o" / "results.jsonl").read_text())
    assert rec["status"] == "error" and "probe failure" in rec["error"]


def test_a_sweep_that_succeeds_exits_0(tmp_path, capsys):
    check(run_cli(["sweep", _experiment(tmp_path), "--out", tmp_path / "o", "--no-progress"], capsys), 0, ("n_ok",))


def _fruit(fid: int, outcome: str, reason: str):
    from uncle_exec.harvest.loop import FruitRecord

    return FruitRecord(fruit_id=fid, pass_index=0, order=fid, outcome=outcome, reason=reason)


HARVEST_STATUS = [
    # records (outcome, reason), exit code, words on stderr
    ([("success", "fruit in the basket"), ("failed", "not detached (peduncle held)"), ("abstain", "LCB <= 0")], 0, ()),
    ([("failed", "error: ValueError: expected non-negative integer")] * 3, 1,
     ("3 of 3 fruit attempt(s) ended in an error", "fruit 0", "ValueError", "harvest.jsonl")),
    ([("success", "fruit in the basket"), ("failed", "error: RuntimeError: physics fault")], 1,
     ("1 of 2 fruit attempt(s) ended in an error", "fruit 1", "RuntimeError")),
]


@pytest.mark.parametrize("records,code,words", HARVEST_STATUS, ids=["no-error", "all-errored", "one-errored"])
def test_harvest_exit_status(tmp_path, capsys, records, code, words):
    from uncle_exec.harvest.run_status import errored_status

    recs = [_fruit(i, o, r) for i, (o, r) in enumerate(records)]
    assert errored_status(recs, tmp_path) == code
    err = " ".join(capsys.readouterr().err.split())
    packed = "".join(err.split())  # the console may break a long path anywhere, even inside a word
    for w in words:
        assert "".join(w.split()) in packed, (w, err)
    assert (err == "") == (code == 0)


def test_compare_exit_status(tmp_path, capsys):
    from uncle_exec.harvest.run_status import compare_status

    ok = {"scenario": "clustered", "seed": 1000, "clouds": "partial", "profile": "naive"}
    log = tmp_path / "compare.jsonl"
    assert compare_status(tmp_path) == 0  # no log yet
    log.write_text(json.dumps(ok) + "\n")
    assert compare_status(tmp_path) == 0 and capsys.readouterr().err == ""
    log.write_text(json.dumps(ok) + "\n" + json.dumps(dict(ok, seed=1001, error="UserError: cannot hang 6 fruit")) + "\n")
    assert compare_status(tmp_path) == 1
    err = " ".join(capsys.readouterr().err.split())
    assert "1 trial(s) errored" in err and "seed 1001 partial + naive: UserError: cannot hang 6 fruit" in err


def test_real_harvest_stop_exits_1(tmp_path, capsys):
    from uncle_exec.harvest.run_status import real_status

    recs = [_fruit(0, "failed", "the operator did not confirm the first motion: nothing moved")]
    assert real_status(recs, {"stopped": None}, tmp_path, as_json=True) == 0
    assert real_status(recs, {"stopped": recs[0].reason}, tmp_path, as_json=True) == 1
    assert "stopped: the operator did not confirm" in capsys.readouterr().err


# ------------------------------------------------------------------ an abstention prints and draws like an attempt
ABSTENTIONS = [
    # on global uncertainty: the oracle's 3 cm noise gives U_global far above δ_global = 10 mm
    ("global-uncertainty", ["--fruit", "0", "--completion", "oracle", "--oracle-sigma", "0.03", "--alpha", "0.4"],
     ("abstain", "U_global", "delta_global")),
]


@pytest.mark.parametrize("extra,words", [a[1:] for a in ABSTENTIONS], ids=[a[0] for a in ABSTENTIONS])
def test_grasp_decide_abstention_prints_and_draws(tmp_path, capsys, extra, words):
    pic = tmp_path / "d.png"
    ran = run_cli(["grasp", "decide", "greenhouse", "--method", "uncle-grasp", *extra, "--picture", pic], capsys)
    check(ran, 0, words)
    assert pic.stat().st_size > 10_000  # clouds drawn, not an empty canvas


def test_plot_of_a_decision_without_clouds(tmp_path):
    from uncle_exec.grasping.decision import _abstain
    from uncle_exec.grasping.plot import plot_decision

    d = _abstain(3, "uncle-grasp", "fruit not observed: hidden by a leaf", {})
    assert plot_decision(d, tmp_path / "a.png").stat().st_size > 5_000


# ------------------------------------------------------------------ the real process: exit status and stderr
PROCESS = [
    # argv (after `python -m uncle_exec.cli`), exit code, words
    (["harvest", "{bad}", "--out", "{tmp}/o"], 2, ("bad.yaml", "not UTF-8")),
    (["sweep", "{exp}", "--out", "{tmp}/s", "--no-progress", "--json"], 1, ("1 of 1 trial(s) failed after retries",)),
]


@pytest.mark.parametrize("argv,code,words", PROCESS, ids=["bad-file-exit-2", "failed-sweep-exit-1"])
def test_the_process_exit_status(tmp_path, argv, code, words):
    from bad_input_cases import run_subprocess

    (tmp_path / "bad.yaml").write_bytes(b"name: caf\xe9\n")
    exp = _experiment(tmp_path, methods=["probe-raise"], retries=0)
    argv = [a.format(bad=tmp_path / "bad.yaml", exp=exp, tmp=tmp_path) for a in argv]
    check(run_subprocess(argv, cwd=tmp_path), code, words)
