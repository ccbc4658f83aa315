"""Reading a secret file a config names (the MAVLink signing key, the field page's token):
:func:`landing_target.fileio.read_private_file`'s checks, its OS errors turned into one
:class:`~landing_target.errors.ConfigError` line naming the file and the key."""

from __future__ import annotations

from pathlib import Path

from landing_target.errors import ConfigError
from landing_target.fileio import read_private_file


def read_secret_file(file: Path, key: str, what: str, max_bytes: int, uid: int | None = None) -> bytes:
    """The file's bytes; ``what`` ("signing key file") starts the message of a refusal."""
    problem = None
    try:
        data = read_private_file(file, max_bytes, uid)
    except FileNotFoundError:
        problem = f"{what} not found"
    except OSError as exc:
        problem = f"{what}: {exc.strerror}"
    if problem is not None:
        # Raised outside the handler, so no OS error (nor the path's content) rides along as context.
        raise ConfigError(str(file), key, problem)
    return data
