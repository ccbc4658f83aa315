"""Lower layers never import higher ones (issue 12 item 5.4), read from the source's import
statements (module level and inside functions alike), so a new upward import fails here.

The layers, low to high: ``model`` (value types and pure maths) < ``config`` < ``vision`` /
``camera`` < ``mavlink`` < ``sim`` / ``service`` < ``cli``. The rules the issue names:

* config never imports vision, service, mavlink, sim or cli;
* vision never imports config, service, mavlink or cli;
* mavlink never imports service, cli or sim;
* model imports nothing of the project but ``types``, ``errors`` and ``fileio``.
"""

from __future__ import annotations

import ast
from functools import cache
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "landing_target"

FORBIDDEN: dict[str, frozenset[str]] = {
    "config": frozenset({"vision", "service", "mavlink", "sim", "cli"}),
    "vision": frozenset({"config", "service", "mavlink", "cli"}),
    "mavlink": frozenset({"service", "cli", "sim"}),
}
MODEL_MAY_IMPORT = frozenset({"model", "types", "errors", "fileio"})

# Known exceptions, each with the work that removes it. Only these names, from these modules:
# a new name or a new module importing config is still a failure.
ALLOWED: dict[tuple[str, str], frozenset[str]] = {
    # The detector settings: issue 12 item 5.3 gives each backend its own settings dataclass,
    # registered with the backend (another branch); then these go.
    ("vision/detect.py", "landing_target.config.model"): frozenset({"DetectorConfig"}),
    ("vision/detect_opencv.py", "landing_target.config.model"): frozenset({"DetectorConfig"}),
    ("vision/native/detector.py", "landing_target.config.model"): frozenset({"DetectorConfig"}),
    # The pose step's gates ([pose]); pose.py is being edited on two other branches this round.
    ("vision/pose.py", "landing_target.config.model"): frozenset({"PoseConfig"}),
    # The logo's pose step (issue 17) passes the same [pose] gates on to pose.py; it goes with
    # pose.py's exception.
    ("vision/logo_pose.py", "landing_target.config.model"): frozenset({"PoseConfig"}),
}


@cache  # both tests read the same files
def imports(path: Path) -> list[tuple[int, str, tuple[str, ...]]]:
    """(line, module, names) of every absolute import of the project in ``path``."""
    out: list[tuple[int, str, tuple[str, ...]]] = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name, ()) for a in node.names if a.name.startswith("landing_target")]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module is not None:
            if node.module == "landing_target" or node.module.startswith("landing_target."):
                names = tuple(a.name for a in node.names)
                if node.module == "landing_target":  # from landing_target import vision
                    out += [(node.lineno, f"landing_target.{n}", ()) for n in names]
                else:
                    out.append((node.lineno, node.module, names))
    return out


def violations(root: Path = PACKAGE) -> list[str]:
    found: list[str] = []
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root).as_posix()
        layer = rel.split("/")[0].removesuffix(".py")
        for line, module, names in imports(path):
            parts = module.split(".")
            target = parts[1] if len(parts) > 1 else ""
            rule = FORBIDDEN.get(layer, frozenset())
            bad = target not in MODEL_MAY_IMPORT if layer == "model" else target in rule
            if not bad:
                continue
            allowed = ALLOWED.get((rel, module))
            if allowed is not None and names and set(names) <= allowed:
                continue
            found.append(f"{rel}:{line}: {layer} imports {module} {', '.join(names)}".rstrip())
    return found


def test_lower_layers_never_import_higher_ones() -> None:
    assert violations() == []


def test_the_known_exceptions_are_still_needed() -> None:
    """An exception whose import is gone must be deleted, so the rule tightens as work lands."""
    used = {
        (path.relative_to(PACKAGE).as_posix(), module)
        for path in PACKAGE.rglob("*.py")
        for _, module, _ in imports(path)
    }
    assert sorted(k for k in ALLOWED if k not in used) == []


@pytest.mark.parametrize(
    ("layer", "source", "bad"),
    [
        ("config", "from landing_target.vision.pose import solve\n", True),
        ("config", "def f():\n    import landing_target.mavlink.sender\n", True),
        ("config", "from landing_target import sim\n", True),
        ("config", "from landing_target.model.board import BoardSpec\n", False),
        ("vision", "from landing_target.config.model import PoseConfig, Config\n", True),
        ("vision", "from landing_target.config.load import load_config\n", True),
        ("mavlink", "from landing_target.service.link import MavlinkSink\n", True),
        ("mavlink", "from landing_target.sim.mavlink_autopilot import MavlinkSimAutopilot\n", True),
        ("mavlink", "from landing_target.config.model import MavlinkConfig\n", False),
        ("model", "from landing_target.camera.calibration import load_calibration\n", True),
        ("model", "from landing_target.types import FloatArray\n", False),
    ],
)
def test_the_checker_catches_an_upward_import(tmp_path: Path, layer: str, source: str, bad: bool) -> None:
    """The checker itself, on a planted file: it must not be a test that cannot fail."""
    folder = tmp_path / layer
    folder.mkdir()
    (folder / "planted.py").write_text(source)
    if layer == "vision":  # the allowance is for pose.py's PoseConfig only, not for any vision file
        (folder / "pose.py").write_text("from landing_target.config.model import PoseConfig\n")
    assert bool(violations(tmp_path)) is bad
