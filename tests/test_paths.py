"""The data folders are found from a checkout (and, packed as uncle_exec/_data, from a wheel)."""

from uncle_exec.paths import data_dir, resolve_data_file


def test_data_folders_exist():
    for name in ("urdf", "planners", "scenarios"):
        assert data_dir(name).is_dir()


def test_resolve_data_file_by_bare_name(tmp_path):
    target = data_dir("scenarios") / "zz_probe.yaml"
    target.write_text("{}\n")
    try:
        assert resolve_data_file("zz_probe", "scenarios") == target
        assert resolve_data_file("zz_probe.yaml", "scenarios") == target
    finally:
        target.unlink()
    missing = tmp_path / "nope.yaml"
    assert resolve_data_file(missing, "scenarios") == missing
