"""A marker detector built from OpenCV's core image operations (no ArUco module).

Selected by ``[detector] backend = "native"``; settings in ``[detector.native]``
(:class:`~landing_target.model.detector.NativeSettings`). The stages are pure functions in
:mod:`landing_target.vision.stages` and :mod:`landing_target.vision.codebook`; :mod:`.prediction`
predicts the next search window. What tracking shares with the OpenCV backend is in
:mod:`landing_target.vision.tracking`.
"""

from landing_target.vision.native.detector import NativeDetector

__all__ = ["NativeDetector"]
