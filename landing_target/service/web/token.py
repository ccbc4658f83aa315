"""The field page's access token (``[service] web_token_file``), read and checked like the
MAVLink signing key: a regular file, owned by the service user, no access for group or others."""

from __future__ import annotations

from pathlib import Path

from landing_target.config.secret_file import read_secret_file
from landing_target.errors import ConfigError

_KEY = "service.web_token_file"
MIN_CHARS = 16
MAX_BYTES = 4096


def load_token(path: str | Path, uid: int | None = None) -> bytes:
    """The token (surrounding white space stripped); ConfigError (one line) otherwise."""
    file = Path(path)
    data = read_secret_file(file, _KEY, "token file", MAX_BYTES, uid)
    token = data.strip()
    # The token travels in a URL and a cookie: printable ASCII without spaces, never echoed.
    if len(token) < MIN_CHARS or not all(33 <= b < 127 and b not in b";,\"\\" for b in token):
        raise ConfigError(
            str(file), _KEY,
            f"expected one line of at least {MIN_CHARS} printable ASCII characters without spaces, "
            "quotes, commas or semicolons (e.g. `openssl rand -hex 24`)",
        )  # fmt: skip
    return token
