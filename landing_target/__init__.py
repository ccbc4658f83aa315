"""landing-target: a MAVLink precision-landing companion service.

The pipeline is frames -> marker detection -> board pose -> target observation -> LANDING_TARGET.
Each arrow is a pure function over frozen dataclasses (see :mod:`landing_target.types`); the
camera source, the MAVLink link and the clock are injected at the edges.
"""

__version__ = "0.1.0"
