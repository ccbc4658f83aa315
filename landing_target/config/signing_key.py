"""Loading the MAVLink 2 signing key (``[mavlink] signing_key_file``).

The file holds exactly 32 raw bytes, or 64 hexadecimal characters (surrounding white space
allowed), or else a passphrase (UTF-8 text, trailing newline ignored) that becomes the key as
SHA-256(passphrase), as MAVProxy's ``signing setup`` does: the same passphrase gives the same
key on both ends. (A passphrase of exactly 32 bytes with no newline would read as a raw key:
end it with a newline.)

The file must belong to the user the service runs as and must give no access to group or
others; otherwise :class:`~landing_target.errors.ConfigError` (one line, exit 2). The key never
appears in a repr or a message: :class:`SigningKey` keeps it out of both.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, field
from pathlib import Path

from landing_target.config.secret_file import read_secret_file
from landing_target.errors import ConfigError

_KEY_NAME = "[mavlink] signing_key_file"
_HEX = frozenset(b"0123456789abcdefABCDEF")


@dataclass(frozen=True)
class SigningKey:
    path: Path
    form: str  # "raw", "hex" or "passphrase": how the file was read (safe to log)
    secret: bytes = field(repr=False, compare=False)

    def __str__(self) -> str:
        return f"signing key from {self.path} ({self.form})"


def key_from_bytes(data: bytes) -> tuple[bytes, str]:
    """The 32-byte key a key file's content gives, and which form it was."""
    if len(data) == 32:
        return data, "raw"
    text = data.strip()
    if len(text) == 64 and all(b in _HEX for b in text):
        return bytes.fromhex(text.decode("ascii")), "hex"
    phrase = data.rstrip(b"\r\n")
    if not phrase:
        raise ValueError("empty")
    try:
        phrase.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError("neither 32 raw bytes, 64 hex characters nor a UTF-8 passphrase") from exc
    return hashlib.sha256(phrase).digest(), "passphrase"


def load_signing_key(path: str | Path, uid: int | None = None) -> SigningKey:
    """Read and check the key file; ``uid`` is the owner required (default: this process's)."""
    file = Path(path)
    data = read_secret_file(file, _KEY_NAME, "signing key file", 4096, uid)
    try:
        secret, form = key_from_bytes(data)
    except ValueError as exc:
        # The message says what is wrong with the form, never what the file holds.
        expected = "expected 32 raw bytes, 64 hex characters or a passphrase"
        raise ConfigError(str(file), _KEY_NAME, f"{expected} ({exc})") from None
    return SigningKey(file, form, secret)


def state_directory(config_file: Path | None) -> Path:
    """Where the signing timestamp is kept unless ``[mavlink] signing_state_dir`` says:
    systemd's ``$STATE_DIRECTORY``, else the config file's folder (as for recordings)."""
    state = os.environ.get("STATE_DIRECTORY", "").split(":")[0]
    if state:
        return Path(state)
    return config_file.parent if config_file is not None else Path.cwd()
