"""Where a run's cases come from, with few git processes: whether the cases folder is a
checkout of renderconf is asked once per folder, its commit and changes in one ``git
status`` per run — and the answers are git's own (``rev-parse HEAD``, ``status
--porcelain``), also after a commit and an edit between two runs."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from renderconf import __version__
from renderconf.running import runner


def git(folder: Path, *args: str) -> str:
    return subprocess.run(["git", "-C", str(folder), "-c", "user.name=t", "-c",
                           "user.email=t@example.org", *args], check=True,
                          capture_output=True, text=True, timeout=60).stdout.strip()


def checkout(folder: Path, commit: bool = True) -> Path:
    """A git repository of a project named renderconf with one case file; its cases/."""
    cases = folder / "cases"
    cases.mkdir(parents=True)
    (cases / "one.toml").write_text("# a case\n")
    (folder / "pyproject.toml").write_text('[project]\nname = "renderconf"\n')
    git(folder, "init", "-q")
    if commit:
        git(folder, "add", ".")
        git(folder, "commit", "-q", "-m", "first")
    return cases


def test_one_git_process_a_run_and_gits_answers(tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    cases = checkout(tmp_path)
    calls: list[tuple[str, ...]] = []
    real = runner._git

    def counted(root: Path, *args: str) -> str:
        calls.append(args)
        return real(root, *args)

    monkeypatch.setattr(runner, "_git", counted)
    first = runner.cases_provenance(cases)
    assert first == {"cases_git": {"commit": git(tmp_path, "rev-parse", "HEAD"),
                                   "dirty": "no"}}
    assert len(calls) == 2  # is it a checkout (once), then its state
    (cases / "two.toml").write_text("# another\n")
    git(tmp_path, "add", ".")
    git(tmp_path, "commit", "-q", "-m", "second")
    (cases / "one.toml").write_text("# changed\n")
    assert git(tmp_path, "status", "--porcelain", "--", "cases") != ""
    second = runner.cases_provenance(cases)
    assert second == {"cases_git": {"commit": git(tmp_path, "rev-parse", "HEAD"),
                                    "dirty": "yes"}}
    assert second["cases_git"]["commit"] != first["cases_git"]["commit"]
    assert len(calls) == 3


def test_a_checkout_without_a_commit_reports_the_version(tmp_path: Path) -> None:
    cases = checkout(tmp_path, commit=False)
    assert runner.cases_provenance(cases) == {"renderconf_version": __version__}
