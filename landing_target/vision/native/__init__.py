"""A marker detector built from OpenCV's core image operations (no ArUco module).

Selected by ``[detector] backend = "native"``; settings in ``[detector.native]``
(:class:`~landing_target.config.model.NativeConfig`). The stages are pure functions in
:mod:`.stages` and :mod:`.codebook`; :mod:`.tracking` predicts the next search window.
"""

from landing_target.vision.native.detector import NativeDetector

__all__ = ["NativeDetector"]
