"""Lights: the case's lights as Mitsuba delta emitters, units converted exactly, and the
scene ambient of ``lambert`` as a constant environment (docs/targets/mitsuba.md, "Lights").

- directional → ``directional`` with ``irradiance`` E (gives ρ·E·cosθ/π);
- point with attenuation (0, 0, 1) → ``point`` with ``intensity`` I (gives ρ/π·I·cosθ/d²);
- spot with ``spot_model = "mitsuba"`` → ``spot`` with ``intensity``, ``cutoff_angle`` and
  ``beam_width`` (half-angles in degrees).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from renderconf.adapters import NotSupported
from renderconf.adapters.mitsuba.support import UNSUPPORTED, rgb
from renderconf.adapters.mitsuba.variant import loaded
from renderconf.model.case import Light
from renderconf.model.scene import Scene

Array = np.ndarray


@dataclass(frozen=True)
class LightSpec:
    plugin: dict[str, Any]  # for mi.load_dict (a spot's to_world as ("look_at", o, t, up))
    spectrum: Array  # RGB the emitter carries


def light_specs(scene: Scene) -> list[LightSpec]:
    """Each light as a Mitsuba delta emitter of the spectrum the model's BSDF is lit by."""
    specs = []
    for i, light in enumerate(scene.lights):
        spectrum = _spectrum(scene, i, light)
        specs.append(LightSpec(_plugin(light, {"type": "rgb", "value": spectrum.tolist()}),
                               spectrum))
    return specs


def _spectrum(scene: Scene, i: int, light: Light) -> Array:
    """The one colour of light i: lambert, or no material with a specular colour, uses the
    light's diffuse I_D; no material with a diffuse colour, its specular I_S; otherwise
    I_D must equal I_S (a physical light has one colour)."""
    model = scene.shading.model
    mats = [d.material for d in scene.draws]
    uses_d = any(np.any(rgb(m.diffuse) != 0) for m in mats)
    uses_s = model in ("phong", "blinn-phong") and any(np.any(rgb(m.specular) != 0)
                                                        for m in mats)
    I_D, I_S = rgb(light.diffuse), rgb(light.specular)
    if model == "lambert" or not uses_s:
        return I_D
    if not uses_d:
        return I_S
    if np.array_equal(I_D, I_S):
        return I_D
    raise NotSupported(f"light {i} has diffuse {I_D.tolist()} and specular "
                       f"{I_S.tolist()}: a physical light has one colour")


def _plugin(light: Light, value: dict[str, Any]) -> dict[str, Any]:
    """The emitter's plugin dictionary carrying the spectrum ``value``."""
    if light.type == "directional":
        assert light.direction is not None
        return {"type": "directional", "direction": list(light.direction), "irradiance": value}
    if tuple(light.attenuation) != (0.0, 0.0, 1.0):
        raise NotSupported(UNSUPPORTED["attenuation-klq"])
    assert light.position is not None
    if light.type == "point":
        return {"type": "point", "position": list(light.position), "intensity": value}
    if light.spot_model != "mitsuba":
        raise NotSupported(UNSUPPORTED["spot-light-gl"])
    assert light.direction is not None and light.spot_beam_width_deg is not None
    p = np.asarray(light.position, dtype=np.float64)
    d = np.asarray(light.direction, dtype=np.float64)
    up = [0.0, 0.0, 1.0] if abs(d[2]) < 0.9 * np.linalg.norm(d) else [0.0, 1.0, 0.0]
    return {"type": "spot", "intensity": value,
            "cutoff_angle": float(light.spot_cutoff_deg),
            "beam_width": float(light.spot_beam_width_deg),
            "to_world": ("look_at", p.tolist(), (p + d).tolist(), up)}


def emitter_dict(spec: LightSpec) -> dict[str, Any]:
    """The plugin dictionary for ``mi.load_dict``, a spot's look-at made a transform."""
    mi, _ = loaded()
    plugin = dict(spec.plugin)
    tw = plugin.get("to_world")
    if isinstance(tw, tuple) and tw[0] == "look_at":
        plugin["to_world"] = mi.ScalarTransform4f().look_at(origin=tw[1], target=tw[2],
                                                            up=tw[3])
    return plugin


def ambient_environment(scene: Scene) -> dict[str, Any] | None:
    """Scene ambient a_cs under ``lambert`` as a ``constant`` environment of radiance a_cs
    (D·a_cs on an unoccluded diffuse surface); None when there is none."""
    ambient = rgb(scene.shading.scene_ambient)
    if scene.shading.model != "lambert" or not np.any(ambient != 0):
        return None
    return {"type": "constant", "radiance": {"type": "rgb", "value": ambient.tolist()}}
