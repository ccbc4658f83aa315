"""Typed, checked access to one TOML table.

Every getter removes the key it reads; :meth:`Table.finish` then reports any key nobody asked
for, so a misspelt key is an error instead of a silently ignored setting. Every error names the
file, the dotted key, the bad value and what is allowed.
"""

from __future__ import annotations

import builtins
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from landing_target.errors import ConfigError

_MISSING: Any = object()


def _show(value: object) -> str:
    try:
        text = repr(value)
    except RecursionError:  # a table nested hundreds deep
        return "(nested too deeply to show)"
    return text if len(text) <= 60 else text[:57] + "..."


class Table:
    """A view of one TOML table with the file it came from and its dotted name."""

    def __init__(self, data: dict[builtins.str, Any], file: Path, prefix: builtins.str = "") -> None:
        self._data = dict(data)
        self.file = file
        self.prefix = prefix

    # -- helpers ---------------------------------------------------------------------------
    def key(self, name: builtins.str) -> builtins.str:
        return f"{self.prefix}.{name}" if self.prefix else name

    def error(self, name: builtins.str, message: builtins.str) -> ConfigError:
        return ConfigError(str(self.file), self.key(name), message)

    def has(self, name: builtins.str) -> builtins.bool:
        return name in self._data

    def _take(self, name: builtins.str, default: Any) -> Any:
        if name in self._data:
            return self._data.pop(name)
        if default is _MISSING:
            raise self.error(name, "is required")
        return default

    def finish(self) -> None:
        """Raise for the first key that no getter consumed."""
        for name, value in self._data.items():
            raise self.error(name, f"unknown key (value {_show(value)})")

    # -- scalars ---------------------------------------------------------------------------
    def str(self, name: builtins.str, default: Any = _MISSING, choices: Sequence[builtins.str] | None = None) -> Any:
        value = self._take(name, default)
        if value is default and default is not _MISSING:
            return value
        if not isinstance(value, str):
            raise self.error(name, f"expected a string, got {_show(value)}")
        if choices is not None and value not in choices:
            raise self.error(name, f"{_show(value)} is not one of {', '.join(choices)}")
        return value

    def bool(self, name: builtins.str, default: Any = _MISSING) -> Any:
        value = self._take(name, default)
        if not isinstance(value, bool):
            raise self.error(name, f"expected true or false, got {_show(value)}")
        return value

    def int(
        self,
        name: builtins.str,
        default: Any = _MISSING,
        min_value: builtins.int | None = None,
        max_value: builtins.int | None = None,
    ) -> Any:
        value = self._take(name, default)
        if value is None and default is None:
            return None
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(name, f"expected an integer, got {_show(value)}")
        self._check_range(name, value, min_value, max_value)
        return value

    def float(
        self,
        name: builtins.str,
        default: Any = _MISSING,
        min_value: builtins.float | None = None,
        max_value: builtins.float | None = None,
        min_exclusive: builtins.bool = False,
    ) -> Any:
        value = self._take(name, default)
        if value is None and default is None:
            return None
        if isinstance(value, bool) or not isinstance(value, int | builtins.float):
            raise self.error(name, f"expected a number, got {_show(value)}")
        value = float(value)
        if not math.isfinite(value):
            raise self.error(name, f"expected a finite number, got {_show(value)}")
        if min_exclusive and min_value is not None and value <= min_value:
            raise self.error(name, f"{value:g} is out of range: must be > {min_value:g}")
        self._check_range(name, value, None if min_exclusive else min_value, max_value)
        return value

    def _check_range(
        self, name: builtins.str, value: builtins.float, lo: builtins.float | None, hi: builtins.float | None
    ) -> None:
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            lo_s = "-inf" if lo is None else f"{lo:g}"
            hi_s = "inf" if hi is None else f"{hi:g}"
            raise self.error(name, f"{value:g} is out of range [{lo_s}, {hi_s}]")

    def floats(self, name: builtins.str, length: builtins.int, default: Any = _MISSING) -> Any:
        value = self._take(name, default)
        if value is default and default is not _MISSING:
            return value
        if (
            not isinstance(value, list)
            or len(value) != length
            or not all(isinstance(v, int | builtins.float) and not isinstance(v, bool) for v in value)
            or not all(math.isfinite(float(v)) for v in value)
        ):
            raise self.error(name, f"expected a list of {length} finite numbers, got {_show(value)}")
        return tuple(float(v) for v in value)

    def ints(
        self, name: builtins.str, default: Any = _MISSING, min_value: builtins.int = 0, max_value: builtins.int = 2**31
    ) -> Any:
        value = self._take(name, default)
        if value is default and default is not _MISSING:
            return tuple(value)
        if not isinstance(value, list) or not all(
            isinstance(v, int) and not isinstance(v, bool) and min_value <= v <= max_value for v in value
        ):
            raise self.error(name, f"expected a list of integers in [{min_value}, {max_value}], got {_show(value)}")
        return tuple(value)

    def keys(self) -> list[builtins.str]:
        """The keys not read yet."""
        return list(self._data)

    def take_rest(self) -> dict[builtins.str, Any]:
        """Every key not read yet, removed (to hand them on to another table's reader)."""
        rest, self._data = self._data, {}
        return rest

    def strs(self, name: builtins.str, default: Any = _MISSING) -> Any:
        value = self._take(name, default)
        if value is default and default is not _MISSING:
            return value
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise self.error(name, f"expected a list of strings, got {_show(value)}")
        return tuple(value)

    def path(self, name: builtins.str, default: Any = _MISSING, must_exist: builtins.bool = True) -> Any:
        """A path, relative to the config file's folder when not absolute."""
        value = self.str(name, default)
        if value is None or (value is default and default is not _MISSING):
            return value
        if "\0" in value:
            raise self.error(name, f"{_show(value)} holds a NUL byte")
        try:
            path = Path(value).expanduser()
            if not path.is_absolute():
                path = (self.file.parent / path).resolve()
        except (RuntimeError, OSError) as exc:  # ~nosuchuser, a symlink loop
            raise self.error(name, f"{_show(value)} is not a usable path ({exc})") from exc
        try:
            exists = path.exists()
        except OSError as exc:  # a name too long, say
            raise self.error(name, f"{_show(value)}: {exc.strerror}") from exc
        if must_exist and not exists:
            raise self.error(name, f"file {_show(value)} not found (looked for {path})")
        return path

    # -- nesting ---------------------------------------------------------------------------
    def table(self, name: builtins.str, required: builtins.bool = False) -> Table:
        value = self._take(name, _MISSING if required else {})
        if not isinstance(value, dict):
            raise self.error(name, f"expected a table, got {_show(value)}")
        return Table(value, self.file, self.key(name))

    def tables(self, name: builtins.str) -> list[Table]:
        value = self._take(name, [])
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise self.error(name, "expected an array of tables ([[...]] entries)")
        return [Table(v, self.file, f"{self.key(name)}[{i}]") for i, v in enumerate(value)]
