"""The reference pipeline as a target: what every other target is compared with."""

from __future__ import annotations

import platform

import numpy as np

from renderconf import __version__
from renderconf.model.capabilities import FEATURES, Capabilities
from renderconf.model.case import Case
from renderconf.model.frame import Frame
from renderconf.reference_impl.pipeline import render


class ReferenceAdapter:
    name = "reference"
    capabilities = Capabilities(features=frozenset(FEATURES), subpixel_bits=8,
                                tie_rule="left-bottom", output="float32")

    def available(self) -> tuple[bool, str]:
        return True, "pure Python and NumPy; always available"

    def info(self) -> dict[str, str]:
        return {"renderer": "renderconf reference pipeline", "version": __version__,
                "numpy": np.__version__, "python": platform.python_version()}

    def render(self, case: Case) -> Frame:
        ref = render(case, tolerances=False)
        return Frame(color=ref.color, encoding=ref.encoding, depth=ref.depth,
                     stencil=ref.stencil, meta=dict(ref.meta))

    def close(self) -> None:
        pass
