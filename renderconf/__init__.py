"""renderconf — a conformance and validation suite for renderers."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("renderconf")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"
