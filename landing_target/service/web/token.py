"""The field page's access token (``[service] web_token_file``), read and checked like the
MAVLink signing key: a regular file, owned by the service user, no access for group or others."""

from __future__ import annotations

import os
import stat
from pathlib import Path

from landing_target.errors import ConfigError

_KEY = "service.web_token_file"
MIN_CHARS = 16
MAX_BYTES = 4096


def load_token(path: str | Path, uid: int | None = None) -> bytes:
    """The token (surrounding white space stripped); ConfigError (one line) otherwise."""
    file = Path(path)
    want_uid = os.geteuid() if uid is None else uid
    try:
        fd = os.open(file, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise ConfigError(str(file), _KEY, "token file not found") from None
    except OSError as exc:
        raise ConfigError(str(file), _KEY, f"cannot open the token file: {exc.strerror}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise ConfigError(str(file), _KEY, "expected a regular file")
        if st.st_uid != want_uid:
            raise ConfigError(
                str(file), _KEY, f"owned by uid {st.st_uid}, expected the service user (uid {want_uid}): chown it"
            )
        if st.st_mode & 0o077:
            raise ConfigError(
                str(file), _KEY,
                f"mode {stat.S_IMODE(st.st_mode):04o} lets group or others in, expected 0600 or 0400: chmod 600 it",
            )  # fmt: skip
        data = os.read(fd, MAX_BYTES + 1)
    except OSError as exc:
        raise ConfigError(str(file), _KEY, f"cannot read the token file: {exc.strerror}") from None
    finally:
        os.close(fd)
    if len(data) > MAX_BYTES:
        raise ConfigError(str(file), _KEY, f"longer than {MAX_BYTES} bytes: not a token")
    token = data.strip()
    # The token travels in a URL and a cookie: printable ASCII without spaces, never echoed.
    if len(token) < MIN_CHARS or not all(33 <= b < 127 and b not in b";,\"\\" for b in token):
        raise ConfigError(
            str(file), _KEY,
            f"expected one line of at least {MIN_CHARS} printable ASCII characters without spaces, "
            "quotes, commas or semicolons (e.g. `openssl rand -hex 24`)",
        )  # fmt: skip
    return token
