"""Ping, configure and find the baud of each device, as tables: per device the commands (made with the
drivers' encoders) and the reply each one expects.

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

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Protocol

from drivers import imu440, kvh, superstar2
from drivers.frames import Frame, MessageFrame
from drivers.imu440.messages import FIELD_PACKET_TYPE, FIELD_RATE_DIVIDER
from drivers.kvh.sentences import ACK as KVH_ACK
from drivers.stream import StreamDecoder
from drivers.superstar2.messages import ACK as SS2_ACK
from drivers.superstar2.messages import KIND as SS2_KIND
from drivers.superstar2.messages import NAV_LLA, VERSION

Reply = Callable[[Frame], bool | None]
REPLY_TIMEOUT = 0.5  # s a command's answer may take (a unit answers within a few packet periods)
TRIES = 2  # a configuration command lost in line noise is sent once more


class Link(Protocol):
    """The port as setup sees it: every read also goes into the capture (the recorder's reader)."""

    def send(self, data: bytes) -> None: ...

    def read(self) -> tuple[bytes, float]: ...

    def set_baud(self, baud: int) -> None: ...

    def clock(self) -> float: ...


@dataclass(frozen=True)
class Command:
    """One host command: what it is for, its bytes, and the test of a reply frame."""

    what: str
    data: bytes
    reply: Reply


@dataclass(frozen=True)
class Plan:
    """How to find and configure one kind of device. ``bauds``: its usual rates, in the order to try;
    ``listen``: how long (s) to listen at one rate for the stream when the ping gets no answer (the
    longest output period of the device, and some); ``configure(rate_hz)``: the commands that set it up."""

    device: str
    bauds: tuple[int, ...]
    listen: float
    ping: Command
    configure: Callable[[float], list[Command]]
    decoder: Callable[[int], StreamDecoder]


# -- IMU-440 -------------------------------------------------------------------------------------------
IMU_BASE_RATE = 100.0  # Hz: field 1 divides it (protocols.md 1.7)
IMU_DIVIDERS = (1, 2, 4, 5, 10, 20, 25, 50)
S1 = int.from_bytes(b"S1", "big")


def _imu_ping(f: Frame) -> bool | None:
    return True if f.kind == "PK" else None


def imu_divider(rate_hz: float) -> int:
    """The IMU-440's rate divider for ``rate_hz`` (100 Hz / divider); ValueError for another rate."""
    for d in IMU_DIVIDERS:
        if abs(IMU_BASE_RATE / d - rate_hz) < 1e-6:
            return d
    rates = ", ".join(f"{IMU_BASE_RATE / d:g}" for d in IMU_DIVIDERS)
    raise ValueError(f"the IMU-440 runs at {rates} Hz, not {rate_hz:g}")


def _imu_configure(rate_hz: float) -> list[Command]:
    wanted = ((FIELD_RATE_DIVIDER, imu_divider(rate_hz)), (FIELD_PACKET_TYPE, S1))  # protocols.md 1.7's order
    ids = tuple(fid for fid, _ in wanted)

    def set_ok(f: Frame) -> bool | None:
        if f.kind == "SF":
            return tuple(f.fields.get("ids", ())) == ids
        return False if f.kind == "NAK" and f.fields.get("type") == "SF" else None

    def read_back(f: Frame) -> bool | None:
        if f.kind == "GF":
            return tuple(f.fields.get("settings", ())) == wanted
        return False if f.kind == "NAK" and f.fields.get("type") == "GF" else None

    sf = MessageFrame("imu440", "SF", None, {"settings": wanted})
    gf = MessageFrame("imu440", "GF", None, {"ids": ids})
    return [Command(f"set S1 at {rate_hz:g} Hz (SF)", imu440.encode(sf), set_ok),
            Command("read back (GF)", imu440.encode(gf), read_back)]


# -- Superstar II ---------------------------------------------------------------------------------------
def _ss2_ack(msg_id: int, also: str | None = None) -> Reply:
    """#126 naming ``msg_id``: its second data byte 0 is accepted, anything else refused (the
    simulator's reading of the undocumented ACK, protocols.md 2.4); or the message ``also`` itself."""
    def test(f: Frame) -> bool | None:
        if f.kind == SS2_KIND[SS2_ACK]:
            data = bytes(f.fields.get("data", b""))
            if data[:1] == bytes([msg_id]):
                return len(data) < 2 or data[1] == 0
        if also is not None and f.kind == also:
            return True
        return None
    return test


def ss2_interval(rate_hz: float) -> bytes:
    """The request's data: none for the receiver's default 1 Hz (gpsd's form), else the output interval
    in whole seconds (protocols.md 2.4, assumed)."""
    if abs(rate_hz - 1.0) < 1e-9:
        return b""
    interval = 1.0 / rate_hz
    if rate_hz > 1.0 or abs(interval - round(interval)) > 1e-6 or not 1 <= round(interval) <= 60:
        raise ValueError(f"the Superstar II sends #20 at 1 Hz or every 2-60 s, not {rate_hz:g} Hz")
    return bytes([round(interval)])


def _ss2_configure(rate_hz: float) -> list[Command]:
    req = superstar2.request(NAV_LLA, ss2_interval(rate_hz))
    return [Command(f"request #20 at {rate_hz:g} Hz", superstar2.encode(req), _ss2_ack(NAV_LLA))]


# -- KVH C100 ---------------------------------------------------------------------------------------------
KVH_RATES = {0.1: 6, 1.0: 60, 10.0: 600}  # Hz -> messages per minute (=r)


def _kvh_command(kind: str, value: object) -> bytes:
    cmd = {"=t": "output", "=r": "messages_per_minute", "=b": "baud"}[kind]
    return kvh.encode(MessageFrame("kvh", kind, None, {cmd: value}))


def _kvh_ack(f: Frame) -> bool | None:
    return True if f.kind == KVH_ACK and isinstance(f, MessageFrame) else None


def kvh_messages_per_minute(rate_hz: float) -> int:
    """``=r``'s value for ``rate_hz`` (the C100 measures 10 times a second)."""
    n = round(rate_hz * 60)
    if not 0 < rate_hz <= 10.0 or abs(n - rate_hz * 60) > 1e-6:
        raise ValueError(f"the KVH compass sends 0.1-10 Hz in whole messages per minute, not {rate_hz:g}")
    return n


def _kvh_configure(rate_hz: float) -> list[Command]:
    n = kvh_messages_per_minute(rate_hz)
    return [Command("NMEA output, $HCHDM (=t,0)", _kvh_command("=t", "nmea"), _kvh_ack),
            Command(f"{rate_hz:g} Hz (=r,{n})", _kvh_command("=r", n), _kvh_ack)]


PLANS = {p.device: p for p in (
    Plan("imu440", (38400, 115200, 57600, 19200, 9600), 0.5,
         Command("ping (PK)", imu440.packet("PK"), _imu_ping), _imu_configure,
         lambda baud: imu440.Decoder(baud)),
    Plan("superstar2", (19200, 9600, 4800, 38400, 57600, 115200), 1.3,
         Command("ping (request #45, version)", superstar2.encode(superstar2.request(VERSION)),
                 _ss2_ack(VERSION, SS2_KIND[VERSION])), _ss2_configure,
         lambda baud: superstar2.Decoder(baud)),
    Plan("kvh", (4800, 9600), 0.5,
         Command("ping (=t,0)", _kvh_command("=t", "nmea"), _kvh_ack), _kvh_configure,
         lambda baud: kvh.Decoder(baud, replies=True)),
)}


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

