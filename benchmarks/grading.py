"""Grading throughput: N copies of the example renderer graded on the whole library.

Each copy is a command submission (``submission.toml`` from the ``minirast`` table of
examples/renderers/renderer.toml, the binary examples/renderers/build/minirast copied
in), graded with ``--jobs`` submissions at a time and the reference frames shared, as
``renderconf grade`` does. Prints submissions per minute and the time per submission
(the first submission also pays for rendering the references; the steady rate is
printed as well). Where minirast is not built (``make -C examples/renderers``), the
copies are shader submissions (examples/shaders/phong_per_fragment.*) on the moderngl
target instead, and the output says so.

    python benchmarks/grading.py [--copies 20] [--jobs 2] [--keep DIR]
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

from renderconf import grading
from renderconf.model.library import load_library
from renderconf.running import runner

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


def make_submissions(folder: Path, copies: int) -> str:
    """``copies`` submission folders; returns what they are."""
    if MINIRAST.is_file() and os.access(MINIRAST, os.X_OK):
        table = tomllib.loads(RENDERER_TOML.read_text())["renderers"]["minirast"]
        lines = ['command = "minirast {job}"']
        lines += [f"{k} = {_toml_value(v)}" for k, v in table.items()
                  if k not in ("command", "capabilities", "limits")]
        for section in ("capabilities", "limits"):
            if section in table:
                lines.append(f"[{section}]")
                lines += [f"{k} = {_toml_value(v)}" for k, v in table[section].items()]
        text = "\n".join(lines) + "\n"
        for i in range(copies):
            sub = folder / f"student{i:03d}"
            sub.mkdir(parents=True)
            shutil.copy2(MINIRAST, sub / "minirast")
            (sub / "submission.toml").write_text(text)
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--copies", type=int, default=20)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--timeout", type=float, default=120.0)
    ap.add_argument("--keep", type=Path, help="write the submissions and grades here")
    args = ap.parse_args()

    base = args.keep or Path(tempfile.mkdtemp(prefix="renderconf-bench-grading-"))
    subs, out = base / "submissions", base / "grades"
    for p in (subs, out):
        if p.exists():
            shutil.rmtree(p)
    what = make_submissions(subs, args.copies)
    cases = load_library()
    rubric = grading.parse_rubric({"rubric": {"not_supported": "exclude"}})
    options = grading.GradeOptions(out=out, jobs=args.jobs, timeout_s=args.timeout)
    done: list[tuple[float, grading.SubmissionScore]] = []
    t0 = time.perf_counter()

    def finished(score: grading.SubmissionScore) -> None:
        done.append((time.perf_counter() - t0, score))

    scores = grading.grade_all(grading.find_submissions(subs), cases, [], rubric, options,
                               done=finished, references=runner.ReferenceCache())
    total = time.perf_counter() - t0
    per = [s.seconds for s in scores]
    print(f"graded: {what}")
    print(f"cases: {len(cases)} (the whole library), --jobs {args.jobs}, "
          f"{os.cpu_count()} CPUs")
    counts = scores[0].counts()
    print(f"first submission: {scores[0].score:g} / {scores[0].max_score:g} points; "
          + ", ".join(f"{n} {v}" for v, n in counts.items() if n))
    print(f"total: {total:.1f} s for {len(scores)} submissions = "
          f"{60 * len(scores) / total:.1f} submissions per minute")
    print(f"time per submission (its own wall time, {args.jobs} at once): median "
          f"{statistics.median(per):.1f} s, min {min(per):.1f} s, max {max(per):.1f} s")
    if len(done) > args.jobs:
        # after the first batch the references are all cached: the steady rate
        t_first = done[args.jobs - 1][0]
        rest = len(done) - args.jobs
        print(f"steady rate (after the first {args.jobs}, references cached): "
              f"{60 * rest / (done[-1][0] - t_first):.1f} submissions per minute")
    print(f"gradebook: {out / grading.GRADEBOOK}" if args.keep else
          f"outputs in {base} (temporary; --keep DIR to choose)")


if __name__ == "__main__":
    main()
