"""The reference pipeline as a target: what every other target is compared with."""

from __future__ import annotations

import platform

import numpy as np

from renderconf import __version__
from renderconf.model.capabilities import FEATURES, Capabilities
from renderconf.model.case import Case
from renderconf.model.frame import Frame
from renderconf.model.precision import GL
from renderconf.reference_impl.pipeline import render


class ReferenceAdapter:
    name = "reference"
    capabilities = Capabilities(features=frozenset(FEATURES), output="float32")

    def available(self) -> tuple[bool, str]:
        return True, "pure Python and NumPy; always available"

    def info(self) -> dict[str, str]:
        return {"renderer": "renderconf reference pipeline", "version": __version__,
                "numpy": np.__version__, "python": platform.python_version()}

    def render(self, case: Case) -> Frame:
        """The reference's image at the pixel centres; its meta also tells the precision
        it declares (``target_precision``: its own, GL's)."""
        frame = render(case, GL).frame
        meta = frame.meta
        frame.meta = {"renderer": meta["renderer"], **GL.as_dict(),
                      "target_precision": GL.as_dict(), "format": meta["format"],
                      "seconds": meta["seconds"]}
        return frame

    def close(self) -> None:
        pass
