"""Extra fixed-function lighting scenes for the GL target tests (not library cases): the
parts of the GL 2.1 lighting equation the library's three fixed-function cases leave out —
spotlights, attenuation, the local viewer, colour material, emission, HDR modes."""

from __future__ import annotations

from typing import Any

from renderconf.model.case import Case, parse_case


def _base(id_: str, shading: dict[str, Any], lights: list[dict[str, Any]],
          material: dict[str, Any], camera: str = "perspective") -> dict[str, Any]:
    cam: dict[str, Any] = ({"type": "perspective", "fovy_deg": 40.0, "near": 1.0, "far": 10.0,
                            "eye": [0.5, 0.8, 4.0], "target": [0.0, 0.0, 0.0],
                            "up": [0.0, 1.0, 0.0]} if camera == "perspective" else
                           {"type": "orthographic", "left": -1.25, "right": 1.25,
                            "bottom": -1.25, "top": 1.25, "near": 1.0, "far": 10.0,
                            "eye": [0.0, 0.0, 5.0]})
    return {
        "case": {"id": f"gltest.{id_}", "title": id_, "stage": "shading",
                 "why": "A fixed-function lighting variant for the GL target tests.",
                 "checks": ["color"]},
        "output": {"width": 48, "height": 48},
        "camera": cam,
        "shading": {"model": "gl-fixed-function", "frequency": "per-vertex", **shading},
        "materials": {"m": material},
        "light": lights,
        "state": {"depth": {"test": True}},
        "mesh": [{"material": "m", "generator": {"type": "uv_sphere", "radius": 1.0,
                                                  "rings": 24, "segments": 48,
                                                  "color": [0.2, 0.6, 0.9]}}],
    }


SPEC = {"diffuse": [0.7, 0.3, 0.2], "ambient": [0.3, 0.2, 0.1], "specular": [0.8, 0.8, 0.8],
        "shininess": 20.0}


def variants() -> list[Case]:
    point = {"type": "point", "position": [1.5, 1.0, 2.0], "ambient": [0.1, 0.1, 0.1],
             "diffuse": [1.0, 0.9, 0.8], "specular": [1.0, 1.0, 1.0],
             "attenuation": [0.5, 0.2, 0.05]}
    spot = {"type": "spot", "position": [0.0, 0.0, 3.0], "direction": [0.0, 0.1, -1.0],
            "spot_cutoff_deg": 25.0, "spot_exponent": 6.0, "diffuse": [1.0, 1.0, 1.0],
            "attenuation": [1.0, 0.1, 0.0]}
    sun = {"type": "directional", "direction": [-0.3, -0.5, -1.0], "diffuse": [0.8, 0.8, 0.8],
           "ambient": [0.05, 0.05, 0.05]}
    data = [
        _base("point_attenuation_local_viewer", {"viewer": "local"}, [point], SPEC),
        _base("spot_cutoff_exponent", {}, [spot], SPEC),
        _base("two_lights_emission", {"scene_ambient": [0.1, 0.1, 0.2]}, [point, sun],
              {**SPEC, "emission": [0.1, 0.0, 0.05]}),
        _base("color_material_ambient_and_diffuse",
              {"color_material": "ambient_and_diffuse"}, [sun], SPEC),
        _base("color_material_specular_flat", {"color_material": "specular",
                                               "interpolation": "flat"}, [sun, point], SPEC),
        _base("hdr_none_bright", {"hdr": "none"},
              [{**sun, "diffuse": [2.5, 2.5, 2.5]}], SPEC, camera="orthographic"),
        _base("hdr_max_normalize", {"hdr": "max-normalize"},
              [{**sun, "diffuse": [2.0, 1.5, 1.0]}, point], SPEC, camera="orthographic"),
    ]
    return [parse_case(d) for d in data]
