"""The ArduCopter SITL's dataflash truth reader (landing_target.sim.sitl_truth), on log bytes laid
out as ArduPilot's AP_Logger writes them: FMT records first, then SIM / SIM2 records among others,
the file growing between reads and cut anywhere."""

from __future__ import annotations

import math
import struct
from pathlib import Path

import pytest

from landing_target.sim.sitl_truth import DataflashTruth, stepped_ne

HOME = (-35.363261, 149.165230, 584.0)
# Formats as this ArduPilot writes them (LogStructure.h / SITL.cpp): SIM is QccCfLLffff, SIM2 QdddfffffI.
FORMATS = {
    77: ("SIM", "QccCfLLffff", "TimeUS,Roll,Pitch,Yaw,Alt,Lat,Lng,Q1,Q2,Q3,Q4"),
    251: ("SIM2", "QdddfffffI", "TimeUS,PN,PE,PD,VN,VE,VD,As,ASpdU,UFC"),
    60: ("XKF1", "QBccCfffffffccce", "TimeUS,C,Roll,Pitch,Yaw,VN,VE,VD,dPD,PN,PE,PD,GX,GY,GZ,OH"),
}
STRUCTS = {"Q": "Q", "c": "h", "C": "H", "f": "f", "L": "i", "d": "d", "I": "I", "B": "B", "e": "i"}


def fmt_record(typ: int) -> bytes:
    name, fmt, cols = FORMATS[typ]
    length = 3 + struct.calcsize("<" + "".join(STRUCTS[c] for c in fmt))
    return b"\xa3\x95\x80" + struct.pack("<BB4s16s64s", typ, length, name.encode(), fmt.encode(), cols.encode())


def record(typ: int, *values: float) -> bytes:
    fmt = FORMATS[typ][1]
    return b"\xa3\x95" + bytes([typ]) + struct.pack("<" + "".join(STRUCTS[c] for c in fmt), *values)


def sim_pair(t_us: int, north_m: float, east_m: float) -> bytes:
    """A SIM record with the position cut to 1e-7 degrees toward zero, as the SITL does, and the
    SIM2 record of the same instant with the exact position."""
    dlat = math.degrees(north_m / 6378137.0)
    dlon = math.degrees(east_m / (6378137.0 * math.cos(math.radians(HOME[0]))))
    lat_i, lon_i = int((HOME[0] + dlat) * 1e7), int((HOME[1] + dlon) * 1e7)
    sim = record(77, t_us, 0, 0, 0, HOME[2], lat_i, lon_i, 1.0, 0.0, 0.0, 0.0)
    sim2 = record(251, t_us, north_m, east_m, -0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0)
    other = record(60, t_us, 0, 0, 0, 0, 0.1, 0.2, 0.3, 0.0, 1.0, 2.0, 3.0, 0, 0, 0, 0)
    return other + sim + sim2


def test_the_correction_is_the_stepping_error_and_the_reader_waits_for_cut_records(tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    logs.mkdir()
    path = logs / "00000001.BIN"
    truth = DataflashTruth(logs)
    truth.poll(HOME)  # no log yet: nothing, no error
    assert truth.correction_ne_m is None
    north, east = -2.41234, -2.82687
    data = fmt_record(77) + fmt_record(251) + fmt_record(60) + sim_pair(1_000_000, 0.0, 0.0)
    data += sim_pair(2_000_000, north, east)
    cut = len(data) - 20  # the SITL is in the middle of writing the SIM2 record
    path.write_bytes(data[:cut])
    truth.poll(HOME)
    assert truth.pairs == 1 and truth.latest_ne_m == (0.0, 0.0)
    with path.open("ab") as f:
        f.write(data[cut:])
    truth.poll(HOME)
    assert truth.pairs == 2
    assert truth.latest_ne_m == pytest.approx((north, east), abs=1e-9)
    # The stepped position is up to one 1e-7 degree step (1.1 cm north, 0.9 cm east) short of
    # the exact one; the correction is exactly that shortfall.
    lat = int((HOME[0] + math.degrees(north / 6378137.0)) * 1e7) * 1e-7
    lon = int((HOME[1] + math.degrees(east / (6378137.0 * math.cos(math.radians(HOME[0]))))) * 1e7) * 1e-7
    sn, se = stepped_ne(lat, lon, HOME)
    assert truth.correction_ne_m == pytest.approx((sn - north, se - east), abs=1e-9)
    assert 0.0 < abs(truth.correction_ne_m[0]) < 0.0112 and abs(truth.correction_ne_m[1]) < 0.0092
    assert abs(sn - north) > 1e-4  # this position is not on a step: there is something to correct


def test_garbage_between_records_is_skipped_and_a_sim2_without_its_sim_moves_no_correction(tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    logs.mkdir()
    data = fmt_record(77) + fmt_record(251) + b"\x00\xa3\x17garbage" + sim_pair(5, 1.0, 1.0)
    data += record(251, 9, 3.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0)  # no SIM of TimeUS 9
    (logs / "00000003.BIN").write_bytes(data)
    (logs / "00000002.BIN").write_bytes(b"an older log")
    truth = DataflashTruth(logs)
    truth.poll(HOME)
    assert truth.path is not None and truth.path.name == "00000003.BIN"  # the newest
    assert truth.pairs == 1
    assert truth.latest_ne_m == (3.0, 3.0)
    assert truth.correction_ne_m is not None and abs(truth.correction_ne_m[0]) < 0.012
