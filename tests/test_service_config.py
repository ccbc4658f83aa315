"""The [camera] live options, [service] and [recording] sections: defaults, the example, errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from landing_target.config import load_config
from landing_target.errors import ConfigError
from tests.service_util import CONFIGS


def test_example_service_config_loads() -> None:
    c = load_config(CONFIGS / "service.toml")
    assert c.camera.source == "/dev/video0" and c.camera.fps == 30
    assert c.camera.capture.fourcc == "MJPG"
    assert c.mavlink.url == "serial:/dev/ttyAMA0:921600"
    assert c.service.activation == "always" and "QLAND" in c.service.active_modes
    assert c.recording.mode == "active" and c.recording.budget_mb == 4000


def test_old_configs_get_defaults() -> None:
    c = load_config(CONFIGS / "nested_pad.toml")
    assert c.service.activation == "always" and c.recording.mode == "never" and not c.camera.loop


@pytest.mark.parametrize(
    ("extra", "key"),
    [
        ('[service]\nactivation = "sometimes"\n', "service.activation"),
        ("[service]\nactive_modes = []\n", "service.active_modes"),
        ("[service]\ndebug_stream_port = 70000\n", "service.debug_stream_port"),
        ("[recording]\nbudget = 5\n", "recording.budget"),
        ('[recording]\nmode = "sometimes"\n', "recording.mode"),
        ('[camera.capture]\nfourcc = "MJPEG"\n', "camera.capture.fourcc"),
    ],
)
def test_bad_values_name_the_key(tmp_path: Path, extra: str, key: str) -> None:
    text = (CONFIGS / "nested_pad.toml").read_text().replace(
        'calibration = "camera_1280x720.yaml"', f'calibration = "{(CONFIGS / "camera_1280x720.yaml").resolve()}"'
    )
    if extra.startswith("[camera.capture]"):
        text = text.replace("[camera.mount]", extra + "\n[camera.mount]")
    else:
        text += extra
    path = tmp_path / "c.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as exc:
        load_config(path)
    assert key in str(exc.value) and str(path) in str(exc.value)
