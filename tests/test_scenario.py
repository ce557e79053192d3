"""Scenario files: the shipped ones load, bad ones fail naming file, key and expectation; the scene CLI."""

import json

import numpy as np
import pytest

from uncle_exec.cli import main
from uncle_exec.errors import ConfigError
from uncle_exec.paths import data_dir
from uncle_exec.world.scenario import Scenario, load_scenario


def test_shipped_scenarios_load():
    g = load_scenario("greenhouse")
    assert g.fruit.count == 5 and g.camera.mount == "base"
    d = load_scenario(data_dir("scenarios") / "dense_cluster.yaml")
    assert d.fruit.gap[1] <= 0.01 and d.fruit.count > g.fruit.count
    assert isinstance(d, Scenario)


def _write(tmp_path, text):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    return path


def test_unknown_key_rejected(tmp_path):
    path = _write(tmp_path, "fruit:\n  count: 5\n  colour: red\n")
    with pytest.raises(ConfigError) as e:
        load_scenario(path)
    assert str(path) in str(e.value) and "unknown key 'fruit.colour'" in str(e.value)


def test_wrong_type_rejected(tmp_path):
    path = _write(tmp_path, "fruit:\n  count: many\n")
    with pytest.raises(ConfigError) as e:
        load_scenario(path)
    msg = str(e.value)
    assert str(path) in msg and "fruit.count" in msg and "integer" in msg and "'many'" in msg


def test_out_of_range_rejected(tmp_path):
    path = _write(tmp_path, "occlusion:\n  alpha: 0.9\n")
    with pytest.raises(ConfigError) as e:
        load_scenario(path)
    msg = str(e.value)
    assert str(path) in msg and "occlusion.alpha" in msg and "less than or equal to 0.4" in msg


def test_inconsistent_range_rejected(tmp_path):
    path = _write(tmp_path, "fruit:\n  gap: [0.05, 0.01]\n")
    with pytest.raises(ConfigError) as e:
        load_scenario(path)
    assert "fruit" in str(e.value) and "gap" in str(e.value) and "above upper bound" in str(e.value)


def test_missing_file_rejected(tmp_path):
    with pytest.raises(ConfigError) as e:
        load_scenario(tmp_path / "nope.yaml")
    assert "nope.yaml" in str(e.value) and "file not found" in str(e.value)


def test_cli_reports_bad_file_without_traceback(tmp_path, capsys):
    path = _write(tmp_path, "camera:\n  mount: ceiling\n")
    assert main(["scene", str(path)]) == 2
    err = capsys.readouterr().err
    assert "camera.mount" in err and "'base' or 'wrist'" in err and "Traceback" not in err


def test_cli_json_and_render(tmp_path, capsys):
    out = tmp_path / "scene.png"
    assert main(["scene", "greenhouse", "--seed", "4", "--render", str(out), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["seed"] == 4 and len(result["fruits"]) == 5
    assert all(f["visible_px"] > 200 and f["attached"] for f in result["fruits"])
    assert all(0.35 <= f["reach_m"] <= 0.6 and 15 <= f["mass_g"] <= 25 for f in result["fruits"])
    import matplotlib.image as mpimg

    img = mpimg.imread(out)
    assert img.shape[0] >= 400 and img.shape[1] >= 2 * 600  # two views side by side
    # the left half (robot camera) shows red fruit
    left = img[:, : img.shape[1] // 2, :3]
    red = (left[..., 0] > 0.5) & (left[..., 1] < 0.2) & (left[..., 2] < 0.2)
    assert red.sum() > 1000
    assert np.isfinite(result["build_seconds"]["total"])


def test_cli_gui_without_display_is_a_clear_error(monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["scene", "greenhouse", "--gui"]) == 2
    assert "display" in capsys.readouterr().err
