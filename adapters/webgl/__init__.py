"""The ``webgl`` target: WebGL 2 (GLSL ES 3.00) in headless Chromium (docs/targets/webgl.md)."""

from renderconf.adapters.webgl.target import WebGLAdapter

__all__ = ["WebGLAdapter"]
