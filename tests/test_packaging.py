"""A non-editable install holds every package: pyproject.toml's explicit package list
names each folder of the source tree that has an ``__init__.py`` (an editable install
would hide one that is missing)."""

from __future__ import annotations

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_package_folder_is_listed_in_pyproject() -> None:
    setup = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(setup["packages"])
    found: set[str] = set()
    for name, folder in setup["package-dir"].items():
        base = ROOT / folder
        for init in base.rglob("__init__.py"):
            rel = init.parent.relative_to(base)
            if any(part in setup["package-dir"].values() for part in rel.parts[:1]) \
                    and name == "renderconf":
                continue  # a top-level folder mapped in its own right
            found.add(".".join([name, *rel.parts]))
    assert found - listed == set(), f"packages missing from pyproject.toml: {found - listed}"
    assert listed - found == set(), f"listed packages without a folder: {listed - found}"


def test_every_case_and_model_file_is_package_data() -> None:
    """The case files and the model files they read (cases/models/, OBJ, PLY, glTF) match
    one of the ``renderconf.cases`` package-data globs, so a wheel holds them."""
    from fnmatch import fnmatch

    setup = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    globs = setup["package-data"]["renderconf.cases"]
    folder = ROOT / setup["package-dir"]["renderconf.cases"]
    wanted = [f for f in folder.rglob("*") if f.suffix in (".toml", ".obj", ".ply", ".gltf",
                                                            ".glb")]
    assert any(f.parent.name == "models" for f in wanted)
    missing = [str(f.relative_to(folder)) for f in wanted
               if not any(fnmatch(f.relative_to(folder).as_posix(), g) for g in globs)]
    assert missing == [], f"not package data of renderconf.cases: {missing}"
