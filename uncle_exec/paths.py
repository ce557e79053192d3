"""Locate the project's data folders (``urdf/``, ``planners/``, ``scenarios/``).

They live at the top of a checkout and are packed into the wheel as ``uncle_exec/_data/<name>``,
so both an editable checkout and an installed wheel find them.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

_PKG = Path(__file__).resolve().parent
DATA_NAMES = ("urdf", "planners", "scenarios")


@cache
def data_dir(name: str) -> Path:
    """Return the folder ``name`` (one of :data:`DATA_NAMES`).

    Raises:
        FileNotFoundError: neither the wheel copy nor the checkout copy exists.
    """
    if name not in DATA_NAMES:
        raise ValueError(f"unknown data folder {name!r}; expected one of {DATA_NAMES}")
    for candidate in (_PKG / "_data" / name, _PKG.parent / name):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(f"data folder {name!r} not found next to the package ({_PKG})")


def resolve_data_file(path: str | Path, folder: str, suffix: str = ".yaml") -> Path:
    """Resolve a user-given file: an existing path as is, else a name inside ``data_dir(folder)``.

    ``greenhouse``, ``greenhouse.yaml`` and ``scenarios/greenhouse.yaml`` all find the shipped scenario.
    """
    p = Path(path)
    if p.is_file():
        return p
    base = data_dir(folder)
    for cand in (base / p.name, base / (p.name + suffix)):
        if cand.is_file():
            return cand
    return p  # let the loader report "file not found" with the path the user gave


def cache_dir() -> Path:
    """A writable folder for generated files (composed URDFs, caches): ``~/.cache/uncle-exec``."""
    import os

    root = Path(os.environ.get("UNCLE_EXEC_CACHE", Path.home() / ".cache" / "uncle-exec"))
    root.mkdir(parents=True, exist_ok=True)
    return root
