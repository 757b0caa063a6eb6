"""Edits of a case, as a mistaken renderer reads it: the building blocks of the catalogue's
case transforms (docs/diagnosis.md, "How a mistake is made").

Each function returns a new :class:`~renderconf.model.case.Case` (pydantic ``model_copy``;
the input is never changed). A mistake's transform is a composition of these.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from renderconf.model.case import (
    BlendState,
    Case,
    Grid,
    Light,
    MatricesCamera,
    Mesh,
    State,
    UVSphere,
)
from renderconf.model.scene import camera_matrices, grid, uv_sphere

Array = np.ndarray


def map_states(case: Case, f: Callable[[State], State]) -> Case:
    """Every draw's state (and the case's ``[state]``) through ``f``."""
    return case.model_copy(update={
        "state": f(case.state),
        "mesh": [m.model_copy(update={"state": f(m.state)}) for m in case.mesh],
    })


def with_state(case: Case, **update: Any) -> Case:
    """Every draw's state with the fields ``update`` replaced."""
    return map_states(case, lambda s: s.model_copy(update=update))


def map_depth(case: Case, **update: Any) -> Case:
    """Every draw's depth state with the fields ``update`` replaced."""
    return map_states(case, lambda s: s.model_copy(update={
        "depth": s.depth.model_copy(update=update)}))


def map_blend(case: Case, f: Callable[[BlendState], BlendState]) -> Case:
    """Every draw's blend state through ``f``."""
    return map_states(case, lambda s: s.model_copy(update={"blend": f(s.blend)}))


def map_lights(case: Case, f: Callable[[Light], Light]) -> Case:
    """Every light through ``f``."""
    return case.model_copy(update={"light": [f(light) for light in case.light]})


def with_shading(case: Case, **update: Any) -> Case:
    """The case's ``[shading]`` with the fields ``update`` replaced."""
    return case.model_copy(update={"shading": case.shading.model_copy(update=update)})


def with_output(case: Case, **update: Any) -> Case:
    """The case's ``[output]`` with the fields ``update`` replaced."""
    return case.model_copy(update={"output": case.output.model_copy(update=update)})


def explicit(mesh: Mesh) -> Mesh:
    """A sphere or grid generator expanded into the positions, normals, colours and
    indices it makes (the same draw, spelled out), so that a transform can edit them."""
    gen = mesh.generator
    if not isinstance(gen, UVSphere | Grid):
        return mesh
    positions, normals, indices = uv_sphere(gen) if isinstance(gen, UVSphere) else grid(gen)
    return mesh.model_copy(update={
        "generator": None,
        "positions": [tuple(p) for p in positions.tolist()],
        "normals": [tuple(n) for n in normals.tolist()],
        "colors": [tuple(gen.color)] * len(positions),
        "indices": indices.tolist(),
    })


def map_meshes(case: Case, f: Callable[[Mesh], Mesh]) -> Case:
    """Every draw through ``f``."""
    return case.model_copy(update={"mesh": [f(m) for m in case.mesh]})


def _tuple4(m: Array) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(v) for v in row) for row in m)


def shifted_projection(case: Case, dx_px: float, dy_px: float) -> Case:
    """The case seen through its projection moved by ``(dx_px, dy_px)`` pixels of its
    viewport on the screen: ``P' = T·P`` with ``T`` translating NDC by ``2·d/W`` (one pixel
    is ``2/W`` in NDC; the translation column is multiplied by w, so it moves every point by
    the same number of pixels whatever its depth)."""
    projection, view = camera_matrices(case)
    vp = case.mesh[0].state.viewport if case.mesh else None
    w, h = (vp[2], vp[3]) if vp is not None else (case.output.width, case.output.height)
    shift = np.identity(4)
    shift[0, 3], shift[1, 3] = 2.0 * dx_px / w, 2.0 * dy_px / h
    camera = MatricesCamera(type="matrices", projection=_tuple4(shift @ projection),
                            view=_tuple4(view))
    return case.model_copy(update={"camera": camera})
