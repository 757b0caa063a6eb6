"""Verdict policy: pass / warn / fail on hand-made comparisons, the failure sentences, and
a whole round trip (reference render → broken target → verdict naming the pixel)."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from casebuild import make_case, mesh

from renderconf.expectation import expected_frame
from renderconf.judge import compare as C
from renderconf.judge.compare import Comparison
from renderconf.judge.policy import THRESHOLDS, decide
from renderconf.model import profiles
from renderconf.model.case import Case, load_case
from renderconf.model.frame import Frame
from renderconf.model.precision import GL
from renderconf.model.profiles import PROFILE_TIERS
from renderconf.running.results import Result

ROOT = Path(__file__).resolve().parents[1]
SIZE = 64  # 4096 pixels: the weak coverage allowance is max(1, ⌊4.096⌋) = 4


def case_with(checks: tuple[str, ...], profile: str = "strict") -> Case:
    return make_case(mesh([[-1, -1, 0, 1], [1, -1, 0, 1], [1, 1, 0, 1]], color=(1, 1, 1, 1)),
                     width=SIZE, height=SIZE, checks=checks,
                     tolerance={"profile": profile})


def clean() -> dict[str, Any]:
    """The metrics of a perfect comparison."""
    return {
        "coverage": {"pixels": SIZE * SIZE, "must": 100, "may": 10, "must_not": 3986,
                     "covered": 105, "missed_must": 0, "extra_must_not": 0, "may_filled": 5,
                     "may_empty": 5,
                     "examples": {"missed_must": [], "extra_must_not": [], "may_filled": []}},
        "value": {"checked": 4086, "outside": 0, "outside_fraction": 0.0,
                  "max_abs_error": 0.0, "mean_abs_error": 0.0, "max_excess": 0.0,
                  "examples": [], "worst": None, "max_abs_error_linear": 0.0,
                  "mean_abs_error_linear": 0.0},
        "depth": {"checked": 4086, "outside": 0, "outside_fraction": 0.0,
                  "max_abs_error": 0.0, "mean_abs_error": 0.0, "max_excess": 0.0,
                  "examples": [], "worst": None},
        "ssim": {"mean": 1.0, "min": 1.0, "min_at": [0, 0], "win_size": 7},
        "deltae": {"mean": 0.0, "p95": 0.0, "max": 0.0, "max_at": [0, 0]},
        "flip": {"mean": 0.0, "p99": 0.0, "max": 0.0, "max_at": [0, 0]},
    }


def comps(strict: dict[str, Any] | None = None, weak: dict[str, Any] | None = None,
          perceptual: dict[str, Any] | None = None) -> dict[str, Comparison]:
    out = {"strict": Comparison(strict or clean()), "weak": Comparison(weak or clean())}
    if perceptual is not None:
        out["perceptual"] = Comparison(perceptual)
    return out


def with_value_errors(n: int, worst: dict[str, Any]) -> dict[str, Any]:
    m = clean()
    m["value"].update(outside=n, worst=worst, examples=[worst], max_excess=worst["excess"])
    return m


def with_missed(n: int, first: list[int]) -> dict[str, Any]:
    m = clean()
    m["coverage"]["missed_must"] = n
    m["coverage"]["examples"]["missed_must"] = [first]
    return m


def with_perceptual(deltae_p95: float = 0.0, flip_mean: float = 0.0,
                    ssim_mean: float = 1.0) -> dict[str, Any]:
    m = clean()
    m["deltae"].update(p95=deltae_p95, mean=deltae_p95 / 2, max=3 * deltae_p95,
                       max_at=[11, 22])
    m["flip"].update(mean=flip_mean, p99=min(1.0, 4 * flip_mean), max=min(1.0, 5 * flip_mean),
                     max_at=[33, 44])
    m["ssim"].update(mean=ssim_mean, min=ssim_mean / 2, min_at=[5, 6])
    return m


WORST = {"x": 10, "y": 3, "channel": "G", "value": 0.7421, "lo": 0.7349, "hi": 0.7359,
         "excess": 0.0062}


def test_thresholds_carry_reasons() -> None:
    for tier, thresholds in THRESHOLDS.items():
        for t in thresholds:
            assert len(t.reason) > 40, (tier, t.name)
    for tiers in PROFILE_TIERS.values():
        assert all(t in THRESHOLDS for t in tiers)


def test_the_profile_table_is_consistent() -> None:
    """Every profile a result may be judged with has tiers, every tier thresholds and a
    reference profile the runner renders; a case file's profiles are among them."""
    assert set(PROFILE_TIERS) == set(profiles.JUDGED_PROFILES)
    assert set(profiles.CASE_PROFILES) < set(profiles.JUDGED_PROFILES)
    assert {t for tiers in PROFILE_TIERS.values() for t in tiers} == set(THRESHOLDS)
    assert set(profiles.TIERS) == set(THRESHOLDS)
    assert set(profiles.TIER_REFERENCE) == set(THRESHOLDS)
    assert set(profiles.TIER_REFERENCE.values()) <= set(profiles.REFERENCE_PROFILES)
    assert profiles.WARN_TIERS == (("strict", "weak"), ("perceptual", "perceptual-warn"))


def test_perceptual_tiers_read_the_strict_comparison_or_refuse() -> None:
    """No fallback: a perceptual case judged without the strict comparison is the caller's
    error, naming what is missing; the weak comparison's metrics are not used for it."""
    case = case_with(("perceptual",), profile="perceptual")
    with pytest.raises(ValueError, match="'strict'"):
        decide(case, {"weak": Comparison(clean())})
    bad = Comparison(with_perceptual(5.0, 0.2, 0.5))
    assert decide(case, {"strict": Comparison(clean()), "weak": bad})[0] == "pass"
    assert decide(case, {"strict": bad, "weak": Comparison(clean())})[0] == "fail"


def test_the_profile_given_replaces_the_cases() -> None:
    """A target's judged_as is handed to the policy, not written into the case."""
    case = case_with(("color",))
    m = with_perceptual(1.0, 0.01, 0.99)
    m["value"]["outside"] = 1000
    assert decide(case, {"strict": Comparison(m), "weak": Comparison(m)})[0] == "fail"
    verdict, checks, _ = decide(case, {"strict": Comparison(m)}, "perceptual")
    assert verdict == "pass" and {c.policy for c in checks} == {"perceptual",
                                                                  "perceptual-warn"}


def test_clean_comparison_passes_every_tier() -> None:
    case = case_with(("coverage", "color", "depth", "perceptual"))
    verdict, checks, failures = decide(case, comps())
    assert verdict == "pass" and failures == []
    assert {c.policy for c in checks} == {"strict", "weak"}
    names = {c.name for c in checks if c.policy == "strict"}
    assert names == {"coverage.missed_must", "coverage.extra_must_not", "value.outside",
                     "depth.outside", "deltae.p95", "flip.mean", "ssim.dissimilarity"}
    assert all(c.passed and c.margin >= 0 for c in checks)


def test_only_the_case_checks_are_judged() -> None:
    m = clean()
    m["value"]["outside"] = 50
    verdict, checks, _ = decide(case_with(("coverage",)), comps(m, m))
    assert verdict == "pass"
    assert {c.name for c in checks} == {"coverage.missed_must", "coverage.extra_must_not"}


def test_value_outside_strict_but_inside_weak_warns() -> None:
    verdict, checks, failures = decide(case_with(("color",)),
                                      comps(strict=with_value_errors(12, WORST)))
    assert verdict == "warn"
    assert failures == ["color: 12 pixels outside the strict tolerance, worst at (10, 3) "
                        "G = 0.7421 not in [0.7349, 0.7359] (x, y from the top)"]
    strict = next(c for c in checks if c.policy == "strict" and c.name == "value.outside")
    assert (strict.value, strict.limit, strict.passed, strict.margin) == (12, 0, False, -12)


def test_value_outside_weak_fails_and_names_the_weak_worst_pixel() -> None:
    weak_worst = dict(WORST, x=7, y=9, channel="B", value=0.5, lo=0.6, hi=0.7, excess=0.1)
    verdict, _, failures = decide(case_with(("color",)),
                                 comps(with_value_errors(30, WORST),
                                       with_value_errors(2, weak_worst)))
    assert verdict == "fail"
    assert len(failures) == 1
    assert failures[0].startswith("color: 2 pixels outside the weak tolerance, worst at (7, 9) "
                                  "B = 0.5000 not in [0.6000, 0.7000]")


def test_coverage_weak_allowance() -> None:
    case = case_with(("coverage",))
    verdict, checks, failures = decide(case, comps(with_missed(3, [4, 7]),
                                                  with_missed(3, [4, 7])))
    assert verdict == "warn"
    assert failures == ["coverage: 3 pixels must be covered but are not, first at (4, 7) "
                        "(x, y from the top)"]
    weak = next(c for c in checks if c.policy == "weak" and c.name == "coverage.missed_must")
    assert weak.limit == 4 and weak.passed
    verdict, _, failures = decide(case, comps(with_missed(5, [4, 7]), with_missed(5, [4, 7])))
    assert verdict == "fail"
    assert failures == ["coverage: 5 pixels must be covered but are not (the weak policy "
                        "allows 4), first at (4, 7) (x, y from the top)"]


def test_weak_allowance_is_at_least_one_pixel() -> None:
    small = make_case(mesh([[-1, -1, 0, 1], [1, -1, 0, 1], [1, 1, 0, 1]], color=(1, 1, 1, 1)),
                      width=8, height=8, checks=("coverage",))
    m = clean()
    m["coverage"]["extra_must_not"] = 1
    m["coverage"]["examples"]["extra_must_not"] = [[2, 5]]
    verdict, _, failures = decide(small, comps(m, m))
    assert verdict == "warn"
    assert failures == ["coverage: 1 pixel must not be covered but is, first at (2, 5) "
                        "(x, y from the top)"]


def test_weak_profile_skips_strict() -> None:
    case = case_with(("color",), profile="weak")
    bad_strict = with_value_errors(40, WORST)
    verdict, checks, failures = decide(case, {"weak": Comparison(clean()),
                                             "strict": Comparison(bad_strict)})
    assert verdict == "pass" and failures == []
    assert {c.policy for c in checks} == {"weak"}
    verdict, _, failures = decide(case, {"weak": Comparison(with_value_errors(1, WORST))})
    assert verdict == "fail"
    assert "weak tolerance" in failures[0]


def test_missing_comparison_is_an_error_of_the_caller() -> None:
    with pytest.raises(ValueError, match="'weak'"):
        decide(case_with(("color",)), {"strict": Comparison(with_value_errors(1, WORST))})


@pytest.mark.parametrize(("deltae", "flip", "ssim", "verdict"), [
    (1.9, 0.04, 0.96, "pass"),
    (3.0, 0.04, 0.96, "warn"),
    (1.0, 0.09, 0.99, "warn"),
    (1.0, 0.01, 0.93, "warn"),
    (4.1, 0.01, 0.99, "fail"),
    (1.0, 0.11, 0.99, "fail"),
    (1.0, 0.01, 0.89, "fail"),
])
def test_perceptual_profile(deltae: float, flip: float, ssim: float, verdict: str) -> None:
    case = case_with(("color",), profile="perceptual")
    m = with_perceptual(deltae, flip, ssim)
    m["value"]["outside"] = 1000  # perceptual cases are decided by perceptual metrics alone
    got, checks, failures = decide(case, {"strict": Comparison(m)})
    assert got == verdict
    assert {c.policy for c in checks} == {"perceptual", "perceptual-warn"}
    assert {c.name for c in checks} == {"deltae.p95", "flip.mean", "ssim.dissimilarity"}
    assert (failures == []) == (verdict == "pass")


def test_perceptual_sentences_name_pixels() -> None:
    case = case_with(("perceptual",), profile="perceptual")
    verdict, _, failures = decide(case, {"strict": Comparison(with_perceptual(5.0, 0.2,
                                                                                 0.5))})
    assert verdict == "fail"
    assert failures[0] == ("perceptual: ΔE2000 p95 = 5 > 4 (mean 2.5, worst 15 at (11, 22), "
                           "x, y from the top)")
    assert failures[1] == ("perceptual: FLIP mean = 0.2 > 0.1 (p99 0.8, worst 1 at (33, 44), "
                           "x, y from the top)")
    assert failures[2] == ("perceptual: SSIM mean = 0.5 < 0.9, lowest 0.25 at (5, 6) "
                           "(x, y from the top)")


def test_perceptual_check_in_a_strict_case_uses_the_warn_band_for_weak() -> None:
    case = case_with(("color", "perceptual"))
    m = with_perceptual(deltae_p95=3.0)
    verdict, checks, failures = decide(case, comps(m, m))
    assert verdict == "warn"
    assert [f.split(" =")[0] for f in failures] == ["perceptual: ΔE2000 p95"]
    weak = next(c for c in checks if c.policy == "weak" and c.name == "deltae.p95")
    assert weak.limit == 4.0 and weak.passed


def test_undefined_ssim_is_not_judged() -> None:
    case = case_with(("perceptual",), profile="perceptual")
    m = clean()
    m["ssim"] = {"mean": None, "min": None, "win_size": None}
    verdict, checks, _ = decide(case, {"strict": Comparison(m)})
    assert verdict == "pass"
    assert "ssim.dissimilarity" not in {c.name for c in checks}


def test_missing_depth_fails() -> None:
    m = clean()
    m["depth"] = None
    verdict, checks, failures = decide(case_with(("depth",)), comps(m, copy.deepcopy(m)))
    assert verdict == "fail"
    assert failures == ["depth: the case checks depth but the target returned no depth buffer"]
    assert any(c.name == "depth.missing" and not c.passed for c in checks)


def test_checks_serialise_in_a_result() -> None:
    verdict, checks, failures = decide(case_with(("coverage", "color", "perceptual")),
                                      comps(with_value_errors(3, WORST)))
    r = Result("c", "t", "rasterization", "title", verdict, failures=failures, checks=checks)
    d = json.loads(json.dumps(r.to_json(), allow_nan=False))
    assert all("margin" in c for c in d["checks"])
    assert Result.from_json(d).checks == checks


# --------------------------------------------------------------------------------------
# Round trip through the reference pipeline
# --------------------------------------------------------------------------------------

def test_round_trip_on_a_library_case() -> None:
    case = load_case(ROOT / "cases" / "rasterization" / "fill_rule_fan.toml")
    refs = {}
    for profile in ("strict", "weak"):
        refs[profile] = expected_frame(case, GL, profile)
    good = Frame(color=refs["strict"].color.copy())

    def run(frame: Frame) -> tuple[str, list[str]]:
        comparisons = {p: C.compare(r, frame, case) for p, r in refs.items()}
        verdict, _, failures = decide(case, comparisons)
        return verdict, failures

    assert run(good) == ("pass", [])
    # one must pixel left at the clear colour: a value error there, and a missed pixel
    must = np.argwhere(refs["strict"].coverage == 2)
    y, x = (int(v) for v in must[len(must) // 2])
    bad = good.color.copy()
    bad[y, x] = case.output.clear_color
    verdict, failures = run(Frame(color=bad))
    assert verdict == "fail"  # the value check fails at weak too; one missed pixel would not
    assert failures[0].startswith(f"color: 1 pixel outside the weak tolerance, worst at "
                                  f"({x}, {y}) ")
    assert failures[1] == (f"coverage: 1 pixel must be covered but is not, first at ({x}, {y}) "
                           "(x, y from the top)")
