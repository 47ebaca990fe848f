"""Options and output shared by the commands that talk over UDP (``robot``, ``controller``,
``reach --transport udp``); not a command itself."""

from __future__ import annotations

import argparse
import dataclasses
from typing import TYPE_CHECKING, Any

from needlebot.cli.numbers import number
from needlebot.core.errors import UserError

if TYPE_CHECKING:  # the command's module stays light: `needlebot --help` imports it
    from needlebot.link import ChannelParams


def add_impairment_options(p: argparse.ArgumentParser, direction: str) -> None:
    """``--link``, ``--delay-ms``, ``--jitter-ms``, ``--loss`` of this process's outgoing
    datagrams (``direction``: ``"uplink"`` for the controller, ``"downlink"`` for the robot)."""
    way = "command (uplink)" if direction == "uplink" else "measurement (downlink)"
    p.add_argument(
        "--link",
        default=None,
        metavar="PRESET",
        help=f"impair this process's outgoing datagrams with the {way} direction of a named "
        "link (constant, lan, transatlantic, jittery-250, bursty-150, drift-100-300)",
    )
    p.add_argument("--delay-ms", default=None, help="delay of the outgoing datagrams (ms)")
    p.add_argument("--jitter-ms", default=None, help="uniform jitter, +- this (ms)")
    p.add_argument("--loss", default=None, help="loss probability of an outgoing datagram")


def outgoing_channel(args: argparse.Namespace, direction: str) -> ChannelParams:
    """The channel model of this process's outgoing datagrams from the options: the preset's
    ``direction`` (none: unimpaired), its delay, jitter and loss replaced where given."""
    from needlebot.link import ChannelParams, preset

    base = getattr(preset(args.link), direction) if args.link is not None else ChannelParams()
    changes: dict[str, Any] = {}
    if args.delay_ms is not None:
        changes["delay_ms"] = number(args.delay_ms, "--delay-ms")
    if args.jitter_ms is not None:
        jitter = number(args.jitter_ms, "--jitter-ms")
        changes["jitter_ms"] = jitter
        changes["jitter"] = "uniform" if jitter > 0 else "none"
    if args.loss is not None:
        changes["loss"] = number(args.loss, "--loss")
    try:
        return dataclasses.replace(base, **changes)
    except UserError as exc:
        text = str(exc)
        for key in ("delay_ms", "jitter_ms", "loss"):
            text = text.replace(f"link {key}", "--" + key.replace("_", "-"))
        raise UserError(text) from None


def parse_address(text: str, flag: str) -> tuple[str, int]:
    """``HOST:PORT`` -> (host, port); errors name the flag."""
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise UserError(f"{flag} needs HOST:PORT, got {text!r}")
    p = int(number(port, f"{flag} port", integer=True))
    if not 0 <= p <= 65535:
        raise UserError(f"{flag} port {p} is outside 0..65535")
    return host, p


def print_session(out: dict[str, Any], tolerance_mm: float) -> None:
    """The human-readable lines of a controller session (``reach``'s, with the wire's)."""
    tip = out["tip_m"]
    if "target_m" in out:
        target = out["target_m"]
        print(f"target  ({', '.join(f'{v * 1e3:.3f}' for v in target)}) mm")
        print(
            f"tip     ({', '.join(f'{v * 1e3:.3f}' for v in tip)}) mm after "
            f"{out['duration_s']:g} s with {out['controller']}, as the robot reported it"
        )
        settle = out.get("settle_time_s")
        print(
            f"error   {out['error_m'] * 1e3:.4f} mm; settled within {tolerance_mm:g} mm "
            + (f"at {settle:.3f} s" if settle is not None else "never")
        )
    if out.get("ya_error_std_cm") is not None:
        print(f"y_a     error std {out['ya_error_std_cm']:.4f} cm (controller's clock estimate)")
    pk = out["packets"]
    print(
        f"wire    {pk['sent']} datagrams sent ({pk['impairment_lost']} dropped by the "
        f"impairment), {pk['received']} received, {pk['lost']} measurements lost, "
        f"{pk['malformed']} malformed"
    )
    img = out.get("imaging")
    if img and img["received"]:
        age = img["age_median_ms"]
        print(
            f"imaging {img['received']} tip images received, {img['lost']} lost, "
            f"{img['handed']} handed to the controller"
            + (f", {age:.1f} ms after their capture (median)" if age is not None else "")
        )
    print(
        f"clock   robot - controller {out['clock_offset_estimate_ms']:.3f} ms, drift "
        f"{out['clock_drift_estimate_ppm']:.1f} ppm (estimated)"
    )
    late = out.get("late_steps_fraction")
    if late is not None:
        print(f"robot   {late * 100:.3f} % of physics steps late; {out['watchdog_holds']} holds")
    learned = out.get("delay_estimate_ms")
    if learned is not None:
        print(f"delay   the controller plans through {learned:g} ms")
    if out.get("stopped_early"):
        print(f"note: the run stopped early: {out['stopped_early']}")
