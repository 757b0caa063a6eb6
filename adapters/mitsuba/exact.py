"""Target ``mitsuba``: exact pixel-centre evaluation (:mod:`.evaluator`), no noise, so it
is judged by the case's own (strict) policy. Rays are unsnapped floating point and a centre
exactly on an edge may go either way: ``Precision(None, None)``, so the reference marks
those pixels ``may``."""

from __future__ import annotations

import time

import numpy as np

from renderconf.adapters.mitsuba.evaluator import ExactScene
from renderconf.adapters.mitsuba.output_stage import EMULATED, clamp_hdr, finish
from renderconf.adapters.mitsuba.support import SUPPORTED, UNSUPPORTED
from renderconf.adapters.mitsuba.target import MitsubaTarget
from renderconf.adapters.output import over_clear
from renderconf.model.capabilities import Capabilities
from renderconf.model.case import Case
from renderconf.model.frame import Frame
from renderconf.model.precision import Precision


class MitsubaExact(MitsubaTarget):
    """Target ``mitsuba``: exact pixel-centre evaluation."""

    name = "mitsuba"
    capabilities = Capabilities(features=SUPPORTED, precision=Precision(None, None),
                                output="float32", reasons=dict(UNSUPPORTED),
                                emulated=EMULATED)

    def render(self, case: Case) -> Frame:
        self._ensure()
        t0 = time.perf_counter()
        rgba, depth, hit = ExactScene(case).render()
        # the surface where a ray hit, the clear colour elsewhere
        composited = over_clear(clamp_hdr(case, rgba), hit, case.output.clear_color)
        color, encoding = finish(case.output, composited)
        return Frame(color=color, encoding=encoding, depth=depth.astype(np.float32),
                     meta={"renderer": "Mitsuba 3 exact", "variant": str(self._variant),
                           "seconds": time.perf_counter() - t0})
