"""A case's needs are derived from its content: alpha-output in particular, so that a
renderer returning RGB only is never judged on alpha."""

from __future__ import annotations

import json

import pytest
from casebuild import ADD, make_case
from click.testing import CliRunner

from renderconf.cli import cli
from renderconf.model.capabilities import Capabilities, requirements
from renderconf.model.features import FEATURES

TRI = [[-0.5, -0.5, 0, 1], [0.5, -0.5, 0, 1], [0, 0.5, 0, 1]]


@pytest.mark.parametrize(("mesh", "extra", "needs_alpha"), [
    ({"positions": TRI, "colors": [[1, 0, 0]] * 3}, {}, False),
    ({"positions": TRI, "colors": [[1, 0, 0, 1]] * 3}, {}, False),
    ({"positions": TRI, "colors": [[1, 0, 0, 0.5]] * 3}, {}, True),  # alpha is drawn
    ({"positions": TRI, "colors": [[1, 0, 0]] * 3, "state": {"blend": ADD}}, {}, True),
    ({"positions": TRI}, {"output": {"clear_color": [0, 0, 0, 0]}}, True),  # clear alpha 0
])
def test_alpha_output_is_needed_exactly_when_alpha_can_differ_from_one(
        mesh: dict, extra: dict, needs_alpha: bool) -> None:
    case = make_case(mesh, **extra)
    assert ("alpha-output" in requirements(case)) is needs_alpha


def test_a_lit_material_with_alpha_needs_alpha_output_an_unlit_one_does_not() -> None:
    mesh = {"positions": TRI, "normals": [[0, 0, 1]] * 3, "material": "glass"}
    materials = {"glass": {"diffuse": [1, 1, 1, 0.25]}}
    ortho = {"type": "orthographic", "left": -1, "right": 1, "bottom": -1, "top": 1,
             "near": 0.1, "far": 10, "eye": [0, 0, 2], "target": [0, 0, 0], "up": [0, 1, 0]}
    lit = make_case(mesh, materials=materials, shading={"model": "phong"}, camera=ortho,
                    lights=[{"type": "directional", "direction": [0, 0, -1]}])
    unlit = make_case(mesh, materials=materials)
    assert "alpha-output" in requirements(lit)
    assert "alpha-output" not in requirements(unlit)


def test_a_target_without_alpha_output_does_not_support_a_blending_case() -> None:
    case = make_case({"positions": TRI, "state": {"blend": ADD}})
    caps = Capabilities(features=frozenset(set(FEATURES) - {"alpha-output"}))
    assert caps.why_not(case) == "needs alpha-output"


def test_list_json_gives_each_cases_derived_needs() -> None:
    out = CliRunner().invoke(cli, ["list", "--json", "raster.fill_rule.fan"])
    assert out.exit_code == 0, out.output
    (entry,) = json.loads(out.output)
    # the fan counts overlaps by adding alpha: additive blending, so alpha matters
    assert {"additive-blend", "alpha-output", "float-output"} <= set(entry["needs"])
    assert set(entry["requires"]) <= set(entry["needs"])
