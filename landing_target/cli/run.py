"""``landing-target run --config FILE``: the companion service (see landing_target.service)."""

from __future__ import annotations

import argparse
import logging
import signal
import threading
from dataclasses import replace
from pathlib import Path
from types import FrameType
from typing import Any

from landing_target.config import load_config
from landing_target.errors import ConfigError

EXIT_OK = 0
EXIT_FAILURE = 1


class _LogFile:
    """A log file that SIGHUP reopens (after logrotate moved it)."""

    def __init__(self, path: Path, origin: str) -> None:
        self._path = path
        self._handler: logging.Handler | None = None
        try:
            self._open()
        except OSError as exc:
            raise ConfigError(origin, "", f"cannot open log file {path} ({exc.strerror})") from exc

    def open(self) -> None:
        try:
            self._open()
        except OSError as exc:  # keep logging to the old file (and the journal)
            logging.getLogger(__name__).error("cannot reopen log file %s: %s", self._path, exc.strerror)

    def _open(self) -> None:
        root = logging.getLogger()
        handler = logging.FileHandler(self._path, encoding="utf-8")
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
        root.addHandler(handler)
        if self._handler is not None:
            root.removeHandler(self._handler)
            self._handler.close()
        self._handler = handler


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser("run", help="run the precision-landing service (camera -> LANDING_TARGET)")
    p.add_argument("--config", required=True, type=Path, help="the TOML config file")
    p.add_argument("--log-file", type=Path, help="also log to this file (reopened on SIGHUP)")
    p.add_argument("--debug-port", type=int, help="serve the annotated debug stream on this port (0 = off)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from landing_target.service.daemon import Daemon

    config = load_config(args.config)
    if args.debug_port is not None:
        config = replace(config, service=replace(config.service, debug_stream_port=args.debug_port))
    root = logging.getLogger()
    if root.level > logging.INFO:
        root.setLevel(logging.INFO)
    log_path = args.log_file or config.service.log_file
    origin = "--log-file" if args.log_file else f"{config.file}: service.log_file"
    log_file = _LogFile(log_path, origin) if log_path is not None else None

    stop = threading.Event()
    hup = threading.Event()

    def on_stop(signum: int, _frame: FrameType | None) -> None:
        logging.getLogger(__name__).warning("%s: stopping", signal.Signals(signum).name)
        stop.set()

    def on_hup(_signum: int, _frame: FrameType | None) -> None:
        hup.set()

    # Installed before the daemon starts anything, so an early SIGTERM still ends cleanly.
    signal.signal(signal.SIGTERM, on_stop)
    signal.signal(signal.SIGINT, on_stop)
    signal.signal(signal.SIGHUP, on_hup)
    daemon = Daemon(config)
    summary = daemon.run(stop, hup, on_hup=log_file.open if log_file is not None else None)
    # An internal failure exits non-zero, so systemd's Restart=on-failure starts it again.
    return EXIT_FAILURE if summary.failed else EXIT_OK
