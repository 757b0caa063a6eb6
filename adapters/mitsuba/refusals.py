"""The case-level refusals: what a case's feature names cannot show but its content makes
inexpressible for a physical renderer, raised when rendering with the reason
(docs/targets/mitsuba.md, "Not supported, and why")."""

from __future__ import annotations

import numpy as np

from renderconf.adapters import NotSupported
from renderconf.adapters.mitsuba.camera import CameraSpec
from renderconf.adapters.mitsuba.geometry import unoccluded
from renderconf.adapters.mitsuba.support import rgb
from renderconf.model.scene import Scene


def check_case(scene: Scene, cam: CameraSpec) -> None:
    """Raise :class:`NotSupported` for what :class:`Capabilities` cannot see from the
    feature names alone: mixed depth-test state, a depth-reversing projection under the
    depth test, and the shading terms that are not light from anywhere."""
    if len({d.state.depth.test for d in scene.draws}) > 1:
        raise NotSupported("some draws test depth and others do not: a ray picks either the "
                           "nearest surface or the last drawn, not a mixture")
    if cam.reversed_depth and scene.draws[0].state.depth.test:
        raise NotSupported("the projection reverses depth, so 'less' keeps the farthest "
                           "surface; a ray finds the nearest")
    sh = scene.shading
    if sh.model in ("phong", "blinn-phong"):
        _check_phong(scene, cam)
    elif sh.model == "lambert" and np.any(rgb(sh.scene_ambient) != 0) \
            and not unoccluded(scene):
        raise NotSupported("scene ambient as a constant environment gives D·a_cs only on an "
                           "unoccluded surface; this scene may occlude it")


def _check_phong(scene: Scene, cam: CameraSpec) -> None:
    """The course's ambient term must vanish, and the highlight's viewer must be the
    camera's: a perspective camera's rays give a local viewer, an orthographic one an
    infinite viewer."""
    sh = scene.shading
    ambient = rgb(sh.scene_ambient) + sum((rgb(li.ambient) for li in scene.lights),
                                          np.zeros(3))
    if any(np.any(ambient * rgb(d.material.ambient) != 0) for d in scene.draws):
        raise NotSupported("the course's ambient term A·(a_cs + Σ I_A) is a constant, not "
                           "light from anywhere: set the ambient to 0 for a physical "
                           "renderer")
    specular = any(np.any(rgb(d.material.specular) * rgb(li.specular) != 0)
                   for d in scene.draws for li in scene.lights)
    local = cam.kind == "perspective"
    if specular and (sh.viewer == "local") != local:
        raise NotSupported(
            f"the highlight uses the {sh.viewer} viewer, but the camera's rays come from "
            f"{'one point (a local viewer)' if local else 'one direction (an infinite viewer)'}"
            f": use viewer = '{'local' if local else 'infinite'}'")
