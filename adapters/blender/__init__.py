"""Blender as two targets, ``blender-cycles`` and ``blender-eevee`` (docs/targets/blender.md).

``bpy`` needs Python 3.11 and numpy < 2, so it lives in an environment of its own
(``.venv-blender``, built by ``make setup``) and runs as a managed external renderer:

- :mod:`.scene` — the case as a Blender scene description (camera from P and V, lights
  with their units converted exactly, Diffuse BSDF and Emission node trees) and the
  refusals, with the reason, of what Blender cannot express;
- :mod:`.process` — the one long-lived worker process, its requests, its crashes and
  timeouts (``RenderError`` with Blender's log; the next case starts a fresh worker);
- :mod:`.target` — the two targets, their capabilities and output stage;
- ``worker.py`` — the script Blender's Python runs (bpy, numpy and the standard library
  only).
"""

from renderconf.adapters.blender.target import BlenderCycles, BlenderEevee

__all__ = ["BlenderCycles", "BlenderEevee"]
