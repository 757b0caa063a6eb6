"""Mitsuba 3 as a target: a physically based ray tracer run on the cases.

Two targets, one module per concept (docs/targets/mitsuba.md):

- :mod:`.variant` — the platform probe: ``llvm_ad_rgb`` with a libLLVM that renders a tiny
  scene in a subprocess, else ``scalar_rgb``; loading the variant.
- scene conversion from the resolved :class:`~renderconf.model.scene.Scene`:
  :mod:`.camera` (P and V as a sensor), :mod:`.geometry` (world-space meshes),
  :mod:`.lights` (delta emitters, units converted exactly), :mod:`.bsdf` (``diffuse`` and
  the course's Phong as a BSDF); :mod:`.support` and :mod:`.refusals` say what a physical
  renderer cannot express — per-vertex lighting, GL attenuation other than the
  inverse-square law, GL spot exponents, stencil, blending, lines, points, clip-space
  vertices at w ≤ 0, GL's tie rule, a side lit otherwise than GL lights it… — which is
  ``not-supported`` with the reason; nothing is approximated. Clip-space cases are
  un-projected into a world under a camera first (:mod:`renderconf.model.unprojection`).
- :mod:`.output_stage` — HDR, compositing over the clear colour, the encoding (sRGB by
  Mitsuba's ``Bitmap.convert``), quantisation.
- :mod:`.exact` — target ``mitsuba``: one ray through each pixel centre
  (:mod:`.evaluator`), no noise, judged by the case's own policy.
- :mod:`.path` — target ``mitsuba-path``: Mitsuba's ``path`` integrator, stochastic,
  judged by the statistical test, informative.
"""

from renderconf.adapters.mitsuba.exact import MitsubaExact
from renderconf.adapters.mitsuba.path import MitsubaPath

__all__ = ["MitsubaExact", "MitsubaPath"]
