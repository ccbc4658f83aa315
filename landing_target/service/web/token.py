"""The field page's access token (``[service] web_token_file``), read and checked like the
MAVLink signing key: a regular file, owned by the service user, no access for group or others."""

from __future__ import annotations

from pathlib import Path

from landing_target.errors import ConfigError
from landing_target.fileio import read_private_file

_KEY = "service.web_token_file"
MIN_CHARS = 16
MAX_BYTES = 4096


def load_token(path: str | Path, uid: int | None = None) -> bytes:
    """The token (surrounding white space stripped); ConfigError (one line) otherwise."""
    file = Path(path)
    problem = None
    try:
        data = read_private_file(file, MAX_BYTES, uid)
    except FileNotFoundError:
        problem = "token file not found"
    except OSError as exc:
        problem = f"token file: {exc.strerror}"
    if problem is not None:
        # Raised outside the handler, so no OS error rides along as its context.
        raise ConfigError(str(file), _KEY, problem)
    token = data.strip()
    # The token travels in a URL and a cookie: printable ASCII without spaces, never echoed.
    if len(token) < MIN_CHARS or not all(33 <= b < 127 and b not in b";,\"\\" for b in token):
        raise ConfigError(
            str(file), _KEY,
            f"expected one line of at least {MIN_CHARS} printable ASCII characters without spaces, "
            "quotes, commas or semicolons (e.g. `openssl rand -hex 24`)",
        )  # fmt: skip
    return token
