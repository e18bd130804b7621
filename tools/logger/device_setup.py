"""Run a device's set-up plan (``drivers.setup.Plan``, one per device in ``drivers/<device>/setup.py``):
ping, configure and find the baud.

A device is tried at the configured baud first, then at its usual rates in order. At each rate the host
sends the ping and listens: a reply means the device is there and takes commands; valid packets without
a reply mean a unit that streams but does not listen (stuck in streaming mode, or its receive line cut),
which is recorded as it is and not configured. When nothing answers at any rate the port is still
recorded raw at the configured baud.

Replies come back among the streamed packets, so every read goes through the device's host-side decoder
and each frame is shown to the command's ``reply`` test: True is the answer hoped for, False a refusal
(a NAK, a refusing ACK, a read-back that differs), None a frame that says nothing about this command.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

from drivers.frames import Frame
from drivers.setup import Command, Link, Plan, Reply
from drivers.stream import StreamDecoder

__all__ = ["REPLY_TIMEOUT", "TRIES", "Command", "Link", "Plan", "Reply", "SetupResult", "bauds_to_try",
           "configure", "exchange", "probe", "set_up"]

REPLY_TIMEOUT = 0.5  # s a command's answer may take (a unit answers within a few packet periods)
TRIES = 2  # a configuration command lost in line noise is sent once more


# -- running a plan -------------------------------------------------------------------------------------
@dataclass
class SetupResult:
    """What setup found: ``state`` is ``answered`` (takes commands), ``streaming`` (sends valid packets
    but no reply), ``silent``, or ``interrupted`` (the port went away meanwhile); ``steps`` (command,
    outcome) in order."""

    device: str
    baud: int
    state: str
    configured: bool = False
    steps: list[tuple[str, str]] = field(default_factory=list)

    def summary(self, configured_baud: int) -> str:
        where = f"at {self.baud} baud" + ("" if self.baud == configured_baud
                                          else f" (configured {configured_baud})")
        if self.state == "answered":
            done = "configured" if self.configured else "configuration refused or unanswered"
            return f"{self.device}: answered {where}; {done}: " + "; ".join(f"{w} {o}" for w, o in self.steps)
        if self.state == "streaming":
            return f"{self.device}: streams valid packets {where} but does not answer: recorded as it is"
        if self.state == "interrupted":
            return f"{self.device}: port lost during setup ({self.steps[-1][1]}): set up when it returns"
        tried = ", ".join(s for s, _ in self.steps)
        return f"{self.device}: no answer and no valid packets ({tried}): recorded raw at {self.baud} baud"

    def as_dict(self) -> dict[str, object]:
        return {"baud": self.baud, "state": self.state, "configured": self.configured,
                "steps": [list(s) for s in self.steps]}


def _frames(link: Link, decoder: StreamDecoder, until: float) -> Iterator[Frame]:
    while link.clock() < until:
        data, t = link.read()
        if data:
            yield from decoder.feed(data, t)


def exchange(link: Link, cmd: Command, decoder: StreamDecoder, timeout: float = REPLY_TIMEOUT) -> str:
    """Send ``cmd`` and wait for its reply: ``ok``, ``refused`` or ``no reply``."""
    link.send(cmd.data)
    for f in _frames(link, decoder, link.clock() + timeout):
        verdict = cmd.reply(f)
        if verdict is not None:
            return "ok" if verdict else "refused"
    return "no reply"


def probe(link: Link, plan: Plan, baud: int) -> str:
    """At ``baud``: ``answered`` when the ping gets its reply, ``streaming`` when valid packets come
    but no reply, else ``silent``."""
    link.set_baud(baud)
    decoder = plan.decoder(baud)
    link.send(plan.ping.data)
    start = link.clock()
    for f in _frames(link, decoder, start + max(plan.listen, REPLY_TIMEOUT)):
        if plan.ping.reply(f) is not None:
            return "answered"
        if link.clock() - start >= REPLY_TIMEOUT and _streams(decoder):
            return "streaming"
    return "streaming" if _streams(decoder) else "silent"


def _streams(decoder: StreamDecoder) -> bool:
    """Valid packets, and more of them than failed checksums: at a wrong baud a UART delivers noise,
    which a checksum (and a packet's fixed length) almost never lets through."""
    s = decoder.stats
    return s.frames >= 1 and s.frames > s.checksum_errors


def bauds_to_try(plan: Plan, configured: int) -> list[int]:
    """The configured rate, then the device's usual ones in order."""
    return [configured, *(b for b in plan.bauds if b != configured)]


def configure(link: Link, plan: Plan, rate_hz: float, result: SetupResult) -> None:
    """Send ``plan``'s configuration commands, each up to ``TRIES`` times; record each outcome."""
    ok = True
    for cmd in plan.configure(rate_hz):
        outcome = "no reply"
        for _ in range(TRIES):
            outcome = exchange(link, cmd, plan.decoder(result.baud))
            if outcome != "no reply":
                break
        result.steps.append((cmd.what, outcome))
        ok = ok and outcome == "ok"
    result.configured = ok


def set_up(link: Link, plan: Plan, baud: int, rate_hz: float, search: bool = True) -> SetupResult:
    """Find the device (at ``baud``, then, with ``search``, at its usual rates) and configure it to
    ``rate_hz``. The link is left at the baud found, or at ``baud`` when nothing answered."""
    tried: list[tuple[str, str]] = []
    for b in bauds_to_try(plan, baud) if search else [baud]:
        state = probe(link, plan, b)
        tried.append((f"{b}", state))
        if state == "answered":
            result = SetupResult(plan.device, b, state)
            configure(link, plan, rate_hz, result)
            return result
        if state == "streaming":
            return SetupResult(plan.device, b, state, steps=[("ping", "no reply")])
    link.set_baud(baud)
    return SetupResult(plan.device, baud, "silent", steps=tried)

