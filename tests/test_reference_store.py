"""The on-disk reference store (renderconf/running/reference_store.py): a frame comes back
bit for bit, a broken or planted file is made again (and runs nothing), two processes
writing at once leave one whole file and make the value once, the key follows the
reference's code, and a program under test never sees the store."""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import os
import shlex
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from casebuild import make_case
from conftest import SYSTEM_PYTHON

from renderconf import adapters
from renderconf.grading import grade
from renderconf.grading.submission import load_submission
from renderconf.model.capabilities import Capabilities
from renderconf.model.case import Case
from renderconf.model.frame import Expectation, ReferenceFrame
from renderconf.running import reference_store, sandbox
from renderconf.running.reference_store import ReferenceStore, load_entry, save_entry
from renderconf.running.references import ReferenceCache

BEHAVE = Path(__file__).resolve().parent / "external_programs" / "behave.py"
PARTS = ["case.id\0abc", '{"subpixel_bits": 8, "tie_rule": "left-bottom"}', "strict"]


def small_case() -> Case:
    """One red triangle over part of an 8×6 frame: edges, MAY pixels and a clear colour."""
    return make_case({"positions": [[-0.8, -0.7, 0, 1], [0.7, -0.5, 0, 1], [0.1, 0.8, 0, 1]],
                      "colors": [[1, 0, 0]] * 3}, width=8, height=6,
                     checks=("coverage", "color"))


def _assert_same(a: Any, b: Any) -> None:
    """Every field of two dataclass values equal: arrays in dtype, shape and every bit."""
    assert type(a) is type(b)
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert isinstance(y, np.ndarray), f.name
            assert (x.dtype, x.shape) == (y.dtype, y.shape), f.name
            assert x.tobytes() == y.tobytes(), f.name
        else:
            assert x == y and type(x) is type(y), (f.name, x, y)


def _counting(value: Any) -> tuple[Callable[[], Any], list[int]]:
    calls: list[int] = []

    def make() -> Any:
        calls.append(1)
        return value
    return make, calls


# --- round trip ----------------------------------------------------------------------

def test_a_reference_frame_comes_back_bit_for_bit(tmp_path: Path) -> None:
    """The reference's own frame of a case (every array it has, NaN depth outside the
    triangle included) read back by a second cache, which renders nothing."""
    case, caps = small_case(), Capabilities(frozenset())
    first = ReferenceCache(ReferenceStore(tmp_path)).get(case, caps, "strict")
    assert first.coverage is not None and first.lo is not None
    second = ReferenceCache(ReferenceStore(tmp_path))
    import renderconf.expectation as expectation
    original = expectation.expected_frame
    try:
        expectation.expected_frame = None  # type: ignore[assignment]  # a render would fail
        again = second.get(case, caps, "strict")
    finally:
        expectation.expected_frame = original
    _assert_same(first, again)
    assert len(list(tmp_path.rglob("*.npz"))) == 1


def test_an_expectation_and_odd_arrays_come_back_exactly(tmp_path: Path) -> None:
    """NaN, infinities, negative zero, bools and an int field: what JSON or a float cast
    would change comes back as it was."""
    mean = np.array([[[np.nan, np.inf, -0.0]]], np.float32)
    value = Expectation(mean=mean, allowance=np.full((1, 1, 3), 1e-38, np.float64),
                        edge=np.array([[True]]), s=7)
    make, calls = _counting(value)
    store = ReferenceStore(tmp_path)
    store.fetch(PARTS, make)
    _assert_same(value, store.fetch(PARTS, make))
    assert calls == [1]


def test_a_fetch_leaves_only_its_entry(tmp_path: Path) -> None:
    """The lock a value is made under is removed once the value is stored: a store
    holds its ``.npz`` entries and nothing else."""
    frame = ReferenceFrame(color=np.ones((1, 1, 4), np.float32))
    store = ReferenceStore(tmp_path)
    store.fetch(PARTS, _counting(frame)[0])
    assert [p.relative_to(tmp_path) for p in tmp_path.rglob("*") if p.is_file()] == [
        store.path(PARTS).relative_to(tmp_path)]


def test_what_cannot_be_stored_exactly_is_made_each_time(tmp_path: Path) -> None:
    """Metadata JSON would not give back (a tuple) is never written: no file, no error."""
    frame = ReferenceFrame(color=np.zeros((1, 1, 4), np.float32), meta={"t": (1, 2)})
    make, calls = _counting(frame)
    store = ReferenceStore(tmp_path)
    assert store.fetch(PARTS, make) is frame and store.fetch(PARTS, make) is frame
    assert calls == [1, 1] and not list(tmp_path.rglob("*.npz"))


# --- broken and planted files ---------------------------------------------------------

@pytest.mark.parametrize("damage", ["truncated", "garbage", "empty", "wrong-kind",
                                    "missing-field"])
def test_a_broken_entry_is_made_again_and_rewritten(tmp_path: Path, damage: str) -> None:
    frame = ReferenceFrame(color=np.arange(8, dtype=np.float32).reshape(1, 2, 4))
    store = ReferenceStore(tmp_path)
    path = store.path(PARTS)
    assert save_entry(path, frame)
    whole = path.read_bytes()
    if damage == "truncated":
        path.write_bytes(whole[: len(whole) // 2])
    elif damage == "garbage":
        path.write_bytes(b"not a zip file at all")
    elif damage == "empty":
        path.write_bytes(b"")
    elif damage == "wrong-kind":
        np.savez(path, __meta__=np.array('{"kind": "script", "none": [], "values": {}}'))
    else:  # a frame's file without its colour
        np.savez(path, __meta__=np.array('{"kind": "reference-frame", "none": [], '
                                         '"values": {"encoding": "linear", "meta": {}}}'))
    assert load_entry(path) is None
    make, calls = _counting(frame)
    _assert_same(frame, store.fetch(PARTS, make))
    assert calls == [1]
    _assert_same(frame, load_entry(path))  # rewritten whole


def test_a_link_in_place_of_an_entry_is_not_followed(tmp_path: Path) -> None:
    """A symbolic link at an entry's path, to a well-formed entry elsewhere, is not read
    (the value is made anew and written in the link's place); nor is a link at the lock's
    path followed to create or lock the file it names."""
    planted = ReferenceFrame(color=np.zeros((1, 1, 4), np.float32))
    elsewhere = tmp_path / "elsewhere.npz"
    assert save_entry(elsewhere, planted)
    store = ReferenceStore(tmp_path / "store")
    path = store.path(PARTS)
    path.parent.mkdir(parents=True)
    path.symlink_to(elsewhere)
    victim = tmp_path / "victim"
    path.with_suffix(".lock").symlink_to(victim)
    true = ReferenceFrame(color=np.ones((1, 1, 4), np.float32))
    make, calls = _counting(true)
    _assert_same(true, store.fetch(PARTS, make))
    assert calls == [1] and not victim.exists()
    assert not path.is_symlink()
    _assert_same(true, load_entry(path))
    _assert_same(planted, load_entry(elsewhere))  # the link's target untouched


def test_a_planted_pickle_runs_nothing(tmp_path: Path) -> None:
    """An .npz whose array is a pickle that would create a file when loaded: read with
    allow_pickle=False it is refused, the file is never created, the value made again."""
    marker = tmp_path / "pwned"

    class Payload:
        def __reduce__(self) -> tuple[Any, ...]:
            return (open, (str(marker), "w"))

    store = ReferenceStore(tmp_path / "store")
    path = store.path(PARTS)
    path.parent.mkdir(parents=True)
    planted = np.empty(1, dtype=object)
    planted[0] = Payload()
    np.savez(path, __meta__=planted, color=planted)
    assert path.stat().st_size > 0
    frame = ReferenceFrame(color=np.ones((1, 1, 4), np.float32))
    make, calls = _counting(frame)
    _assert_same(frame, store.fetch(PARTS, make))
    assert calls == [1] and not marker.exists()


# --- several processes ------------------------------------------------------------------

def _fetch_in_process(root: str, made: str, queue: Any, barrier: Any) -> None:
    """In a process of its own: wait for the other, then fetch the one key; each call of
    ``make`` leaves a file in ``made``."""
    def make() -> Expectation:
        Path(made, f"{os.getpid()}").write_text("made")
        return Expectation(mean=np.full((4, 4, 3), 0.25, np.float32),
                           allowance=np.zeros((4, 4, 3), np.float32),
                           edge=np.zeros((4, 4), bool), s=4)
    barrier.wait()
    value = ReferenceStore(Path(root), code="code").fetch(PARTS, make)
    queue.put(value.mean.tobytes())


def _save_in_process(root: str, fill: float, times: int, barrier: Any) -> None:
    """In a process of its own: write one key ``times`` times with frames of ``fill``."""
    path = ReferenceStore(Path(root), code="code").path(PARTS)
    barrier.wait()
    for _ in range(times):
        save_entry(path, ReferenceFrame(color=np.full((16, 16, 4), fill, np.float32)))


def _two_processes(target: Callable[..., None], *args: Any) -> None:
    ctx = mp.get_context("spawn")
    barrier = ctx.Barrier(2)
    procs = [ctx.Process(target=target, args=(*a, barrier)) for a in args]
    for p in procs:
        p.start()
    for p in procs:
        p.join(timeout=300)
        assert p.exitcode == 0, p.exitcode


def test_two_processes_asking_at_once_make_the_value_once(tmp_path: Path) -> None:
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    made = tmp_path / "made"
    made.mkdir()
    root = tmp_path / "store"
    _two_processes(_fetch_in_process, (str(root), str(made), queue),
                   (str(root), str(made), queue))
    got = [queue.get(timeout=60) for _ in range(2)]
    assert got[0] == got[1] == np.full((4, 4, 3), 0.25, np.float32).tobytes()
    assert len(list(made.iterdir())) == 1  # one process made it, the other read it
    assert not list(root.rglob("*.tmp"))


def test_two_processes_writing_one_key_leave_one_whole_file(tmp_path: Path) -> None:
    root = tmp_path / "store"
    _two_processes(_save_in_process, (str(root), 1.0, 40), (str(root), 2.0, 40))
    value = load_entry(ReferenceStore(root, code="code").path(PARTS))
    assert value is not None
    assert float(value.color[0, 0, 0]) in (1.0, 2.0)
    assert np.all(value.color == value.color[0, 0, 0])  # one writer's frame, whole
    assert not list(root.rglob("*.tmp"))


# --- the key -----------------------------------------------------------------------------

@pytest.fixture
def reference_copy(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    """The reference's source, copied: the code hash reads the copy."""
    copies = {}
    for name in reference_store.CODE_PACKAGES:
        src = reference_store._package_folder(name)
        copies[name] = tmp_path / "code" / name
        shutil.copytree(src, copies[name], ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(reference_store, "_package_folder", lambda name: copies[name])
    yield copies["renderconf.reference_impl"]


def test_a_change_to_the_reference_code_changes_every_key(tmp_path: Path,
                                                          reference_copy: Path) -> None:
    before = reference_store.reference_code_hash()
    store = ReferenceStore(tmp_path / "store")
    frame = ReferenceFrame(color=np.zeros((1, 1, 4), np.float32))
    make, calls = _counting(frame)
    store.fetch(PARTS, make)
    raster = reference_copy / "raster.py"
    raster.write_text(raster.read_text() + "\n# a change\n")
    after = reference_store.reference_code_hash()
    assert after != before
    changed = ReferenceStore(tmp_path / "store")
    assert changed.path(PARTS) != store.path(PARTS)
    changed.fetch(PARTS, make)
    assert calls == [1, 1]  # the old frame is not served for the new code


def test_a_change_to_a_mistake_changes_mistaken_keys_only(tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch
                                                          ) -> None:
    """A mistaken reference's code hash covers renderconf/diagnosis/ besides the
    reference: changing a mistake changes it, and leaves the correct references' keys."""
    copies = {}
    for name in reference_store.CODE_PACKAGES + reference_store.MISTAKE_PACKAGES:
        copies[name] = tmp_path / "code" / name
        shutil.copytree(reference_store._package_folder(name), copies[name],
                        ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(reference_store, "_package_folder", lambda name: copies[name])
    correct, mistaken = reference_store.reference_code_hash(), \
        reference_store.mistaken_code_hash()
    assert correct != mistaken
    shading = copies["renderconf.diagnosis"] / "mistakes_shading.py"
    shading.write_text(shading.read_text() + "\n# a change\n")
    assert reference_store.reference_code_hash() == correct
    assert reference_store.mistaken_code_hash() != mistaken
    raster = copies["renderconf.reference_impl"] / "raster.py"
    changed = reference_store.mistaken_code_hash()
    raster.write_text(raster.read_text() + "\n# a change\n")
    assert reference_store.mistaken_code_hash() != changed


def test_the_version_and_each_part_are_in_the_key(monkeypatch: pytest.MonkeyPatch) -> None:
    import renderconf

    base = reference_store.reference_code_hash()
    monkeypatch.setattr(renderconf, "__version__", "999.0")
    assert reference_store.reference_code_hash() != base
    keys = {reference_store.entry_key(p, "c") for p in (
        PARTS, [PARTS[0] + "x", *PARTS[1:]], [PARTS[0], '{"subpixel_bits": 4}', PARTS[2]],
        [*PARTS[:2], "lenient"])}
    assert len(keys) == 4
    assert reference_store.entry_key(PARTS, "c") != reference_store.entry_key(PARTS, "d")


# --- out of the sight of programs under test -------------------------------------------

@pytest.fixture
def cache_outside_tmp() -> Iterator[Path]:
    """A store outside /tmp (the box's /tmp is private), with a stored frame and a text
    file beside it (what the peek program reads and prints), all readable by anyone:
    only the hide list keeps a program from them."""
    with tempfile.TemporaryDirectory(dir="/var/tmp", prefix="renderconf-test-") as d:
        root = Path(d) / "reference"
        path = ReferenceStore(root).path(PARTS)
        save_entry(path, ReferenceFrame(color=np.zeros((1, 1, 4), np.float32)))
        (path.parent / "frame.txt").write_text("the reference's frame")
        for p in (Path(d), root, path.parent):
            p.chmod(0o755)
        for p in path.parent.iterdir():
            p.chmod(0o644)
        yield root


def _peek_options(tmp_path: Path, cache: Path, store: Path | None) -> dict[str, Any]:
    """The options grading gives a command submission that names ``cache``'s file in its
    command, as a renderer of one's own would run (not confined to its folder)."""
    sub_dir = tmp_path / "subs" / "peeker"
    sub_dir.mkdir(parents=True)
    # the program is the submission's own file: one in renderconf's checkout is hidden
    # from the box wherever the checkout's metadata (an egg-info) lists its sources
    program = sub_dir / BEHAVE.name
    program.write_text(BEHAVE.read_text())
    entry = next(cache.rglob("frame.txt"))
    command = shlex.join([SYSTEM_PYTHON, str(program), "peek", "{job}", str(entry)])
    (sub_dir / "submission.toml").write_text(f"command = {command!r}\n")
    sub = load_submission(sub_dir)
    options = grade.GradeOptions(out=tmp_path / "out", reference_cache=store)
    opts = grade._target_options(sub, options)
    return {k: v for k, v in opts.items() if k not in ("confine", "capabilities")}


@pytest.mark.skipif(sandbox.isolation().kind != "bwrap",
                    reason=sandbox.isolation().description)
def test_a_program_under_test_cannot_see_the_reference_store(
        tmp_path: Path, cache_outside_tmp: Path) -> None:
    """The program names a stored frame; with the hide list grading makes, the store is
    empty in its box (it writes the clear colour); the same program given the hide list
    of grading without a store sees the file (exit 6): the test is not vacuous."""
    case = small_case()
    hidden = _peek_options(tmp_path / "a", cache_outside_tmp, cache_outside_tmp)
    assert str(cache_outside_tmp.resolve()) in hidden["hide"]
    frame = adapters.create("peek-hidden", hidden).render(case)
    assert frame.color.shape[:2] == (6, 8)
    seen = _peek_options(tmp_path / "b", cache_outside_tmp, None)
    with pytest.raises(adapters.RenderError, match="status 6") as err:
        adapters.create("peek-seen", seen).render(case)
    assert "the reference's frame" in err.value.log


def _renderconf_run(*args: str, cwd: Path) -> Any:
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "renderconf", "run", *args, "-q"],
                          cwd=cwd, capture_output=True, text=True, timeout=600, check=False)


def _verdicts(run_dir: Path) -> list[str]:
    import json

    document = json.loads((run_dir / "results.json").read_text())
    return [r["verdict"] for r in document["results"]]


def test_run_judges_against_the_store_it_is_given(tmp_path: Path) -> None:
    """``run --reference-cache DIR`` keeps its references in DIR and a later run, in this
    process (``--jobs 1``) or in pool processes (``--jobs 2``), judges against what DIR
    holds: with every stored frame's colours and intervals turned upside down (1 - x),
    the reference target's own exact frame fails where it passed."""
    store = tmp_path / "store"
    case = "raster.fill_rule.fan"
    first = _renderconf_run(case, "--targets", "reference", "-o", "a", "--jobs", "1",
                            "--reference-cache", str(store), cwd=tmp_path)
    assert first.returncode == 0, first.stdout + first.stderr
    assert _verdicts(tmp_path / "a") == ["pass"]
    # in pool processes without the store the same case passes: a fail below came from
    # what the store held (the first run is the same check for --jobs 1)
    plain = _renderconf_run(case, "--targets", "reference", "-o", "c", "--jobs", "2",
                            cwd=tmp_path)
    assert plain.returncode == 0 and _verdicts(tmp_path / "c") == ["pass"]
    entries = sorted(store.rglob("*.npz"))
    assert entries, "the run stored no reference"
    for entry in entries:
        with np.load(entry) as z:
            arrays = {k: z[k] for k in z.files}
        for key in ("color", "lo", "hi"):
            arrays[key] = 1.0 - arrays[key]
        np.savez(entry, **arrays)
    for jobs in ("1", "2"):
        again = _renderconf_run(case, "--targets", "reference", "-o", f"b{jobs}", "--jobs",
                                jobs, "--reference-cache", str(store), cwd=tmp_path)
        assert again.returncode == 1, (jobs, again.stdout + again.stderr)
        assert _verdicts(tmp_path / f"b{jobs}") == ["fail"], jobs


def test_a_reference_cache_that_cannot_be_made_is_a_usage_error(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("x")
    done = _renderconf_run("raster.fill_rule.fan", "--targets", "reference", "-o", "a",
                           "--reference-cache", str(tmp_path / "file" / "store"),
                           cwd=tmp_path)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert f"--reference-cache {tmp_path / 'file' / 'store'}: cannot make the folder" \
        in done.stderr


@pytest.mark.parametrize("kind", ["bwrap", "unshare", "none"])
def test_run_keeps_the_store_from_programs_a_weak_box_cannot_hide_it_from(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path, kind: str) -> None:
    """``run --reference-cache`` with an external program among the targets uses the
    store only where bubblewrap hides it; built-in targets run no program and keep it."""
    from renderconf import cli

    probed = sandbox.Isolation(kind, "as probed", False, "rlimit", "rlimit")
    monkeypatch.setattr(sandbox, "isolation", lambda: probed)
    store = tmp_path / "store"
    program = "external:./renderer {job}"
    assert cli._store_if_hidden(store, ["reference", "moderngl"], {}) == store
    assert cli._store_if_hidden(store, ["reference", program], {}) == \
        (store if kind == "bwrap" else None)
    assert cli._store_if_hidden(store, ["minirast"], {"minirast": {"command": "x"}}) == \
        (store if kind == "bwrap" else None)
