"""Diagnosis: name the mistake, not only the symptom (docs/diagnosis.md).

A catalogue of known mistakes (:mod:`.catalogue`), each a documented variant of the
reference pipeline; matching a target's failing frames against the reference rendered with
each of them (:mod:`.matching`), in worker processes of their own (:mod:`.worker`); and
detectors that need no catalogue (:mod:`.detectors`). The result is a ranked list of
:class:`~renderconf.diagnosis.model.Finding` per target.
"""
