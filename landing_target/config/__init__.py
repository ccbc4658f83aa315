"""Configuration: one TOML file, validated up front into frozen dataclasses."""

from landing_target.config.load import load_config, parse_config
from landing_target.config.model import (
    CameraConfig,
    Config,
    DetectorConfig,
    MavlinkConfig,
    MountConfig,
    PoseConfig,
)

__all__ = [
    "CameraConfig",
    "Config",
    "DetectorConfig",
    "MavlinkConfig",
    "MountConfig",
    "PoseConfig",
    "load_config",
    "parse_config",
]
