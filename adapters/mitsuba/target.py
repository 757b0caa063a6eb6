"""What both Mitsuba targets share: choosing and loading the variant once, and saying
whether Mitsuba works here and which versions it runs."""

from __future__ import annotations

from renderconf.adapters.mitsuba.bsdf import register_course_phong
from renderconf.adapters.mitsuba.variant import choose_variant, load, loaded


class MitsubaTarget:
    """The common part of ``mitsuba`` and ``mitsuba-path``; ``variant`` forces
    ``scalar_rgb`` or ``llvm_ad_rgb`` (default: the probe's choice)."""

    name = "mitsuba"

    def __init__(self, variant: str | None = None) -> None:
        self._prefer = variant
        self._variant: str | None = None
        self._llvm: str | None = None
        self._why = ""

    def _ensure(self) -> None:
        """Choose the variant (the probe runs in a subprocess), load it, register the
        course's BSDF."""
        if self._variant is None:
            self._variant, self._llvm, self._why = choose_variant(self._prefer)
            mi, dr = load(self._variant, self._llvm)
            register_course_phong(mi, dr)

    def available(self) -> tuple[bool, str]:
        try:
            import mitsuba  # noqa: F401
        except ImportError as exc:
            return False, f"mitsuba is not installed ({exc}); pip install 'renderconf[mitsuba]'"
        try:
            self._ensure()
        except Exception as exc:
            return False, f"mitsuba does not start: {type(exc).__name__}: {exc}"
        return True, f"Mitsuba {loaded()[0].__version__}, variant {self._variant} ({self._why})"

    def info(self) -> dict[str, str]:
        self._ensure()
        mi, dr = loaded()
        return {"renderer": f"Mitsuba 3 ({self.name})", "mitsuba": mi.__version__,
                "drjit": dr.__version__, "variant": str(self._variant),
                "libllvm": self._llvm or "none (scalar)", "variant_choice": self._why}

    def close(self) -> None:
        pass
