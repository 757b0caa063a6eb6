"""The size of a run's report: its pages, its arrays and the whole folder.

Runs a sample of the library (every ``--every``-th case, ``--cases`` of them) on the
targets available here (or ``--targets``), without diagnosis, writes the report and prints
the size of each part: ``index.html``, the case pages (total and largest), ``arrays/``,
``junit.xml`` and ``results.json``. The target for 21 cases × 7 targets is a folder under
about 15 MB (docs/design.md §7).

    python benchmarks/report_size.py [--cases 21] [--targets reference,moderngl,...]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import zipfile
from pathlib import Path

# this folder holds scripts named as packages are (pyrender.py, mitsuba.py): the targets'
# workers must import the packages, so the folder leaves the path they inherit
HERE = Path(__file__).parent.resolve()
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != HERE]

from renderconf import reports  # noqa: E402  (after the path is set)
from renderconf.model.library import find_entries  # noqa: E402
from renderconf.running import runner  # noqa: E402
from renderconf.running.results import ARRAY_SUFFIX  # noqa: E402

TARGETS = "reference,moderngl,gl-fixed-function,pyrender,pyrender-pbr,mitsuba,mitsuba-path"


def folder_bytes(path: Path) -> int:
    """The bytes of every file under ``path`` (0 when it does not exist)."""
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) if path.exists() \
        else 0


def mb(n: int) -> str:
    return f"{n / 1e6:8.2f} MB"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=21, help="how many cases (default 21)")
    ap.add_argument("--targets", default=TARGETS, help=f"comma-separated (default {TARGETS})")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--keep", type=Path, help="write the run here (a new folder) and keep it")
    args = ap.parse_args()
    entries = find_entries(["*"])
    step = max(1, len(entries) // args.cases)
    cases = [e.case for e in entries[::step][:args.cases]]
    with tempfile.TemporaryDirectory(prefix="renderconf-size-") as tmp:
        out = args.keep or Path(tmp) / "run"
        options = runner.RunOptions(targets=args.targets.split(","), out=out, jobs=args.jobs,
                                    only_available=True, diagnose=False)
        start = time.perf_counter()
        the_run = runner.run(cases, options)
        reports.write_all(out)
        seconds = time.perf_counter() - start
        targets = sorted({r.target for r in the_run.results})
        pages = sorted((p.stat().st_size, p.name) for p in (out / "cases").glob("*.html"))
        print(f"{len(cases)} cases × {len(targets)} targets ({', '.join(targets)}), "
              f"{seconds:.1f} s")
        print(f"  index.html    {mb((out / 'index.html').stat().st_size)}")
        print(f"  case pages    {mb(sum(s for s, _ in pages))}  ({len(pages)} pages, largest "
              f"{pages[-1][0] / 1e6:.2f} MB: {pages[-1][1]})")
        print(f"  arrays/       {mb(folder_bytes(out / 'arrays'))}")
        print(f"  junit.xml     {mb((out / 'junit.xml').stat().st_size)}")
        print(f"  results.json  {mb((out / 'results.json').stat().st_size)}")
        print(f"  whole folder  {mb(folder_bytes(out))}")
        roles: dict[str, int] = {}
        for p in (out / "arrays").rglob("*" + ARRAY_SUFFIX):
            if p.parent.name == runner.SHARED_ARRAYS:
                roles["reference side"] = roles.get("reference side", 0) + p.stat().st_size
                continue
            with zipfile.ZipFile(p) as z:  # a result's file: an NPY per role
                for info in z.infolist():
                    role = info.filename.removesuffix(".npy")
                    roles[role] = roles.get(role, 0) + info.compress_size
        print("  arrays by role: " + ", ".join(
            f"{k} {v / 1e6:.2f} MB" for k, v in sorted(roles.items(), key=lambda kv: -kv[1])))
        for name, why in the_run.meta.get("unavailable_targets", {}).items():
            print(f"  not available here: {name} ({why})")


if __name__ == "__main__":
    main()
