"""A non-editable install holds every package: pyproject.toml's explicit package list
names each folder of the source tree that has an ``__init__.py`` (an editable install
would hide one that is missing)."""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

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


# --- pins and extras -------------------------------------------------------------------

def _project() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def _requirements(extra: str | None) -> dict[str, Requirement]:
    project = _project()
    listed = project["dependencies"] if extra is None else \
        project["optional-dependencies"][extra]
    return {canonicalize_name(r.name): r for r in map(Requirement, listed)}


def test_openexr_floor_has_the_file_api() -> None:
    """OpenEXR 3.2.4 lacks ``OpenEXR.File`` (renderconf.imageio writes EXR through it);
    3.3 is the first release with it: no allowed version may be older."""
    for extra in ("exr", "dev"):
        spec = _requirements(extra)["openexr"].specifier
        assert not spec.contains("3.2.4"), (extra, str(spec))
        assert spec.contains("3.3.0"), (extra, str(spec))


def test_jsonschema_is_a_dependency_of_the_public_validate_results() -> None:
    from renderconf import reports

    assert "validate_results" in reports.__all__
    assert "jsonschema" in _requirements(None)


def test_gl_and_pyrender_extras_resolve_together() -> None:
    """pyrender 0.1.45 requires PyOpenGL==3.1.0 (its own metadata on PyPI): the gl extra
    must admit that version, or ``pip install 'renderconf[gl,pyrender]'`` cannot resolve."""
    assert str(_requirements("pyrender")["pyrender"].specifier) == "==0.1.45"
    assert _requirements("gl")["pyopengl"].specifier.contains("3.1.0")
    assert _requirements("gl")["pyopengl"].specifier.contains("3.1.10")


@pytest.mark.parametrize(("installed", "warned"), [("3.1.0", True), ("3.1.9", True),
                                                    ("3.1.10", False), ("3.2.0a1", False)])
def test_an_old_pyopengl_is_named_at_doctor_time(monkeypatch: pytest.MonkeyPatch,
                                                  installed: str, warned: bool) -> None:
    """The reason an OpenGL target gives when unavailable names an old PyOpenGL and the
    fix (3.1.0, pyrender's pin, has no EGL device enumeration and no working OSMesa)."""
    import importlib.metadata

    from renderconf.adapters import gl_fixed_function
    from renderconf.adapters.gl import pyopengl_advice

    monkeypatch.setattr(importlib.metadata, "version", lambda name: installed)
    advice = pyopengl_advice()
    assert (f"PyOpenGL {installed} is installed" in advice) is warned
    assert ("pip install 'PyOpenGL==3.1.10'" in advice) is warned
    target = gl_fixed_function.FixedFunctionAdapter()

    def no_context() -> None:
        raise ImportError("No module named 'OpenGL.EGL.EXT.device_enumeration'")

    monkeypatch.setattr(target, "_ensure", no_context)
    ok, why = target.available()
    assert not ok and why.startswith("No module named") and why.endswith(advice)


def test_license_file_is_mit_and_declared() -> None:
    text = (ROOT / "LICENSE").read_text(encoding="utf-8")
    assert text.startswith("MIT License")
    assert "Copyright (c) 2026 the renderconf authors" in text
    assert "THE SOFTWARE IS PROVIDED \"AS IS\"" in text
    assert _project()["license"] == "MIT" and "LICENSE" in _project()["license-files"]


# --- the sdist -------------------------------------------------------------------------

#: what a clean clone lacks: caches and build outputs (.gitignore)
NOT_SOURCES = {".git", ".venv", "out", ".cache", "build", "dist", "__pycache__",
               ".pytest_cache", ".ruff_cache", ".hypothesis"}


def _not_sources(_folder: str, names: list[str]) -> set[str]:
    return {n for n in names if n in NOT_SOURCES or n.endswith((".egg-info", ".pyc"))}


def _sources(tree: Path, folder: str) -> set[str]:
    """Every file under ``tree/folder`` as a path relative to ``tree``, caches left out."""
    return {f.relative_to(tree).as_posix() for f in (tree / folder).rglob("*") if f.is_file()
            and not any(p in NOT_SOURCES or p.endswith(".egg-info") for p in
                        f.relative_to(tree).parts) and f.suffix != ".pyc"}


def _named_by_tests(tree: Path) -> set[str]:
    """Repository paths that test modules name as string constants (``REPO / "docs"``,
    ``"pyproject.toml"``): each must exist in the sdist too."""
    import ast

    top = {p.name for p in tree.iterdir()} - NOT_SOURCES
    named: set[str] = set()
    for module in (tree / "tests").glob("*.py"):
        for node in ast.walk(ast.parse(module.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and \
                    node.value.split("/")[0] in top and (tree / node.value).exists():
                named.add(Path(node.value).as_posix())  # "cases/" → "cases"
    return named


def _build_sdist(tmp_path: Path) -> tuple[Path, Path]:
    """A clean copy of the tree (a snapshot: others may edit the tree meanwhile) and its
    sdist, built offline by the installed setuptools (PEP 517 ``build_sdist``, no
    isolation) and unpacked: the two top folders."""
    import shutil
    import tarfile

    source, dist = tmp_path / "source", tmp_path / "dist"
    shutil.copytree(ROOT, source, ignore=_not_sources)
    dist.mkdir()
    script = "import sys; from setuptools import build_meta; " \
             "print(build_meta.build_sdist(sys.argv[1]))"
    done = subprocess.run([sys.executable, "-c", script, str(dist)], cwd=source,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    archive = dist / done.stdout.strip().splitlines()[-1]
    with tarfile.open(archive) as tar:
        tar.extractall(tmp_path / "unpacked", filter="data")
    return source, tmp_path / "unpacked" / archive.name.removesuffix(".tar.gz")


def _collect(folder: Path) -> subprocess.Popen[str]:
    """``pytest --collect-only -q`` in ``folder``, started (the console script, not
    ``python -m``, which would put the unpacked sources ahead of the installed package)."""
    pytest_exe = Path(sys.executable).with_name("pytest")
    return subprocess.Popen([str(pytest_exe), "--collect-only", "-q", "-p", "no:cacheprovider"],
                            cwd=folder, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)


def _collected(process: subprocess.Popen[str]) -> int:
    out, _ = process.communicate(timeout=300)
    found = re.search(r"^(\d+) tests? collected", out, re.MULTILINE)
    assert process.returncode == 0 and found, out[-3000:]
    return int(found.group(1))


def test_the_sdist_holds_the_tests_and_what_they_read_and_they_collect(
        tmp_path: Path) -> None:
    """The sdist has LICENSE, every file of tests/ (helpers, shaders, external programs),
    docs/, examples/, benchmarks/, cases/ (models too), the schemas and every path a test
    names; pytest collects as many tests in it as in the tree it was built from."""
    source, unpacked = _build_sdist(tmp_path)
    in_sdist = {f.relative_to(unpacked).as_posix() for f in unpacked.rglob("*")}
    wanted = {"LICENSE", "README.md", "Makefile", "pyproject.toml", *_named_by_tests(source)}
    for folder in ("tests", "docs", "examples", "benchmarks", "cases", "renderconf/schema"):
        wanted |= _sources(source, folder)
    assert sorted(wanted - in_sdist) == []
    here, there = _collect(source), _collect(unpacked)
    assert _collected(there) == _collected(here)


# --- run metadata ----------------------------------------------------------------------

def _git(folder: Path, *args: str) -> str:
    return subprocess.run(["git", "-C", str(folder), "-c", "user.name=t", "-c",
                           "user.email=t@example.org", *args], check=True,
                          capture_output=True, text=True, timeout=60).stdout.strip()


def _repository(folder: Path, project: str, cases: Path) -> str:
    """A fresh git repository at ``folder`` whose pyproject.toml names ``project``, with a
    case file in ``cases``; its HEAD commit."""
    cases.mkdir(parents=True)
    (cases / "one.toml").write_text("# a case\n")
    (folder / "pyproject.toml").write_text(f'[project]\nname = "{project}"\n')
    _git(folder, "init", "-q")
    _git(folder, "add", ".")
    _git(folder, "commit", "-q", "-m", "first")
    return _git(folder, "rev-parse", "HEAD")


def test_a_checkout_of_renderconf_reports_its_commit(tmp_path: Path) -> None:
    from renderconf.running.runner import cases_provenance

    head = _repository(tmp_path, "renderconf", tmp_path / "cases")
    assert cases_provenance(tmp_path / "cases") == {"cases_git": {"commit": head,
                                                                  "dirty": "no"}}
    (tmp_path / "cases" / "one.toml").write_text("# changed\n")
    assert cases_provenance(tmp_path / "cases")["cases_git"]["dirty"] == "yes"


@pytest.mark.parametrize("layout", ["copy-in-a-user-repo", "sdist-in-a-user-repo",
                                    "site-packages"])
def test_an_installed_copy_reports_the_version_not_the_users_repository(
        tmp_path: Path, layout: str) -> None:
    """A copy of the package inside someone else's repository (or a site-packages folder
    that happens to be one) never reports that repository's commit."""
    from renderconf import __version__
    from renderconf.running.runner import cases_provenance

    cases = {"copy-in-a-user-repo": tmp_path / "lib" / "renderconf" / "cases",
             "sdist-in-a-user-repo": tmp_path / "vendor" / "renderconf-0.1.0" / "cases",
             "site-packages": tmp_path / "site-packages" / "cases"}[layout]
    owner = tmp_path / "site-packages" if layout == "site-packages" else tmp_path
    owner.mkdir(exist_ok=True)
    _repository(owner, "renderconf" if layout == "site-packages" else "my-project", cases)
    if layout == "sdist-in-a-user-repo":
        (cases.parent / "pyproject.toml").write_text('[project]\nname = "renderconf"\n')
    assert cases_provenance(cases) == {"renderconf_version": __version__}


# --- numbers as numbers ----------------------------------------------------------------

def test_frame_meta_numbers_stay_numbers_in_target_info() -> None:
    from renderconf.running.runner import info_values

    info = info_values({"program_seconds": 0.412, "subpixel_bits": np.int64(8),
                        "scale": np.float32(0.5), "flag": True, "odd": float("nan"),
                        "renderer": "x", "nested": {"a": 1}})
    assert info == {"program_seconds": 0.412, "subpixel_bits": 8, "scale": 0.5,
                    "flag": "True", "odd": "nan", "renderer": "x", "nested": "{'a': 1}"}
    assert type(info["subpixel_bits"]) is int and type(info["scale"]) is float


def test_an_external_programs_seconds_are_a_number_in_results_json(tmp_path: Path) -> None:
    """A real run of the job-protocol test program: ``program_seconds`` is a JSON number,
    and the file still follows its schema (checked by jsonschema)."""
    import json
    import shlex

    from casebuild import make_case
    from conftest import SYSTEM_PYTHON

    from renderconf.reports import validate_results
    from renderconf.running import runner

    program = ROOT / "tests" / "external_programs" / "behave.py"
    case = make_case({"positions": [[2.0, -0.5, 0, 1], [3.0, -0.5, 0, 1], [2.5, 0.5, 0, 1]],
                      "colors": [[1, 0, 0]] * 3}, width=8, height=8,
                     checks=("coverage", "color"))
    command = shlex.join([SYSTEM_PYTHON, str(program), "clear", "{job}"])
    runner.run([case], runner.RunOptions(targets=["clear"], out=tmp_path / "out",
                                         target_options={"clear": {"command": command}},
                                         timeout_s=600))
    document = json.loads((tmp_path / "out" / "results.json").read_text(encoding="utf-8"))
    seconds = document["results"][0]["target_info"]["program_seconds"]
    assert isinstance(seconds, float) and seconds > 0
    validate_results(document)
