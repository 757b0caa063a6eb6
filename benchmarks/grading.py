"""Grading throughput: N copies of the example renderer graded on the whole library.

Each copy is a command submission (``submission.toml`` from the ``minirast`` table of
examples/renderers/renderer.toml, the binary examples/renderers/build/minirast copied
in), graded with ``--jobs`` submissions at a time and the reference frames shared, as
``renderconf grade`` does. Prints submissions per minute and the time per submission
(the first submission also pays for rendering the references; the steady rate is
printed as well). Where minirast is not built (``make -C examples/renderers``), the
copies are shader submissions (examples/shaders/phong_per_fragment.*) on the moderngl
target instead, and the output says so.

With ``--variants`` the submissions are the example renderer and its variants with a known
mistake (examples/renderers/renderer.toml) in turn: a class whose failing submissions are
diagnosed, the mistaken references shared through the reference store as the correct
ones are.

    python benchmarks/grading.py [--copies 20] [--jobs 2] [--keep DIR] [--variants]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile
import time
import tomllib
from pathlib import Path
from typing import Any

from renderconf import grading
from renderconf.model.library import load_library

ROOT = Path(__file__).resolve().parents[1]
MINIRAST = ROOT / "examples" / "renderers" / "build" / "minirast"
RENDERER_TOML = ROOT / "examples" / "renderers" / "renderer.toml"
SHADERS = ROOT / "examples" / "shaders"


def _toml_value(value: object) -> str:
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(value)


def _submission_toml(name: str, table: dict[str, Any]) -> str:
    """A command submission's ``submission.toml`` for the renderer file's table of
    ``name``, its program beside it."""
    lines = [f'command = "{name} {{job}}"']
    lines += [f"{k} = {_toml_value(v)}" for k, v in table.items()
              if k not in ("command", "capabilities", "limits")]
    for section in ("capabilities", "limits"):
        if section in table:
            lines.append(f"[{section}]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in table[section].items()]
    return "\n".join(lines) + "\n"


def make_submissions(folder: Path, copies: int, variants: bool = False) -> str:
    """``copies`` submission folders; returns what they are. With ``variants``, the
    example renderer and each of its variants with a known mistake in turn (a class in
    which most submissions fail somewhere and are diagnosed)."""
    if MINIRAST.is_file() and os.access(MINIRAST, os.X_OK):
        tables = tomllib.loads(RENDERER_TOML.read_text())["renderers"]
        names = [n for n in tables if n.startswith("minirast")
                 and (MINIRAST.parent / n).is_file()] if variants else ["minirast"]
        for i in range(copies):
            name = names[i % len(names)]
            sub = folder / f"student{i:03d}"
            sub.mkdir(parents=True)
            shutil.copy2(MINIRAST.parent / name, sub / name)
            (sub / "submission.toml").write_text(_submission_toml(name, tables[name]))
        if variants:
            return (f"{copies} submissions, the example renderer and its {len(names) - 1} "
                    f"variants with a known mistake in turn ({', '.join(names)})")
        return f"{copies} copies of the example renderer ({MINIRAST.relative_to(ROOT)})"
    for i in range(copies):
        sub = folder / f"student{i:03d}"
        sub.mkdir(parents=True)
        for ext in ("vert", "frag"):
            shutil.copy2(SHADERS / f"phong_per_fragment.{ext}", sub / f"phong.{ext}")
        (sub / "submission.toml").write_text('shaders = ["phong.vert", "phong.frag"]\n')
    return (f"{copies} shader submissions (examples/shaders/phong_per_fragment.*) — "
            f"{MINIRAST.relative_to(ROOT)} is not built (make -C examples/renderers), so "
            "this is NOT the example renderer")


#: The goal (issue "Speed and scale", docs/grading.md "Throughput"): submissions a minute
#: of the example renderer on 2 cores.
GOAL_PER_MINUTE = 15.0


def _grade_once(subs: Path, out: Path, cache: Path, jobs: int, timeout: float
                ) -> tuple[float, list[tuple[float, grading.SubmissionScore]]]:
    """Grade every submission in ``subs`` into ``out`` with the reference store ``cache``;
    the total seconds and (seconds since the start, score) as each finished."""
    cases = load_library()
    rubric = grading.parse_rubric({"rubric": {"not_supported": "exclude"}})
    options = grading.GradeOptions(out=out, jobs=jobs, timeout_s=timeout,
                                   reference_cache=cache)
    done: list[tuple[float, grading.SubmissionScore]] = []
    t0 = time.perf_counter()

    def finished(score: grading.SubmissionScore) -> None:
        done.append((time.perf_counter() - t0, score))

    grading.grade_all(grading.find_submissions(subs), cases, [], rubric, options,
                      done=finished)
    return time.perf_counter() - t0, done


def _verdict(rate: float) -> str:
    return f"goal >= {GOAL_PER_MINUTE:g}: {'met' if rate >= GOAL_PER_MINUTE else 'NOT met'}"


def _report(label: str, total: float, done: list[tuple[float, grading.SubmissionScore]],
            jobs: int) -> None:
    """The rates of one grading, each beside the goal."""
    rate = 60 * len(done) / total
    per = [s.seconds for _, s in done]
    print(f"{label}: {total:.1f} s for {len(done)} submissions = {rate:.1f} submissions per "
          f"minute ({_verdict(rate)})")
    print(f"  time per submission (its own wall time, {jobs} at once): median "
          f"{statistics.median(per):.1f} s, min {min(per):.1f} s, max {max(per):.1f} s")
    if len(done) > jobs:
        # after the first batch every process has its references in memory: the steady rate
        t_first, rest = done[jobs - 1][0], len(done) - jobs
        steady = 60 * rest / (done[-1][0] - t_first)
        print(f"  steady rate (after the first {jobs}): {steady:.1f} submissions per "
              f"minute ({_verdict(steady)})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--copies", type=int, default=20)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--timeout", type=float, default=120.0)
    ap.add_argument("--keep", type=Path, help="write the submissions and grades here")
    ap.add_argument("--variants", action="store_true",
                    help="grade the example renderer and its variants with a known mistake "
                         "in turn (failing submissions, diagnosed), not copies of it")
    args = ap.parse_args()

    base = args.keep or Path(tempfile.mkdtemp(prefix="renderconf-bench-grading-"))
    subs, out, cache = base / "submissions", base / "grades", base / "reference-cache"
    for p in (subs, out, cache):
        if p.exists():
            shutil.rmtree(p)
    what = make_submissions(subs, args.copies, args.variants)
    print(f"graded: {what}")
    print(f"cases: {len(load_library())} (the whole library), --jobs {args.jobs} "
          f"({'processes' if args.jobs > 1 else 'this process'}), {os.cpu_count()} CPUs, "
          f"load {os.getloadavg()[0]:.1f}")
    total, done = _grade_once(subs, out, cache, args.jobs, args.timeout)
    first = done[0][1]
    print(f"a submission: {first.score:g} / {first.max_score:g} points; "
          + ", ".join(f"{n} {v}" for v, n in first.counts().items() if n))
    _report("cold (empty reference cache on disk)", total, done, args.jobs)
    total, done = _grade_once(subs, out, cache, args.jobs, args.timeout)
    _report("warm (reference cache on disk filled)", total, done, args.jobs)
    print(f"gradebook: {out / grading.GRADEBOOK}" if args.keep else
          f"outputs in {base} (temporary; --keep DIR to choose)")


if __name__ == "__main__":
    main()
