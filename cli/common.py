"""What the ``rths`` commands share: argument types that name the flag and the fix, output paths
checked before any work starts, the ground-motion flags, progress (a bar on a terminal, status
lines in a log).

Every check here runs before the long work of a command, so a typo never loses a campaign.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
from pathlib import Path

from rths.errors import UserError, did_you_mean

__all__ = ["RATE_RANGE", "rate", "seed", "positive", "nonnegative", "port", "nonnegative_int", "check_output",
           "parse_pair", "parse_band", "parse_options", "add_record_arguments", "load_scaled_record", "show_progress",
           "Progress", "check_bus", "check_folder", "FORMATTER", "written"]

#: loop rates rths accepts (Hz): a benchmark runs at 4096; below 64 Hz an actuator loop is not one
RATE_RANGE = (64.0, 65536.0)
FORMATTER = argparse.ArgumentDefaultsHelpFormatter


def _number(text: str, flag: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{flag} must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{flag} must be finite, got {text!r}")
    return value


def rate(text: str) -> float:
    """``--rate``: a finite loop rate in :data:`RATE_RANGE`."""
    value = _number(text, "--rate")
    lo, hi = RATE_RANGE
    if not lo <= value <= hi:
        raise argparse.ArgumentTypeError(f"--rate must be between {lo:g} and {hi:g} Hz (the benchmark runs at 4096), got {text}")
    return value


def seed(text: str) -> int:
    """``--seed``: a non-negative integer."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seed must be a non-negative integer, got {text!r}") from None
    if not 0 <= value < 2 ** 32:
        raise argparse.ArgumentTypeError(f"--seed must be between 0 and 2**32 - 1, got {text}")
    return value


def positive(flag: str, unit: str = "", upper: float = math.inf):
    """An argument type: a finite positive number (at most ``upper``)."""
    def parse(text: str) -> float:
        value = _number(text, flag)
        if not 0 < value <= upper:
            bound = f" and at most {upper:g}" if upper < math.inf else ""
            raise argparse.ArgumentTypeError(f"{flag} must be positive{bound}{' ' + unit if unit else ''}, got {text}")
        return value
    return parse


def nonnegative(flag: str, unit: str = "", upper: float = math.inf):
    """An argument type: a finite number >= 0 (at most ``upper``)."""
    def parse(text: str) -> float:
        value = _number(text, flag)
        if not 0 <= value <= upper:
            bound = f" and at most {upper:g}" if upper < math.inf else ""
            raise argparse.ArgumentTypeError(f"{flag} must be >= 0{bound}{' ' + unit if unit else ''}, got {text}")
        return value
    return parse


def port(flag: str):
    """An argument type: a TCP port, 0 (any free one) to 65535."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{flag} must be a port number, got {text!r}") from None
        if not 0 <= value <= 65535:
            raise argparse.ArgumentTypeError(f"{flag} must be 0 (any free port) to 65535, got {text}")
        return value
    return parse


def controller_name(flag: str = "--controller"):
    """An argparse ``type`` for a controller's name, checked against the registry when the flag is
    parsed (not when the parser is built: the registry imports every controller, and scipy.signal
    with them, which every ``rths`` process would pay for at start)."""

    def parse(text: str) -> str:
        from rths.controllers.base import available

        names = sorted(available())
        if text not in names:
            raise argparse.ArgumentTypeError(f"{flag} {text!r} is unknown{did_you_mean(text, names)}; "
                                             f"choose one of: {', '.join(names)}")
        return text

    return parse


def nonnegative_int(flag: str):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{flag} must be a non-negative integer, got {text!r}") from None
        if value < 0:
            raise argparse.ArgumentTypeError(f"{flag} must be >= 0, got {text}")
        return value
    return parse


def check_output(path: str | None, flag: str, suffix: str | None = None) -> Path | None:
    """An output file must be writable (and not a directory) before anything runs.

    With ``suffix`` (e.g. ``".png"``), a name without it gets it: the path returned is the one
    that will be written.
    """
    if path is None:
        return None
    p = Path(path)
    if suffix and p.suffix.lower() != suffix:
        p = p.with_name(p.name + suffix)
    if p.is_dir():
        raise UserError(f"{flag} {path}: is a directory; give a file name")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise UserError(f"{flag} {path}: the directory {parent} does not exist")
    if not os.access(parent, os.W_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise UserError(f"{flag} {path}: not writable")
    return p


def check_folder(path: str | Path | None, flag: str, *, create: bool = True) -> Path | None:
    """An output folder the user named: refused if it is a file or cannot be written, created if
    missing (``create``; without, only checked that it could be), before any work."""
    if path is None:
        return None
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UserError(f"{flag} {path}: is a file, not a folder; give a folder (it is created if missing)")
    ancestor = p
    while not ancestor.exists():
        ancestor = ancestor.parent if ancestor.parent != ancestor else Path(".")
    if not ancestor.is_dir() or not os.access(ancestor, os.W_OK):
        raise UserError(f"{flag} {path}: {ancestor} is not a writable folder")
    if create:
        p.mkdir(parents=True, exist_ok=True)
    return p


def written(path: Path) -> None:
    """Say which file was written (its real name)."""
    print(f"wrote {path}")


def parse_pair(text: str, field: str, kind=float) -> tuple:
    """``"a,b"`` -> (a, b); a clear error naming the option otherwise."""
    try:
        a, b = (kind(v) for v in text.split(","))
    except ValueError:
        raise UserError(f"{field} must be two comma-separated {kind.__name__}s like "
                        f"{'0.1,100' if kind is float else '0,5'}, got {text!r}") from None
    if kind is float and not (math.isfinite(a) and math.isfinite(b)):
        raise UserError(f"{field} must be finite, got {text!r}")
    return a, b


def parse_band(text: str, flag: str, rate_hz: float) -> tuple[float, float]:
    """A frequency band ``F0,F1`` with ``0 < F0 < F1 <=`` the Nyquist frequency of ``rate_hz``."""
    band = parse_pair(text, flag)
    nyquist = 0.5 * rate_hz
    if not 0 < band[0] < band[1] <= nyquist:
        raise UserError(f"{flag} {text}: give F0,F1 with 0 < F0 < F1 <= the Nyquist frequency {nyquist:g} Hz")
    return band


def parse_options(items: list[str]) -> dict:
    """``KEY=VALUE`` strings to a dict; values are read as JSON where they parse (numbers,
    true/false, lists) and kept as strings otherwise."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise UserError(f"--option {item!r} must be KEY=VALUE, e.g. --option tau=0.02")
        try:
            out[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            out[key.strip()] = value
    return out


def add_record_arguments(p: argparse.ArgumentParser, *, duration: bool = True) -> None:
    """``--record``, ``--units``, ``--scale`` (and ``--duration``)."""
    p.add_argument("--record", default="elcentro",
                   help="ground motion: 'elcentro' (built in: El Centro 1940, 3995 samples at 0.02 s, from "
                        "quakeio) or a file: a PEER .AT2 (read in g) or a two-column time,acceleration .csv "
                        "(its header names the units, or --units), e.g. the benchmark's kobe.csv")
    p.add_argument("--units", choices=["g", "m/s2", "cm/s2"], default=None,
                   help="units of a .csv record's acceleration column (default: what its header names; "
                        "rths does not guess between g and m/s2)")
    p.add_argument("--scale", type=positive("--scale", upper=100.0), default=0.4, help="ground-motion scale factor")
    if duration:
        p.add_argument("--duration", type=positive("--duration", "s"), default=None, metavar="S",
                       help="keep the first S seconds of the record (default: all)")


def load_scaled_record(args, *, scale: bool = True):
    """The record the flags name, scaled (and cut to ``--duration``); UserError naming the file.

    ``scale=False`` leaves the scaling to the caller (``rths benchmark`` records the factor).
    """
    from dataclasses import replace

    from rths.structures.ground_motion import load_record

    try:
        record = load_record(args.record, units=args.units) if args.units else load_record(args.record)
    except OSError as exc:
        raise UserError(f"--record {args.record}: {exc.strerror or exc}") from None
    except ValueError as exc:   # a file that is not a record, or whose units it does not name
        text = re.sub(r"pass units=('[^']*'(, |,? or )?)+", "give --units g, m/s2 or cm/s2", str(exc))
        text = re.sub(r"pass units=('[^']*')", lambda m: f"give --units {m.group(1).strip(chr(39))}", text)
        raise UserError(f"--record {args.record}: {text}") from None
    if getattr(args, "duration", None) is not None:
        n = max(2, int(round(args.duration / record.dt)) + 1)
        record = replace(record, accel=record.accel[:n])
    return record.scaled(args.scale) if scale else record


def show_progress(quiet: bool) -> bool:
    """Progress bars only on a terminal, and never with ``--quiet``."""
    return not quiet and sys.stderr.isatty()


class Progress:
    """Long work's progress: a bar on a terminal, otherwise a status line every ``every_s``
    seconds (and at the end) that a log keeps; nothing with ``--quiet``.

    ``Progress("rths campaign", 40, unit="run")`` prints ``rths campaign: 12/40 runs done,
    28 remaining (30 %)``; :meth:`update` takes the count done and, optionally, what is running.
    """

    def __init__(self, prog: str, total: int, *, unit: str = "run", desc: str | None = None, quiet: bool = False,
                 every_s: float = 5.0) -> None:
        self.prog, self.total, self.unit, self.every_s = prog, int(total), unit, every_s
        self.quiet = quiet
        self.done, self.note = 0, ""
        self._last = -math.inf
        self.bar = None
        if not quiet and sys.stderr.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=self.total, unit=unit, file=sys.stderr, desc=desc or prog)

    def update(self, done: int, note: str = "", total: int | None = None) -> None:
        """``done`` units finished (of ``total``, when it changes); ``note``: what runs now."""
        import time

        self.done, self.note = int(done), note
        if total is not None:
            self.total = int(total)
        if self.bar is not None:
            self.bar.total = self.total
            if note:
                self.bar.set_postfix_str(note, refresh=False)
            self.bar.update(self.done - self.bar.n)
        elif not self.quiet:
            now = time.monotonic()
            if now - self._last >= self.every_s or self.done >= self.total:
                self._last = now
                print(self.line(), file=sys.stderr, flush=True)

    def line(self) -> str:
        """The status line: done, remaining, percent, and what runs now."""
        left = max(self.total - self.done, 0)
        pct = 100 * self.done / self.total if self.total else 100.0
        return (f"{self.prog}: {self.done}/{self.total} {self.unit}s done, {left} remaining ({pct:.0f} %)"
                + (f"; {self.note}" if self.note else ""))

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def check_bus(url: str | None, flag: str = "--bus") -> None:
    """A bus URL that can be opened here (a SocketCAN channel the kernel has), before any work."""
    if url is None:
        return
    from rths.bus.can import parse_bus_url, socketcan_available

    try:
        parsed = parse_bus_url(url)
    except ValueError as exc:
        raise UserError(f"{flag}: {exc}") from None
    if parsed.interface == "socketcan" and not socketcan_available(parsed.channel):
        raise UserError(f"{flag} {url}: this host has no SocketCAN interface {parsed.channel} "
                        f"(create one with `ip link add dev {parsed.channel} type vcan`, or use udp:)")
