"""Diagnosis names the mistake (renderconf.diagnosis.matching, .detectors, .worker and the
runner's hook; docs/diagnosis.md).

Planted mistakes are the evidence: targets of :mod:`mutants` (the reference with one
catalogue mistake, run through the runner as any target), frames with two mistakes made
by the diagnosis pool, and — for the detectors, which must work without the catalogue —
frames changed here by hand: the image moved by half a pixel through the projection,
encoded twice, channels reordered. Each test uses a few cases of the planted mistake's
stage and a few others, so that the time stays small.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from renderconf.adapters.reference import ReferenceAdapter
from renderconf.diagnosis import detectors, matching, mistaken
from renderconf.diagnosis.catalogue import by_id
from renderconf.diagnosis.model import Finding
from renderconf.diagnosis.worker import MistakePool
from renderconf.judge.verdict import Verdict
from renderconf.model import encoding as transfer
from renderconf.model.case import Case, MatricesCamera
from renderconf.model.frame import Frame
from renderconf.model.library import load_library
from renderconf.model.scene import camera_matrices
from renderconf.reference_impl import clip
from renderconf.reference_impl.pipeline import render
from renderconf.running import runner
from renderconf.running.results import Result, Run, load_array

#: One worker runs the whole module (make test: pytest --dist loadgroup), so that its
#: module-scoped renders are made once, not once per worker.
pytestmark = pytest.mark.xdist_group("diagnosis")

CAPS = ReferenceAdapter.capabilities
BY_ID: dict[str, Case] = {c.id: c for c in load_library()}
#: A few cases of each planted mistake's stage, and a few of others.
RUN_CASES = [
    "clip.near.clip_space_crossing", "clip.near.clipped_depth", "clip.near.floor_behind_camera",
    "raster.fill_rule.shared_diagonal", "raster.pixel_centre.vertices_on_centres",
    "raster.thin.slivers", "shade.phong.highlight_sphere", "shade.phong.red_plastic_sphere",
    "shade.blinn_phong.highlight_sphere", "color.srgb.half_grey", "color.srgb.linear_ramp",
    "color.unorm8.srgb_encoded", "vis.depth.func_greater", "vis.depth.less_order_independent",
    "cull.backface.back_ccw", "transform.viewport.offset",
]
#: planted-mistake target (tests/mutants.py) → the catalogue mistake it makes, of several
#: stages and each way a mistake is made: a frame step (y-flip, double-encoding), patched
#: reference functions (no-near-clipping), a case transform (the rest)
PLANTED = {
    "mutants:YFlip": "y-flip",
    "mutants:NoNearClipping": "no-near-clipping",
    "mutants:PixelCornerSampling": "pixel-corner-sampling",
    "mutants:BlinnForPhong": "blinn-for-phong",
    "mutants:DoubleEncoding": "double-encoding",
    "mutants:DepthTestReversed": "depth-test-reversed",
}


def cases(ids: list[str]) -> list[Case]:
    return [BY_ID[i] for i in ids]


@pytest.fixture(scope="module")
def planted_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Run, Path]:
    """One run of the reference and every planted-mistake target on :data:`RUN_CASES`
    (the pool's renders are shared between the targets)."""
    out = tmp_path_factory.mktemp("diagnosis") / "run"
    the_run = runner.run(cases(RUN_CASES), runner.RunOptions(
        targets=["reference", *PLANTED], out=out, jobs=2, timeout_s=300))
    return the_run, out


def findings_of(the_run: Run | dict[str, Any], target: str) -> list[dict[str, Any]]:
    found = the_run.findings if isinstance(the_run, Run) else the_run["findings"]
    return sorted((f for f in found if f["target"] == target), key=lambda f: f["rank"])


# --------------------------------------------------------------------------------------
# A run names the planted mistake
# --------------------------------------------------------------------------------------

@pytest.mark.parametrize("target", sorted(PLANTED))
def test_a_run_names_the_planted_mistake_first(planted_run: tuple[Run, Path],
                                               target: str) -> None:
    the_run, _ = planted_run
    failing = {r.case_id for r in the_run.results
               if r.target == target and r.verdict in ("fail", "warn")}
    assert failing, f"{target} fails no case of the selection: the test shows nothing"
    found = findings_of(the_run, target)
    assert found, f"{target}: no finding for {sorted(failing)}"
    top = found[0]
    assert top["mistake"] == PLANTED[target], [(f["mistake"], f["explains"]) for f in found]
    assert top["kind"] == "catalogue" and top["rank"] == 1
    assert set(top["explains"]) <= failing and top["explains"]
    assert top["contradicts"] == []
    assert 0 < top["confidence"] <= 1


def test_the_reference_gets_no_findings(planted_run: tuple[Run, Path]) -> None:
    the_run, _ = planted_run
    assert findings_of(the_run, "reference") == []
    assert all(r.diagnosis is None for r in the_run.results if r.target == "reference")


def test_results_json_carries_findings_diagnoses_and_the_mistaken_reference(
        planted_run: tuple[Run, Path]) -> None:
    the_run, out = planted_run
    document = json.loads((out / "results.json").read_text(encoding="utf-8"))
    assert findings_of(document, "mutants:YFlip")[0]["mistake"] == "y-flip"
    assert "diagnosis_error" not in document["run"]
    flipped = [r for r in the_run.results if r.target == "mutants:YFlip"
               and r.diagnosis is not None]
    assert flipped
    for r in flipped:
        assert r.diagnosis["mistake"] == "y-flip" and r.diagnosis["kind"] == "catalogue"
        assert r.diagnosis["verdict"] in ("pass", "warn") and r.diagnosis["score"] == 1.0
        # the reference rendered with the mistake is the correct reference upside down
        mistaken_ref = load_array(out / r.arrays["mistaken_reference"], "mistaken_reference")
        reference = load_array(out / r.arrays["reference"], "reference")
        np.testing.assert_array_equal(mistaken_ref, reference[::-1])
    # a passing result has no diagnosis and no mistaken reference
    passing = [r for r in the_run.results if r.verdict == "pass"]
    assert passing and all(r.diagnosis is None and "mistaken_reference" not in r.arrays
                           for r in passing)


# --------------------------------------------------------------------------------------
# Pairs, the score and the pool, through the matching API
# --------------------------------------------------------------------------------------

def judged_results(target: str, frames: dict[str, Frame]) -> list[Result]:
    refs = runner.ReferenceCache()
    out = []
    for case_id, frame in frames.items():
        case = BY_ID[case_id]
        verdict = runner.judged(case, frame, CAPS, refs)
        out.append(Result.judged(verdict, case_id=case.id, target=target, stage=case.stage,
                                 title=case.case.title))
    return out


def diagnosed(frames: dict[str, Frame], pool: MistakePool,
              catalogue: list[Any] | None = None) -> tuple[matching.Diagnosis, list[Result]]:
    results = judged_results("planted", frames)
    found = matching.diagnose(cases(list(frames)), results, lambda r: frames[r.case_id],
                              lambda t: CAPS, runner.ReferenceCache(), pool,
                              catalogue=catalogue)
    return found, results


def test_a_pair_of_planted_mistakes_is_found_as_a_pair_or_as_its_parts() -> None:
    ids = ["cull.backface.back_ccw", "cull.backface.front_face_cw", "color.srgb.half_grey",
           "color.srgb.linear_ramp", "raster.fill_rule.shared_diagonal"]
    with MistakePool(2) as pool:
        frames = {i: pool.frame(("no-backface-culling", "double-encoding"), BY_ID[i])
                  for i in ids}
        found, results = diagnosed(frames, pool)
    failing = {r.case_id for r in results if r.verdict in ("fail", "warn")}
    assert len(failing) >= 3
    named = [f.mistake for f in found.findings]
    pair = "no-backface-culling+double-encoding"
    as_pair = named[:1] == [pair] or named[:1] == ["double-encoding+no-backface-culling"]
    as_parts = set(named[:2]) == {"no-backface-culling", "double-encoding"}
    assert as_pair or as_parts, named
    if as_pair:
        assert found.findings[0].kind == "pair"
        assert set(found.findings[0].parts) == {"no-backface-culling", "double-encoding"}


def metrics(missed: int, outside: int, deltae: float = 0.0) -> dict[str, Any]:
    return {"coverage": {"missed_must": missed, "extra_must_not": 0},
            "value": {"outside": outside}, "depth": None, "deltae": {"mean": deltae}}


def test_the_score_counts_failing_pixels_and_a_pass_is_1() -> None:
    correct = Result("c", "t", "color", "", "fail", metrics=metrics(60, 40))
    assert matching.score(Verdict("pass"), correct) == 1.0
    assert matching.score(Verdict("warn"), correct) == 1.0
    # 100 failing pixels against the correct reference, 5 against the mistaken one
    assert matching.score(Verdict("fail", metrics=metrics(2, 3)), correct) == \
        pytest.approx(0.95)
    assert matching.score(Verdict("fail", metrics=metrics(200, 0)), correct) == 0.0
    # no failing pixel (an aggregate check failed): the mean ΔE2000 instead
    aggregate = Result("c", "t", "color", "", "fail", metrics=metrics(0, 0, 4.0))
    assert matching.score(Verdict("fail", metrics=metrics(0, 0, 1.0)), aggregate) == \
        pytest.approx(0.75)


def test_patches_are_applied_in_the_pool_never_here() -> None:
    case = BY_ID["clip.near.clip_space_crossing"]
    planes = clip.PLANES
    with MistakePool(1) as pool:
        mistaken_ref = pool.expected(("no-near-clipping",), case, CAPS.precision)
        again = pool.expected(("no-near-clipping",), case, CAPS.precision)
        assert again is mistaken_ref and len(pool) == 1  # made once
    assert not mistaken.patches_allowed()
    assert clip.PLANES is planes
    correct = runner.ReferenceCache().get(case, CAPS, "strict")
    assert not np.array_equal(mistaken_ref["strict"].color, correct.color)
    with pytest.raises(RuntimeError, match="closed"):
        pool.expected(("y-flip",), case, CAPS.precision)


# --------------------------------------------------------------------------------------
# Mistaken references on disk
# --------------------------------------------------------------------------------------

def _mistaken_entry(root: Path, kind: str, spec: str, case: Case, *rest: str) -> Path:
    """Where the store in ``root`` keeps a mistaken reference (docs/diagnosis.md)."""
    from renderconf.running.reference_store import ReferenceStore, mistaken_code_hash

    store = ReferenceStore(root, code=mistaken_code_hash())
    return store.path([kind, spec, case.content_key, *rest])


def test_mistaken_references_are_kept_on_disk_and_read_back(tmp_path: Path) -> None:
    """A pool with a store keeps what it renders there, under the mistake's key: the
    frame a renderer with the mistake draws, and each profile's expected frame. A second
    pool (new processes) reads them from there rather than rendering them: a frame planted
    in the store under the mistake's key is what it hands out."""
    from renderconf.running.reference_store import load_entry, save_entry

    case, spec = BY_ID["clip.near.clip_space_crossing"], ("no-near-clipping",)
    precision = json.dumps(CAPS.precision.as_dict(), sort_keys=True)
    with MistakePool(1, store=tmp_path) as pool:
        frame = pool.frame(spec, case)
        expected = pool.expected(spec, case, CAPS.precision)
    frame_file = _mistaken_entry(tmp_path, "mistaken-frame", spec[0], case)
    stored = load_entry(frame_file)
    assert isinstance(stored, Frame) and np.array_equal(stored.color, frame.color)
    mistaken.allow_patches()
    try:  # made here, independently of the pool: what a renderer with the mistake draws
        here = mistaken.frame(by_id(spec[0]), case)
    finally:
        mistaken.allow_patches(False)
    assert np.array_equal(stored.color, here.color)
    assert np.array_equal(stored.depth, here.depth)
    for profile, made in expected.items():
        entry = load_entry(_mistaken_entry(tmp_path, "mistaken", spec[0], case, precision,
                                           profile))
        assert entry is not None and np.array_equal(entry.lo, made.lo), profile
    # the same key with another frame in it: a second pool serves that, unrendered
    planted = Frame(color=np.full_like(frame.color, 0.25), encoding=frame.encoding,
                    depth=frame.depth, meta={"planted": True})
    assert save_entry(frame_file, planted)
    with MistakePool(1, store=tmp_path) as again:
        assert np.all(again.frame(spec, case).color == np.float32(0.25))
    with MistakePool(1) as no_store:  # and a pool without a store renders it
        assert np.array_equal(no_store.frame(spec, case).color, here.color)


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_run_with_a_reference_cache_keeps_its_mistaken_references(tmp_path: Path,
                                                                     jobs: int) -> None:
    """Diagnosis keeps the mistaken references where the run keeps the correct ones, in
    a run of one process and in a pooled one (whose diagnosis runs in the calling
    process, beside the pool's)."""
    picked = cases(["clip.near.clip_space_crossing", "clip.near.clipped_depth",
                    "color.srgb.half_grey"])
    store = tmp_path / "store"
    the_run = runner.run(picked, runner.RunOptions(
        targets=["mutants:NoNearClipping"], out=tmp_path / "run", timeout_s=300,
        reference_store=store, jobs=jobs))
    failing = [r.case_id for r in the_run.results if r.verdict in ("fail", "warn")]
    assert failing and the_run.findings
    assert _mistaken_entry(store, "mistaken-frame", "no-near-clipping",
                           BY_ID[failing[0]]).is_file()


# --------------------------------------------------------------------------------------
# Detectors, on frames changed by hand
# --------------------------------------------------------------------------------------

def moved(case: Case, dx_ndc: float, dy_ndc: float) -> Case:
    """The case with NDC translated by (dx, dy): ½ pixel is 1/W (NDC spans 2 over W)."""
    projection, view = camera_matrices(case)
    t = np.identity(4)
    t[0, 3], t[1, 3] = dx_ndc, dy_ndc

    def rows(m: np.ndarray) -> tuple[tuple[float, ...], ...]:
        return tuple(tuple(float(v) for v in r) for r in m)

    return case.model_copy(update={"camera": MatricesCamera(
        type="matrices", projection=rows(t @ projection), view=rows(view))})


def reference_frame(case: Case) -> Frame:
    return render(case).frame


def test_the_offset_detector_finds_a_planted_half_pixel_shift() -> None:
    ids = ["raster.fill_rule.shared_diagonal", "raster.pixel_centre.vertices_on_centres",
           "raster.thin.slivers", "cull.backface.back_ccw"]
    frames = {}
    for i in ids:
        case = BY_ID[i]
        frames[i] = reference_frame(moved(case, -1.0 / case.output.width, 0.0))  # −½ px in x
    with MistakePool(2) as pool:
        found, results = diagnosed(frames, pool, catalogue=[])
    failing = {r.case_id for r in results if r.verdict in ("fail", "warn")}
    assert len(failing) >= 2
    top = found.findings[0]
    assert top.mistake == "detector:offset" and top.kind == "detector"
    assert "(−½, 0) px" in top.title
    assert set(top.explains) == failing


def encoded_twice(case: Case, frame: Frame) -> Frame:
    c = np.array(frame.color, dtype=np.float64)
    c[..., :3] = transfer.srgb_encode(c[..., :3])  # stored sRGB values, encoded again
    if case.output.format == "unorm8":
        c = transfer.unorm8_value(c)
    return Frame(color=c.astype(np.float32), encoding=frame.encoding, depth=frame.depth)


def test_the_transfer_curve_detector_finds_srgb_twice() -> None:
    ids = ["color.srgb.half_grey", "color.srgb.linear_ramp", "color.unorm8.srgb_encoded",
           "color.srgb.piecewise_darks"]
    frames = {i: encoded_twice(BY_ID[i], reference_frame(BY_ID[i])) for i in ids}
    with MistakePool(1) as pool:
        found, results = diagnosed(frames, pool, catalogue=[])
    top = found.findings[0]
    assert top.mistake == "detector:transfer-curve"
    assert "sRGB-encoded twice" in top.title
    failing = {r.case_id for r in results if r.verdict in ("fail", "warn")}
    assert set(top.explains) == failing and len(failing) >= 3
    # the diagnosis of each result: undoing the curve makes the frame pass
    assert all(found.per_result[(i, "planted")]["verdict"] in ("pass", "warn")
               for i in failing)


def test_the_channel_detector_finds_bgr_and_the_reference_frames_give_nothing() -> None:
    ids = ["shade.phong.red_plastic_sphere", "color.xyz.linear_srgb_patches"]
    ref_frames = {i: reference_frame(BY_ID[i]) for i in ids}
    items = []
    for i, f in ref_frames.items():
        bgr = Frame(color=f.color[..., [2, 1, 0, 3]].copy(), encoding=f.encoding,
                    depth=f.depth)
        expected = runner.ReferenceCache().get(BY_ID[i], CAPS, "strict")
        items.append(detectors.Failing(BY_ID[i], bgr, expected, Result(i, "t", "", "", "fail")))
    found = detectors.channels(items)
    assert found is not None and "order BGR" in found.title
    same = [detectors.Failing(f.case, Frame(color=f.expected.color, encoding=f.frame.encoding),
                              f.expected, f.result) for f in items]
    assert detectors.channels(same) is None
    assert detectors.flip(same) is None and detectors.transfer_curve(same) is None


# --------------------------------------------------------------------------------------
# The runner's hook
# --------------------------------------------------------------------------------------

def test_a_crash_in_diagnosis_is_recorded_and_loses_no_result(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def crash(*args: object, **kwargs: object) -> matching.Diagnosis:
        raise RuntimeError("planted crash")

    monkeypatch.setattr(matching, "diagnose", crash)
    out = tmp_path / "run"
    the_run = runner.run(cases(["cull.backface.back_ccw"]), runner.RunOptions(
        targets=["mutants:YFlip"], out=out))
    saved = Run.load(out / "results.json")
    assert the_run.meta["diagnosis_error"] == "diagnosis failed: RuntimeError: planted crash"
    assert saved.meta["diagnosis_error"] == the_run.meta["diagnosis_error"]
    assert [r.verdict for r in saved.results] == ["fail"] and saved.findings == []


def test_no_diagnose_leaves_the_run_as_it_was(tmp_path: Path) -> None:
    out = tmp_path / "run"
    the_run = runner.run(cases(["cull.backface.back_ccw"]), runner.RunOptions(
        targets=["mutants:YFlip"], out=out, diagnose=False))
    assert [r.verdict for r in the_run.results] == ["fail"]
    assert the_run.findings == [] and "diagnosis" not in the_run.meta
    assert all(r.diagnosis is None for r in the_run.results)


def test_finding_dicts_match_the_results_schema(planted_run: tuple[Run, Path]) -> None:
    import jsonschema

    schema = json.loads((Path(runner.__file__).parent.parent / "schema" / "results-1.json")
                        .read_text(encoding="utf-8"))
    _, out = planted_run
    jsonschema.validate(json.loads((out / "results.json").read_text(encoding="utf-8")),
                        schema)
    assert Finding.__dataclass_fields__.keys() == set(schema["$defs"]["finding"]["required"])


@pytest.mark.parametrize("flag", ["--diagnose", "--no-diagnose"])
def test_the_command_line_prints_the_likely_causes_unless_told_not_to(
        tmp_path: Path, flag: str) -> None:
    from click.testing import CliRunner

    from renderconf.cli import cli

    out = tmp_path / "run"
    result = CliRunner().invoke(cli, ["run", "cull.backface.back_ccw", "--targets",
                                      "mutants:YFlip", "-o", str(out), flag])
    assert result.exit_code == 1, result.output
    found = Run.load(out / "results.json").findings
    if flag == "--diagnose":
        assert "likely causes @ mutants:YFlip" in result.output
        assert "1. Returns the image upside down" in result.output
        assert [f["mistake"] for f in found] == ["y-flip"]
    else:
        assert "likely causes" not in result.output and found == []


def _spoilt(case: Case, ref: Any, rng: np.random.Generator) -> Frame:
    """``ref``'s frame with some pixels cleared, some colours and depths pushed off, and
    every pixel whose value the reference does not check (``value_mask`` False) too."""
    color = np.array(ref.color, dtype=np.float32, copy=True)
    h, w = color.shape[:2]
    hit = rng.random((h, w))
    unchecked = ~np.asarray(ref.value_mask, dtype=bool)
    assert unchecked.any()
    color[hit < 0.1] = np.asarray(case.output.clear_color, dtype=np.float32)
    color[((hit >= 0.1) & (hit < 0.2)) | unchecked, 1] += np.float32(0.05)
    depth = np.array(ref.depth, dtype=np.float32, copy=True)
    depth[(hit > 0.9) | unchecked] += np.float32(0.01)
    # on the intervals' edges: at hi and lo exactly (inside), and one float32 step beyond
    hi, lo = np.asarray(ref.hi, np.float32), np.asarray(ref.lo, np.float32)
    edge = (hit >= 0.2) & (hit < 0.4)
    color[edge] = np.where(hit[edge][:, None] < 0.3, hi[edge], lo[edge])
    beyond = (hit >= 0.4) & (hit < 0.45)
    color[beyond, 0] = np.nextafter(hi[beyond, 0], np.float32(np.inf))
    below = (hit >= 0.45) & (hit < 0.5)
    depth[below] = np.nextafter(np.asarray(ref.depth_lo, np.float32)[below],
                                np.float32(-np.inf))
    return Frame(color=color, encoding=ref.encoding, depth=depth, meta={})


@pytest.mark.parametrize("case_id", ["clip.side.two_planes_corner",
                                     "interp.flat.line_provoking_last",
                                     "clip.line.clipped_endpoints"])
def test_the_pixel_counts_are_the_judges(case_id: str) -> None:
    """Diagnosis' own pixel counts (:func:`renderconf.diagnosis.matching.surely_fails`) —
    ``must`` missed, ``must-not`` covered, values and depths outside their intervals —
    equal those of the judge's full comparison (renderconf.judge.compare.compare) of
    frames with pixels cleared, recoloured and moved in depth, and a frame it calls
    surely failing is one the judge fails."""
    from renderconf.expectation import expected_frame
    from renderconf.judge import compare, judge

    case, caps = BY_ID[case_id], ReferenceAdapter.capabilities
    expected = {p: expected_frame(case, caps.precision, p) for p in ("strict", "weak")}
    rng = np.random.default_rng(7)
    for frame in (_spoilt(case, expected["strict"], rng) for _ in range(3)):
        fails, counts = matching.surely_fails(case, frame, caps, expected)
        full = compare.compare(expected["strict"], frame, case).metrics
        for family, name in (("coverage", "missed_must"), ("coverage", "extra_must_not"),
                             ("value", "outside"), ("depth", "outside")):
            assert (counts[family] or {}).get(name) == (full[family] or {}).get(name), \
                (family, name)
        assert matching.bad_pixels(counts) == matching.bad_pixels(full) > 0
        if fails:
            assert judge(case, frame, caps, expected).verdict == "fail"


def test_same_is_allclose_without_relative_tolerance() -> None:
    """``matching._same`` against numpy's ``allclose(rtol=0, atol=1e-7, equal_nan=True)``
    on arrays that differ by less than, exactly at and beyond the tolerance, with NaN and
    infinities in one or both, float32 and float64, and mixed."""
    rng = np.random.default_rng(3)
    specials = np.array([np.nan, np.inf, -np.inf, 0.0, 1.0])
    tried = {True: 0, False: 0}
    for trial in range(400):
        dtype_a = (np.float32, np.float64)[trial % 2]
        dtype_b = (np.float32, np.float64)[(trial // 2) % 2]
        a = rng.uniform(-1, 1, (8, 8, 4)).astype(dtype_a)
        step = rng.choice([0.0, 5e-8, 1e-7, 2e-7, 1e-3])
        b = (a + np.asarray(step, dtype=dtype_a) * rng.choice([-1, 1], a.shape)).astype(dtype_b)
        for _ in range(int(rng.integers(0, 3))):
            i = tuple(rng.integers(0, s) for s in a.shape)
            a[i] = rng.choice(specials)
            b[i] = rng.choice([a[i], rng.choice(specials)])
        expected = bool(np.allclose(a, b, rtol=0.0, atol=1e-7, equal_nan=True))
        assert matching._same(a, b) == expected, (trial, step)
        tried[expected] += 1
    assert tried[True] > 50 and tried[False] > 50
    assert matching._same(None, None) and not matching._same(None, np.zeros(1))
    assert not matching._same(np.zeros((2, 2)), np.zeros((2, 3)))
