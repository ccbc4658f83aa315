"""ArduCopter SITL's own truth to the millimetre, from its dataflash log, for the SITL bridge.

ArduPilot's SITL keeps the vehicle's position in double precision (``Aircraft::position``), but
everything it says over MAVLink goes through a ``Location``: latitude and longitude as int32 in
1e-7 degrees, cut toward zero (``Location::offset_latlng``) and cut again after a double round
trip in ``SIM::sim_state_send``. So SIM_STATE's ``lat_int``/``lon_int`` move in 1.1 cm (north)
and 0.9 cm (east) steps, and against the double-precision position they were -1.1 to +2.2 cm
(north) and -0.9 to +1.8 cm (east) off, at rest as much as in motion (four landings,
/tmp analysis in the h19b report). That is most of a 2 cm budget, twice: the camera was placed at
the stepped position, and the touchdown measured from it. Integrating SIM_STATE's float velocity
instead drifted 5-7 cm over one flight (arrival times are all the bridge has for it).

The SITL writes its dataflash log in its working folder (``logs/NNNNNNNN.BIN``), and each
SIM record (the same stepped latitude and longitude) comes with a SIM2 record of the same
``TimeUS`` holding the double-precision north/east from the SITL's origin (home). Their
difference is the stepping error of that instant: :class:`DataflashTruth` tails the log (a few
times a second; the SITL writes it about 0.1 s late) and gives that difference, which the bridge
subtracts from SIM_STATE's position. The difference only changes when the vehicle crosses a
1 cm cell, so it is exact at rest and near the ground, where it matters.

Records: ``A3 95 <type>`` then the fields; FMT (type 128) records give each type's length and
field formats. Frames: north/east metres from home.
"""

from __future__ import annotations

import logging
import math
import struct
from pathlib import Path

log = logging.getLogger(__name__)

HEAD = b"\xa3\x95"
FMT_TYPE = 128
FMT_LEN = 89
# The dataflash format letters this reader unpacks (ArduPilot's AP_Logger, LogStructure.h).
_STRUCT = {"a": "64s", "b": "b", "B": "B", "g": "e", "h": "h", "H": "H", "i": "i", "I": "I", "f": "f", "n": "4s",
           "N": "16s", "Z": "64s", "c": "h", "C": "H", "e": "i", "E": "I", "L": "i", "d": "d", "M": "b", "q": "q",
           "Q": "Q"}  # fmt: skip
MAX_READ = 1 << 20  # bytes per poll: a log is ~70 kB/s, so only a stall could leave this behind


class _Format:
    def __init__(self, length: int, fmt: str, columns: list[str]) -> None:
        self.length = length
        self.columns = columns
        self.struct = struct.Struct("<" + "".join(_STRUCT.get(c, "") for c in fmt))
        self.ok = all(c in _STRUCT for c in fmt) and self.struct.size == length - 3


class DataflashTruth:
    """Tails the SITL's newest dataflash log; :attr:`correction_ne_m` is SIM's stepped
    north/east minus SIM2's double-precision north/east at the newest pair read (None until one
    has been), in metres, with ``home`` as the origin of the stepped position."""

    def __init__(self, logs_dir: Path) -> None:
        self.logs_dir = logs_dir
        self.path: Path | None = None
        self._pos = 0
        self._formats: dict[int, _Format] = {}
        self._sim: tuple[int, float, float] | None = None  # TimeUS, lat, lng (degrees)
        self.latest_ne_m: tuple[float, float] | None = None  # SIM2: the SITL's own north/east
        self.correction_ne_m: tuple[float, float] | None = None
        self.pairs = 0

    def _find(self) -> Path | None:
        try:
            logs = sorted(p for p in self.logs_dir.glob("*.BIN") if p.is_file())
        except OSError:
            return None
        return logs[-1] if logs else None

    def poll(self, home: tuple[float, float, float]) -> None:
        """Read what the SITL has written since the last poll."""
        if self.path is None:
            self.path = self._find()
            if self.path is None:
                return
            log.info("reading the simulator's truth from %s", self.path)
        try:
            with self.path.open("rb") as f:
                f.seek(self._pos)
                data = f.read(MAX_READ)
        except OSError:
            return
        self._pos += self._parse(data, home)

    def _parse(self, data: bytes, home: tuple[float, float, float]) -> int:
        """Parse whole records from ``data``; returns the bytes consumed (a record cut at the
        end waits for the next poll)."""
        i, n = 0, len(data)
        while i + 3 <= n:
            if data[i : i + 2] != HEAD:
                j = data.find(HEAD, i + 1)  # resynchronise (a torn write)
                if j < 0:
                    return max(i, n - 2)
                i = j
                continue
            typ = data[i + 2]
            if typ == FMT_TYPE:
                if i + FMT_LEN > n:
                    return i
                t, length, name, fmt, cols = struct.unpack_from("<BB4s16s64s", data, i + 3)
                self._formats[t] = _Format(length, fmt.rstrip(b"\0").decode(errors="replace"),
                                           cols.rstrip(b"\0").decode(errors="replace").split(","))  # fmt: skip
                self._formats[t].columns.insert(0, name.rstrip(b"\0").decode(errors="replace"))
                i += FMT_LEN
                continue
            f = self._formats.get(typ)
            if f is None:
                i += 1  # not a record start after all
                continue
            if i + f.length > n:
                return i
            name = f.columns[0]
            if f.ok and name in ("SIM", "SIM2"):
                self._record(name, f, data, i, home)
            i += f.length
        return i

    def _record(self, name: str, f: _Format, data: bytes, i: int, home: tuple[float, float, float]) -> None:
        values = dict(zip(f.columns[1:], f.struct.unpack_from(data, i + 3), strict=False))
        t_us = int(values.get("TimeUS", -1))
        if name == "SIM":
            self._sim = (t_us, float(values["Lat"]) * 1e-7, float(values["Lng"]) * 1e-7)
            return
        pn, pe = float(values["PN"]), float(values["PE"])
        if not (math.isfinite(pn) and math.isfinite(pe)):
            return
        self.latest_ne_m = (pn, pe)
        if self._sim is not None and self._sim[0] == t_us:
            sn, se = stepped_ne(self._sim[1], self._sim[2], home)
            self.correction_ne_m = (sn - pn, se - pe)
            self.pairs += 1


def stepped_ne(lat_deg: float, lon_deg: float, home: tuple[float, float, float]) -> tuple[float, float]:
    """North/east metres of a point from home, as the bridge converts SIM_STATE (equirectangular)."""
    r = 6378137.0
    dn = math.radians(lat_deg - home[0]) * r
    de = math.radians(lon_deg - home[1]) * r * math.cos(math.radians(home[0]))
    return dn, de
