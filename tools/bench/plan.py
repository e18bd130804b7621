"""Test plans: a TOML file saying what to replay, which faults to inject, which unit to start and what
to check of its outputs (docs/bench.md#plans). Every key is optional where the command line gives it.

A mistake is one line (``UserError``): a key nobody reads, a fault kind or check rule that does not
exist, a value of the wrong type or out of range; ``check_capture`` adds what needs the capture: a fault
on a device the capture lacks, a fault or a ``from``/``to`` window outside the capture.
"""

from __future__ import annotations

import math
import re
import string
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tools.errors import UserError

SERIAL_DEVICES = ("imu440", "superstar2", "kvh")
CAN = "can"
DEVICES = (*SERIAL_DEVICES, CAN)  # every device the bench plays
OUTPUTS = ("out-can",)  # the unit's outputs the bench makes with --ports-dir (and out-NAME of [outputs])
# what a check on a serial output counts: its decoded frames of one type, or any
FRAME_TYPES = ("ImuFrame", "ImuDeltaFrame", "GpsFrame", "HeadingFrame", "MessageFrame")
OUTPUT_KEYS: dict[str, tuple[type, ...]] = {"device": (str,), "baud": (int,), "port": (str,)}
NUM = (int, float)

# fault kind -> (devices it applies to, its own keys and their types)
FAULTS: dict[str, tuple[tuple[str, ...], dict[str, tuple[type, ...]]]] = {
    "gps-outage": (("superstar2",), {}),
    "silence": (DEVICES, {}),
    "corrupt": (SERIAL_DEVICES, {"rate": NUM}),
    "garbage": (SERIAL_DEVICES, {"every": NUM, "length": (int,)}),
    "truncate": (SERIAL_DEVICES, {"rate": NUM}),
    "delay": (SERIAL_DEVICES, {"latency": NUM, "jitter": NUM}),
    "clock": (SERIAL_DEVICES, {"ppm": NUM, "step": NUM}),
    "baud": (SERIAL_DEVICES, {"baud": (int,)}),
    "can-drop": ((CAN,), {"rate": NUM}),
    "can-error": ((CAN,), {"rate": NUM}),
    "bus-off": ((CAN,), {}),
    "babble": ((CAN,), {"load": NUM, "id": (int,)}),
}
FAULT_KEYS = {"kind": (str,), "start": NUM, "duration": NUM, "device": (str,), "seed": (int,)}

# what a check's output follows: a stimulus selector -> what it picks
STIMULI = ("imu440", "superstar2", "fix", "kvh")
CHECK_KEYS: dict[str, tuple[type, ...]] = {
    "name": (str,), "output": (str,), "message": (str,), "after": (str,), "match_within": NUM,
    "latency_p50_ms": NUM, "latency_p99_ms": NUM, "latency_max_ms": NUM, "rate_hz": NUM,
    "rate_tolerance": NUM, "max_gap_ms": NUM, "lost_max": (int,), "within_m": NUM,
    "window": (str,), "fault": (str,), "recover_s": NUM, "record": (str,), "duplicated_max": (int,),
    "altered_max": (int,),
}
# a check of the unit's own record (``record``): the keys it takes; its limits are 0 unless given
RECORD_KEYS = ("name", "record", "lost_max", "duplicated_max", "altered_max")
RECORD_LIMITS = ("lost_max", "duplicated_max", "altered_max")
WINDOWS = ("all", "clean", "faults")
UNIT_KEYS: dict[str, tuple[type, ...]] = {"command": (list,), "stop_timeout": NUM, "ready": (str,)}
TOP_KEYS: dict[str, tuple[type, ...]] = {
    "capture": (str,), "ports_dir": (str,), "speed": NUM, "from": NUM, "to": NUM, "loop": (int,),
    "open_timeout": NUM, "faults": (list,), "checks": (list,), "unit": (dict,), "description": (str,),
    "devices": (list,), "outputs": (dict,),
}


@dataclass(frozen=True)
class Fault:
    kind: str
    start: float  # s from the capture's start
    duration: float
    device: str
    seed: int = 0
    params: Mapping[str, Any] = field(default_factory=dict)

    @property
    def end(self) -> float:
        return self.start + self.duration

    def as_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "start": self.start, "duration": self.duration, "device": self.device,
                "seed": self.seed, **self.params}


@dataclass(frozen=True)
class Check:
    name: str
    output: str
    message: str
    after: str | None = None
    match_within: float = 1.0  # s: an output later than this after its stimulus matches none
    limits: Mapping[str, float] = field(default_factory=dict)  # latency_*_ms, rate_hz, max_gap_ms, ...
    rate_tolerance: float = 0.1
    window: str = "all"
    fault: str | None = None
    recover_s: float | None = None
    record: str | None = None  # the unit's capture ({workdir}, {ports}): compared with what was sent


@dataclass(frozen=True)
class SerialOutput:
    """A serial port the unit writes: ``DIR/out-NAME`` with --ports-dir, else ``port``; recorded as
    ``out-NAME``, decoded by ``device``'s decoder when given, at ``baud``."""

    name: str
    device: str | None = None
    baud: int = 115200
    port: str | None = None

    @property
    def output(self) -> str:
        return f"out-{self.name}"


@dataclass(frozen=True)
class Unit:
    command: tuple[str, ...]
    stop_timeout: float = 30.0
    ready: str | None = None  # a file (or a glob) that appears when the unit is ready ({workdir}, {ports})


@dataclass(frozen=True)
class Plan:
    path: Path | None = None
    description: str = ""
    capture: Path | None = None
    ports_dir: Path | None = None
    speed: float | None = None
    start: float | None = None  # "from"
    stop: float | None = None  # "to"
    loop: int | None = None
    open_timeout: float | None = None
    devices: tuple[str, ...] | None = None  # the capture's devices to play (None: all it has)
    faults: tuple[Fault, ...] = ()
    checks: tuple[Check, ...] = ()
    unit: Unit | None = None
    outputs: tuple[SerialOutput, ...] = ()


def _where(path: Path | None) -> str:
    return f"plan {path}" if path else "plan"


def _typed(table: Mapping[str, Any], keys: Mapping[str, tuple[type, ...]], where: str) -> dict[str, Any]:
    for key, value in table.items():
        if key not in keys:
            raise UserError(f"{where}: unknown key {key!r} (known: {', '.join(sorted(keys))})")
        types = keys[key]
        if isinstance(value, bool) or not isinstance(value, types):
            names = " or ".join("number" if t in (int, float) and types == NUM else t.__name__ for t in types)
            raise UserError(f"{where}: {key} must be {names.replace('number or number', 'a number')}, "
                            f"not {value!r}")
        if isinstance(value, float) and not math.isfinite(value):
            raise UserError(f"{where}: {key} must be finite")
    return dict(table)


def load(path: str | Path) -> Plan:
    """Read and check a plan file (relative paths in it are from its folder)."""
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise UserError(f"cannot read plan {path}: {getattr(e, 'strerror', None) or e}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise UserError(f"plan {path} is not valid TOML: {e}") from None
    return parse(data, path)


def parse(data: Mapping[str, Any], path: Path | None = None) -> Plan:
    where = _where(path)
    top = _typed(data, TOP_KEYS, where)
    base = path.parent if path is not None else Path(".")
    for key in ("speed", "open_timeout"):
        if key in top and not top[key] > 0:
            raise UserError(f"{where}: {key} must be positive")
    for key in ("from", "to"):
        if key in top and top[key] < 0:
            raise UserError(f"{where}: {key} must be at least 0")
    if "from" in top and "to" in top and not top["to"] > top["from"]:
        raise UserError(f"{where}: to must be after from")
    if "loop" in top and top["loop"] < 1:
        raise UserError(f"{where}: loop must be at least 1")
    devices = None
    if "devices" in top:
        devices = tuple(top["devices"])
        if not devices or not all(isinstance(d, str) for d in devices):
            raise UserError(f"{where}: devices must be a non-empty list of device names")
        devices = check_devices(devices, where)
    faults = tuple(_fault(f, f"{where}: faults[{i}]") for i, f in enumerate(top.get("faults", [])))
    outputs = tuple(_output(name, t, f"{where}: outputs.{name}")
                    for name, t in top.get("outputs", {}).items())
    checks = tuple(_check(c, f"{where}: checks[{i}]", i, outputs)
                   for i, c in enumerate(top.get("checks", [])))
    names = [c.name for c in checks]
    if len(set(names)) != len(names):
        raise UserError(f"{where}: two checks have the same name")
    kinds = {f.kind for f in faults}
    for c in checks:
        if c.fault is not None and c.fault not in kinds:
            raise UserError(f"{where}: check {c.name!r} is about fault {c.fault!r}, which the plan has not")
    unit = None
    if "unit" in top:
        u = _typed(top["unit"], UNIT_KEYS, f"{where}: unit")
        command = u.get("command", [])
        if not command or not all(isinstance(a, str) for a in command):
            raise UserError(f"{where}: unit.command must be a non-empty list of strings")
        check_command(command, f"{where}: unit.command")
        if "ready" in u:
            check_placeholders(u["ready"], f"{where}: unit.ready", PATH_FIELDS)
        unit = Unit(tuple(command), float(u.get("stop_timeout", 30.0)), u.get("ready"))
    return Plan(path=path, description=top.get("description", ""),
                capture=(base / top["capture"]) if "capture" in top else None,
                ports_dir=(base / top["ports_dir"]) if "ports_dir" in top else None,
                speed=top.get("speed"), start=top.get("from"), stop=top.get("to"), loop=top.get("loop"),
                open_timeout=top.get("open_timeout"), devices=devices, faults=faults, checks=checks,
                unit=unit, outputs=outputs)


def _output(name: str, table: Any, where: str) -> SerialOutput:
    if not isinstance(table, dict):
        raise UserError(f"{where} must be a table ([outputs.{name}])")
    output_name(name, where)
    t = _typed(table, OUTPUT_KEYS, where)
    device = t.get("device")
    if device is not None and device not in SERIAL_DEVICES:
        raise UserError(f"{where}: unknown device {device!r} to decode it (known: "
                        f"{', '.join(SERIAL_DEVICES)})")
    from drivers import registry

    baud = int(t.get("baud", registry.get(device).baud if device else 115200))
    if not 300 <= baud <= 4_000_000:
        raise UserError(f"{where}: baud must be 300 to 4000000")
    return SerialOutput(name, device, baud, t.get("port"))


def output_name(name: str, where: str) -> str:
    """A serial output's name: letters, digits, ``-`` and ``_``; not ``can``."""
    if not name or name == "can" or not all(c.isalnum() or c in "-_" for c in name) or not name.isascii():
        raise UserError(f"{where}: an output's name is letters, digits, - and _ (and not can), not {name!r}")
    return name


def check_devices(names: Any, where: str) -> tuple[str, ...]:
    """A list of devices to play, each a device the bench knows, none twice."""
    for d in names:
        if d not in DEVICES:
            raise UserError(f"{where}: unknown device {d!r} in devices (known: {', '.join(DEVICES)})")
    if len(set(names)) != len(names):
        raise UserError(f"{where}: a device is named twice in devices")
    return tuple(names)


def _fault(table: Any, where: str) -> Fault:
    if not isinstance(table, dict):
        raise UserError(f"{where} must be a table ([[faults]])")
    kind = table.get("kind")
    if kind not in FAULTS:
        raise UserError(f"{where}: unknown fault kind {kind!r} (known: {', '.join(FAULTS)})")
    devices, own = FAULTS[kind]
    t = _typed(table, {**FAULT_KEYS, **own}, f"{where} ({kind})")
    for key in ("start", "duration"):
        if key not in t:
            raise UserError(f"{where} ({kind}): {key} is missing")
    if t["start"] < 0 or not t["duration"] > 0:
        raise UserError(f"{where} ({kind}): start must be at least 0 and duration positive")
    device = t.get("device", devices[0] if len(devices) == 1 else None)
    if device is None:
        raise UserError(f"{where} ({kind}): device is missing (one of {', '.join(devices)})")
    if device not in devices:
        raise UserError(f"{where} ({kind}): device {device!r} cannot have this fault (one of "
                        f"{', '.join(devices)})")
    params = {k: v for k, v in t.items() if k in own}
    top_rate = 1.0 if kind in ("corrupt", "truncate", "can-drop") else 1e6
    if "rate" in params and not 0 <= params["rate"] <= top_rate:
        raise UserError(f"{where} ({kind}): rate must be 0 to {top_rate:g}")
    if "load" in params and not 0 < params["load"] <= 1:
        raise UserError(f"{where} ({kind}): load must be in (0, 1]")
    if "baud" in params and not 300 <= params["baud"] <= 4_000_000:
        raise UserError(f"{where} ({kind}): baud must be 300 to 4000000")
    if kind == "baud" and "baud" not in params:
        raise UserError(f"{where} ({kind}): baud (the device's new line rate) is missing")
    for key in ("every", "length", "latency", "jitter"):
        if key in params and not params[key] > (0 if key in ("every", "length") else -1e-12):
            raise UserError(f"{where} ({kind}): {key} out of range")
    return Fault(kind, float(t["start"]), float(t["duration"]), device, int(t.get("seed", 0)), params)


def _check(table: Any, where: str, i: int, outputs: tuple[SerialOutput, ...] = ()) -> Check:
    if not isinstance(table, dict):
        raise UserError(f"{where} must be a table ([[checks]])")
    t = _typed(table, CHECK_KEYS, where)
    if "record" in t:
        return _record_check(t, where, i)
    for k in RECORD_LIMITS[1:]:
        if k in t:
            raise UserError(f"{where}: {k} needs record (the unit's capture it counts in)")
    output = t.get("output", "out-can")
    known = (*OUTPUTS, *(o.output for o in outputs))
    if output not in known:
        raise UserError(f"{where}: unknown output {output!r} (known: {', '.join(known)})")
    after = t.get("after")
    if after is not None and after not in STIMULI:
        raise UserError(f"{where}: unknown stimulus {after!r} for after (known: {', '.join(STIMULI)})")
    window = t.get("window", "all")
    if window not in WINDOWS:
        raise UserError(f"{where}: unknown window {window!r} (known: {', '.join(WINDOWS)})")
    if "message" not in t:
        raise UserError(f"{where}: message (a J1939 parameter group name such as ARI, or any) is missing")
    from drivers.j1939.pgns import BY_NAME

    serial = next((o for o in outputs if o.output == output), None)
    if serial is not None:
        if serial.device is None:
            raise UserError(f"{where}: output {output} has no device to decode it: checks need its frames")
        if t["message"] != "any" and t["message"] not in FRAME_TYPES:
            raise UserError(f"{where}: unknown message {t['message']!r} for a serial output (known: any, "
                            f"{', '.join(FRAME_TYPES)})")
    elif t["message"] != "any" and t["message"] not in BY_NAME:
        raise UserError(f"{where}: unknown message {t['message']!r} (known: any, {', '.join(BY_NAME)})")
    needs_after = [k for k in ("latency_p50_ms", "latency_p99_ms", "latency_max_ms", "lost_max", "within_m")
                   if k in t]
    if needs_after and after is None:
        raise UserError(f"{where}: {needs_after[0]} needs after (the stimulus the output follows)")
    if "within_m" in t and after != "fix":
        raise UserError(f"{where}: within_m compares positions with the fix: after must be fix")
    limits = {k: float(t[k]) for k in ("latency_p50_ms", "latency_p99_ms", "latency_max_ms", "rate_hz",
                                        "max_gap_ms", "lost_max", "within_m") if k in t}
    for k, v in limits.items():
        if v < 0:
            raise UserError(f"{where}: {k} must be at least 0")
    return Check(t.get("name", f"check-{i}"), output, t["message"], after, float(t.get("match_within", 1.0)),
                 limits, float(t.get("rate_tolerance", 0.1)), window, t.get("fault"),
                 None if "recover_s" not in t else float(t["recover_s"]))


def _record_check(t: Mapping[str, Any], where: str, i: int) -> Check:
    """A check of the unit's own capture against what was sent: frames lost, duplicated, altered."""
    other = [k for k in t if k not in RECORD_KEYS]
    if other:
        raise UserError(f"{where}: {other[0]} is not for a record check (it takes {', '.join(RECORD_KEYS)})")
    check_placeholders(t["record"], f"{where}: record", PATH_FIELDS)
    limits = {k: float(t.get(k, 0)) for k in RECORD_LIMITS}
    for k, v in limits.items():
        if v < 0:
            raise UserError(f"{where}: {k} must be at least 0")
    return Check(t.get("name", f"check-{i}"), "", "", limits=limits, record=t["record"])


# -- the unit's command: placeholders ---------------------------------------------------------------------
PATH_FIELDS = ("python", "ports", "workdir")
BAUD = "baud"  # {baud[DEVICE]}: the line rate the bench plays DEVICE at (bit/s for can)
IF_PLAYED = re.compile(r"\{(\w+)\?(.*)\}", re.DOTALL)  # {DEVICE?TEXT}: TEXT and the next item, or neither
KNOWN = "{python}, {ports}, {workdir}, {baud[DEVICE]}, {DEVICE?FLAG}"


def check_placeholders(text: str, where: str, fields: tuple[str, ...] = (*PATH_FIELDS, BAUD)) -> None:
    """Every ``{...}`` in ``text`` one the bench fills in (``{baud[DEVICE]}`` of a device it knows)."""
    try:
        parsed = list(string.Formatter().parse(text))
    except ValueError as e:
        raise UserError(f"{where}: {text!r}: {e}") from None
    for _, name, _, _ in parsed:
        if name is None:
            continue
        root, _, rest = name.partition("[")
        device = rest.removesuffix("]")
        if root not in fields or (root == BAUD) != bool(rest) or (
                root == BAUD and (not rest.endswith("]") or device not in DEVICES)):
            raise UserError(f"{where}: unknown placeholder {{{name}}} (known: {KNOWN})")


def check_command(command: list[str], where: str) -> None:
    """A unit's command: known placeholders; ``{DEVICE?FLAG}`` of a device the bench knows, followed by
    the item it goes with."""
    for k, item in enumerate(command):
        m = IF_PLAYED.fullmatch(item)
        if m is not None:
            if m[1] not in DEVICES:
                raise UserError(f"{where}: unknown device {m[1]!r} in {item!r} (known: {', '.join(DEVICES)})")
            if k + 1 == len(command):
                raise UserError(f"{where}: {item!r} is last: it goes with the item after it")
            item = m[2]
        check_placeholders(item, where)


def unit_command(command: tuple[str, ...], values: Mapping[str, str], bauds: Mapping[str, int]
                 ) -> list[str]:
    """The command with its placeholders filled in for the devices played (``bauds``: each one's line
    rate): ``{DEVICE?FLAG}`` is FLAG and the item after it when DEVICE is played, neither when not."""
    out: list[str] = []
    skip = False
    for item in command:
        if skip:
            skip = False
            continue
        m = IF_PLAYED.fullmatch(item)
        if m is not None:
            if m[1] not in bauds:
                skip = True
                continue
            item = m[2]
        try:
            out.append(item.format(**values, baud=bauds))
        except KeyError as e:
            raise UserError(f"unit.command: {item!r} names {e.args[0]}, which is not played (give it as "
                            f"{{{e.args[0]}?FLAG}} with its flag)") from None
    return out


def check_capture(plan_: Plan, devices: set[str], span: tuple[float, float]) -> None:
    """What needs the capture: every fault on a device it has and inside it, the window inside it.
    ``span``: (0, seconds) of the capture."""
    where = _where(plan_.path)
    length = span[1] - span[0]
    for i, f in enumerate(plan_.faults):
        if f.device not in devices:
            raise UserError(f"{where}: faults[{i}] ({f.kind}) is on {f.device}, which the capture has not "
                            f"(it has {', '.join(sorted(devices))})")
        if f.start >= length:
            raise UserError(f"{where}: faults[{i}] ({f.kind}) starts at {f.start:g} s, after the capture's "
                            f"end ({length:.1f} s)")
