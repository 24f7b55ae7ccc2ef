"""The command-line pieces every command of the project shares (``uav-agent``, ``fleet-launch``,
``net-sweep``, ``safety-campaign``, the tools): a parser whose errors are one line, option
readers that name the option and the value, the peer-link impairment options and the loaders
of ``--scenario`` and ``--key``.

A reader is ``conv(text, option) -> value`` raising ``ValueError("OPTION 'TEXT': why")``;
:func:`typed` turns it into an argparse ``type=``.
"""
from __future__ import annotations

import argparse
import math
import sys

from agent.impairment import ImpairmentConfig, parse_duration, parse_probability


class OneLineParser(argparse.ArgumentParser):
    """argparse whose errors are a single line on stderr, status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def typed(fn, option: str):
    """argparse ``type=`` from a reader ``fn(text, option)`` (module docstring)."""
    def conv(text):
        try:
            return fn(text, option)
        except ValueError as e:     # argparse prefixes "argument OPTION: " itself
            msg = str(e)
            if msg.startswith(option):
                msg = msg[len(option):].lstrip(":").strip()
            raise argparse.ArgumentTypeError(msg) from None
    conv.__name__ = option
    return conv


def int_range(lo: int, hi: int | None = None):
    """Reader of an integer in ``lo..hi`` (``hi`` None: no upper end)."""
    def conv(text, option):
        try:
            v = int(text)
        except ValueError:
            raise ValueError(f"{option} {text!r}: not an integer") from None
        if hi is None and v < lo:
            raise ValueError(f"{option} {text!r}: must be >= {lo}")
        if hi is not None and not lo <= v <= hi:
            raise ValueError(f"{option} {text!r}: must lie in {lo}..{hi}")
        return v
    return conv


def int_at_least(lo: int):
    """Reader of an integer >= ``lo``."""
    return int_range(lo)


def _float(text, option, ok, why: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"{option} {text!r}: not a number") from None
    if not ok(v):
        raise ValueError(f"{option} {text!r}: {why}")
    return v


def finite_positive(text, option) -> float:
    """Reader of a finite number > 0."""
    return _float(text, option, lambda v: math.isfinite(v) and v > 0, "must be a finite number > 0")


def positive(text, option) -> float:
    """Reader of a number > 0 (``inf`` allowed: "never")."""
    return _float(text, option, lambda v: v > 0, "must be > 0")


def finite_seconds(text, option) -> float:
    """Reader of a signed number of seconds within +-3600 (a clock offset)."""
    return _float(text, option, lambda v: math.isfinite(v) and abs(v) <= 3600.0,
                  "must be a finite number of seconds within +-3600")


def window(text, option) -> tuple[float, float]:
    """Reader of a time window ``T0:T1`` (s) with 0 <= T0 < T1."""
    a, sep, b = str(text).partition(":")
    try:
        t0, t1 = float(a), float(b)
    except ValueError:
        raise ValueError(f"{option} {text!r}: expected T0:T1 in seconds, e.g. 60:80") from None
    if not sep or not (math.isfinite(t0) and math.isfinite(t1) and 0 <= t0 < t1):
        raise ValueError(f"{option} {text!r}: expected 0 <= T0 < T1, e.g. 60:80")
    return t0, t1


#: the impairment options: (option, reader, default, help)
IMPAIRMENT_OPTIONS = (
    ("--loss", parse_probability, 0.0, "packet loss probability (0.1 or 10%%)"),
    ("--delay", parse_duration, 0.0, "fixed delay (5ms, 200us, 0.005)"),
    ("--jitter", parse_duration, 0.0, "uniform jitter +/- (1ms)"),
    ("--duplicate", parse_probability, 0.0, None),
    ("--reorder", parse_probability, 0.0, "probability a packet is held --reorder-extra longer"),
    ("--reorder-extra", parse_duration, 0.01, None),
    ("--burst-enter", parse_probability, 0.0, "Gilbert-Elliott P(good->bad) per packet"),
    ("--burst-exit", parse_probability, 1.0, "Gilbert-Elliott P(bad->good) per packet"),
    ("--burst-loss", parse_probability, 1.0, "loss probability in the bad state"),
)


def add_impairment_options(p: argparse.ArgumentParser) -> None:
    """The peer-link impairment options (``uav-agent``, ``fleet-launch``)."""
    g = p.add_argument_group("peer-link impairment (applied by the sender, docs/sitl.md)")
    for option, reader, default, text in IMPAIRMENT_OPTIONS:
        g.add_argument(option, type=typed(reader, option), default=default, help=text)


def impairment_from_args(a: argparse.Namespace) -> ImpairmentConfig:
    """The :class:`~agent.impairment.ImpairmentConfig` of :func:`add_impairment_options`' options."""
    return ImpairmentConfig(loss=a.loss, delay=a.delay, jitter=a.jitter, duplicate=a.duplicate,
                            reorder=a.reorder, reorder_extra=a.reorder_extra,
                            burst_enter=a.burst_enter, burst_exit=a.burst_exit,
                            burst_loss=a.burst_loss)


def scenario_from_args(p, name):
    """The scenario named by ``--scenario``, or a one-line parser error naming it."""
    from agent.scenario import ScenarioError, load_scenario
    try:
        return load_scenario(name)
    except ScenarioError as e:
        p.error(f"--scenario {name!r}: {e}")


def key_from_args(p, path):
    """The key in ``--key PATH`` or None; a bad file is a one-line option error."""
    if path is None:
        return None
    from agent.link.signing import KeyFileError, load_key
    try:
        return load_key(path)
    except KeyFileError as e:
        p.error(f"--key {e}")
