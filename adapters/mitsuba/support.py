"""What a physical ray tracer can express: the features it lacks, with the reason shown in
``not-supported`` verdicts (docs/targets/mitsuba.md, "Not supported, and why")."""

from __future__ import annotations

from typing import Any

import numpy as np

from renderconf.model.capabilities import FEATURES

#: Features a physical ray tracer cannot express, with the reason (shown in verdicts).
UNSUPPORTED: dict[str, str] = {
    "per-vertex-lighting": "Gouraud shading lights the vertices and interpolates colours; "
                           "light transport is evaluated where a ray hits",
    "gl-fixed-function": "the GL 2.1 lighting equation (emission, attenuated per-light "
                         "ambient, half-vector highlight gated by n·l) is not a BSDF under "
                         "physical lights",
    "attenuation-klq": "a physical point source falls off as 1/d² exactly; k_c and k_l have "
                       "no counterpart",
    "spot-light-gl": "Mitsuba's spot has a cut-off and a linear beam-width falloff; GL's "
                     "cos^exponent falloff has no counterpart",
    "hdr-max-normalize": "the divisor is a bound computed from the course's equation, not "
                         "a camera exposure",
    "stencil": "a ray tracer has no stencil buffer",
    "additive-blend": "a ray tracer has no framebuffer blending",
    "alpha-blend": "a ray tracer has no framebuffer blending",
    "blend-equations": "a ray tracer has no framebuffer blending",
    "blend-encoded-space": "a ray tracer has no framebuffer blending",
    "lines": "lines have no area: a ray never hits them",
    "wide-lines": "lines have no area: a ray never hits them",
    "points": "points have no area: a ray never hits them",
    "flat-interpolation": "a physical renderer has no provoking vertex",
    "noperspective-interpolation": "a ray tracer interpolates attributes on the surface "
                                   "(perspective-correct); screen-linear has no counterpart",
    "depth-functions": "a ray finds the nearest surface: only the depth function less",
    "depth-write-mask": "a ray finds the nearest surface: depth writes cannot be turned off",
    "viewport-offset": "the film is the whole output",
    "color-mask": "a ray tracer writes every channel",
    "unnormalized-normals": "a physical renderer lights with unit normals: the length of an "
                            "unnormalised normal (GL_NORMALIZE off) has no counterpart",
}

SUPPORTED = frozenset(FEATURES) - frozenset(UNSUPPORTED)


def rgb(v: Any) -> np.ndarray:
    """The R, G, B of a colour (alpha dropped), as float64."""
    return np.asarray(v, dtype=np.float64)[..., :3]
