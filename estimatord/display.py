"""The cockpit display node: estimatord's output frames in, what a driver-facing display may show out.

It receives the mass, gradient and status frames like a production receiver (through
:class:`~estimatord.io.output_decoder.OutputDecoder`: length, E2E checksum, alive counter, timeout of
``timeout_factor`` x cycle time per message) and turns the latest accepted values into a *display state*
that never carries a number the receiver may not trust:

- ``no data``: the frame was never received, or not within its timeout (the sender stopped or the bus is
  down): no value, however recent the last one was.
- ``invalid`` / ``fault``: the sender says the value must not be used (inputs stale, numerical fault), or the
  value field holds the "not available" raw value: no value.
- ``init``: no estimate yet (the value field carries the nominal mass): no value.
- ``converging``, ``valid``, ``held``: the value with its spread; ``held`` means the supervisor is pausing
  adaptation and the last trusted value is shown (the reasons say why); a mass restored from the last drive
  and not yet confirmed is marked ``restored``.

Frames that fail their checks are dropped whole (the state keeps the previous good frame until its timeout)
and counted by kind (``bad_checksum``, ``counter_stuck``, ...): the display flags them.

:func:`display_state` is the pure part (tested without a bus); :func:`run_display` is the receive loop
behind ``estimatord display`` (a refreshing terminal screen, or JSON lines with ``--json``/``--once``).
"""

from __future__ import annotations

import contextlib
import json
import math
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Final, TextIO

import can

from estimatord.input_faults import FRAME_FAULT_KINDS
from estimatord.io.output_decoder import OutputDecoder
from estimatord.vocab.types import DaemonState, EstimateStatus, Reason

#: Decoder counter kinds that mean a received frame was refused (shown as a warning): the same kinds as the
#: daemon's HealthFrameErrors.
REJECT_KINDS: Final = FRAME_FAULT_KINDS

_TRUSTED: Final = {EstimateStatus.CONVERGING, EstimateStatus.VALID, EstimateStatus.HELD}


def reason_names(mask: int) -> list[str]:
    """The names of the supervisor reason bits set in ``mask`` (bits estimatord does not know: ``bitN``)."""
    names = []
    known = 0
    for r in Reason:
        if r is Reason.NONE or r.value == 0:
            continue
        known |= int(r)
        if mask & int(r):
            names.append(str(r.name).lower())
    rest = mask & ~known
    bit = 0
    while rest:
        if rest & 1:
            names.append(f"bit{bit}")
        rest >>= 1
        bit += 1
    return names


def _estimate(values: dict[str, float] | None) -> dict[str, Any]:
    """Display state of one estimate frame's latest values (``OutputDecoder.latest``)."""
    if values is None or values.get("fresh", 0.0) < 0.5:
        return {"state": "no data", "value": None, "std": None}
    st_raw = values.get("status", math.nan)
    try:
        status = EstimateStatus(int(st_raw))
    except (ValueError, OverflowError):
        return {"state": "invalid", "value": None, "std": None}
    value, std = values.get("value", math.nan), values.get("std", math.nan)
    if status not in _TRUSTED:
        return {"state": status.name.lower(), "value": None, "std": None}
    if not math.isfinite(value):
        return {"state": "invalid", "value": None, "std": None}
    return {
        "state": status.name.lower(),
        "value": value,
        "std": std if math.isfinite(std) else None,
    }


def display_state(decoder: OutputDecoder, now: float) -> dict[str, Any]:
    """What the display shows at monotonic time ``now`` (JSON-serialisable; numbers only where usable)."""
    mass_v = decoder.latest("mass", now) if "mass" in decoder.config.outputs else None
    grad_v = decoder.latest("gradient", now) if "gradient" in decoder.config.outputs else None
    stat_v = decoder.latest("status", now) if "status" in decoder.config.outputs else None
    mass = _estimate(mass_v)
    if mass["value"] is not None and mass_v is not None:
        mass["restored"] = bool(mass_v.get("restored", 0.0) >= 0.5)
    grad = _estimate(grad_v)
    status: dict[str, Any]
    if stat_v is None or stat_v.get("fresh", 0.0) < 0.5:
        status = {"state": "no data"}
    else:
        reasons = stat_v.get("reasons", math.nan)
        mask = int(reasons) if math.isfinite(reasons) else 0
        try:
            daemon = DaemonState(int(stat_v.get("daemon_state", math.nan))).name.lower()
        except (ValueError, OverflowError):
            daemon = "unknown"
        cond = stat_v.get("cond_log10", math.nan)
        status = {
            "state": daemon,
            "reasons": mask,
            "reason_names": reason_names(mask),
            "cond_log10": cond if math.isfinite(cond) else None,
            "input_timeout": bool(stat_v.get("input_timeout", 0.0) >= 0.5),
            "frame_errors": bool(stat_v.get("frame_errors", 0.0) >= 0.5),
            "overrun": bool(stat_v.get("overrun", 0.0) >= 0.5),
            "state_restore_failed": bool(stat_v.get("state_restore_failed", 0.0) >= 0.5),
            "input_missing": bool(stat_v.get("input_missing", 0.0) >= 0.5),
        }
    c = decoder.counters
    return {
        "mass": mass,
        "gradient": grad,
        "status": status,
        "rx": c.get("rx", 0),
        "rejected": {k: c[k] for k in REJECT_KINDS if c.get(k, 0)},
    }


# ---------------------------------------------------------------------------------------------------------
# Rendering
# ---------------------------------------------------------------------------------------------------------


def slope_indicator(gradient_pct: float | None, width: int = 9) -> str:
    """A one-line picture of the road: rising to the right uphill, falling downhill, flat within 0.5 %."""
    if gradient_pct is None or not math.isfinite(gradient_pct):
        return "?" * width
    levels = "▁▂▃▄▅▆▇█"
    # Full scale at 20 % (steep enough for any public road): levels rise across the width.
    steep = min(abs(gradient_pct) / 20.0, 1.0)
    if abs(gradient_pct) < 0.5:
        return levels[0] * width
    cells = [
        levels[min(len(levels) - 1, round(steep * (len(levels) - 1) * i / (width - 1)))] for i in range(width)
    ]
    return "".join(cells if gradient_pct > 0 else reversed(cells))


def _num(x: float | None, fmt: str) -> str:
    return "—" if x is None else format(x, fmt)


def render_text(state: dict[str, Any], channel: str = "") -> str:
    """The terminal screen for one display state (plain text; the caller clears the screen)."""
    m, g, s = state["mass"], state["gradient"], state["status"]
    lines = [f"estimatord display  {channel}".rstrip(), ""]
    if m["value"] is not None:
        extra = "  restored, not yet confirmed" if m.get("restored") else ""
        lines.append(
            f"  MASS      {m['value']:7.0f} kg   ± {_num(m['std'], '.0f')} kg   [{m['state']}]{extra}"
        )
    else:
        lines.append(f"  MASS          ----         [{m['state'].upper()}]")
    if g["value"] is not None:
        lines.append(
            f"  GRADIENT  {g['value']:+7.1f} %    ± {_num(g['std'], '.1f')} %    [{g['state']}]"
            f"   {slope_indicator(g['value'])}"
        )
    else:
        lines.append(f"  GRADIENT      ----         [{g['state'].upper()}]")
    lines.append("")
    if s["state"] == "no data":
        lines.append("  estimator: NO DATA (status frame missing)")
    else:
        reasons = ", ".join(s["reason_names"]) or "none (adapting)"
        cond = s["cond_log10"]
        lines.append(f"  estimator: {s['state']}   cond(M) 10^{_num(cond, '.2f')}")
        lines.append(f"  paused by: {reasons}")
        health = ("input_timeout", "input_missing", "frame_errors", "overrun", "state_restore_failed")
        on = [k.replace("_", " ") for k in health if s[k]]
        if on:
            lines.append(f"  health:    {', '.join(on)}")
    if state["rejected"]:
        rej = ", ".join(f"{k} {v}" for k, v in state["rejected"].items())
        lines.append(f"  WARNING: frames rejected: {rej}")
    lines.append(f"  frames accepted: {state['rx']}")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------------------
# The receive loop
# ---------------------------------------------------------------------------------------------------------


def _json_default(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return str(x)


def _clean(x: Any) -> Any:
    """NaN/inf -> None, recursively (JSON lines must be valid JSON)."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_clean(v) for v in x]
    return x


@dataclass(frozen=True)
class _View:
    """Where the receive loop writes and how: ``json`` lines, a ``tty`` screen, or plain text screens."""

    stream: TextIO
    mode: str
    channel: str
    start: float  # the loop's start on its clock: the JSON lines' "t" counts from here
    tty: bool

    @property
    def plain(self) -> bool:
        """Screens into a pipe or a journal (not a terminal)."""
        return self.mode == "screen" and not self.tty

    def t(self, now: float) -> float:
        return round(now - self.start, 4)

    def frame_event(
        self, decoder: OutputDecoder, msg: can.Message, role: str | None, kinds: list[str], now: float
    ) -> None:
        """One JSON line for a received frame: its values if accepted, why not if rejected."""
        if role is not None:
            vals = decoder.latest(role, now) or {}
            rec = {
                "event": "frame",
                "t": self.t(now),
                "role": role,
                "id": msg.arbitration_id,
                "data": bytes(msg.data).hex(),
                "values": vals,
            }
            self.stream.write(json.dumps(_clean(rec)) + "\n")
        elif kinds:
            rejected = {"event": "rejected", "t": self.t(now), "id": msg.arbitration_id, "kinds": kinds}
            self.stream.write(json.dumps(rejected) + "\n")

    def state(self, decoder: OutputDecoder, now: float) -> None:
        """Show the display state at ``now``."""
        state = display_state(decoder, now)
        if self.mode == "json":
            state["t"] = self.t(now)
            self.stream.write(json.dumps(_clean(state), default=_json_default) + "\n")
        elif self.tty:
            self.stream.write("\x1b[H\x1b[2J" + render_text(state, self.channel) + "\n")
        else:
            self.stream.write(render_text(state, self.channel) + "\n\n")
        self.stream.flush()

    def once(self, decoder: OutputDecoder, now: float) -> None:
        """The one JSON state of ``--once`` (no "t")."""
        state = display_state(decoder, now)
        self.stream.write(json.dumps(_clean(state), default=_json_default) + "\n")
        self.stream.flush()


def _receive_frame(decoder: OutputDecoder, msg: can.Message, now: float) -> tuple[str | None, list[str]]:
    """Decode one frame: the role it updated (None: dropped or not an output), the reject kinds it added."""
    before = {k: decoder.counters.get(k, 0) for k in REJECT_KINDS}
    role = decoder.decode(msg, now=now)
    if role is not None:
        return role, []
    return None, [k for k in REJECT_KINDS if decoder.counters.get(k, 0) > before[k]]


def _next_show(next_show: float, now: float, interval_s: float, plain: bool) -> float:
    """The next refresh after one at ``now``: on the interval's grid, restarted after a stall."""
    nxt = next_show + interval_s
    if nxt < now:
        nxt = now + interval_s
    # Not a terminal (a pipe, a journal): a screen a second is plenty.
    return max(nxt, now + 1.0) if plain else nxt


def _on_stop_signals(stop: list[bool]) -> dict[signal.Signals, Any]:
    """SIGINT/SIGTERM set ``stop[0]``; returns the previous handlers, to put back."""

    def _stop(_sig: int, _frm: Any) -> None:
        stop[0] = True

    old = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(ValueError):  # not the main thread (tests): no handlers
            old[sig] = signal.signal(sig, _stop)
    return old


def run_display(
    bus: can.BusABC,
    decoder: OutputDecoder,
    *,
    mode: str = "screen",
    interval_s: float = 0.1,
    duration_s: float | None = None,
    wait_s: float = 2.0,
    frames: bool = False,
    out: TextIO | None = None,
    channel: str = "",
    clock: Callable[[], float] = time.monotonic,
) -> int:
    """Receive and show until SIGINT/SIGTERM, ``duration_s``, or (``mode="once"``) one state.

    ``mode``: ``screen`` (refreshing terminal text), ``json`` (one JSON line per ``interval_s``: the display
    state with ``"t"``, monotonic seconds since start), ``once`` (after every output frame has arrived once,
    or ``wait_s`` passed, one JSON line, then exit: 0 if all frames were received, 1 otherwise).
    ``frames``: in ``json`` mode also one line per received frame (``"event": "frame"`` with its ID, payload
    in hex and decoded values, or ``"event": "rejected"`` with the reason). ``"t"`` is on the same clock as
    the state lines' and as the timeouts, so "no data after timeout" can be checked from the output alone.
    """
    stream = out if out is not None else sys.stdout
    stop = [False]
    old = _on_stop_signals(stop)
    tty = mode == "screen" and bool(getattr(stream, "isatty", lambda: False)())
    view = _View(stream, mode, channel, start=clock(), tty=tty)
    next_show = view.start
    deadline = None if duration_s is None else view.start + duration_s
    roles = [r for r, f in decoder.config.outputs.items() if f.enabled]
    try:
        while not stop[0]:
            now = clock()
            if deadline is not None and now >= deadline:
                break
            msg = bus.recv(timeout=max(0.0, min(next_show - now, 0.05)))
            now = clock()
            if msg is not None:
                role, kinds = _receive_frame(decoder, msg, now)
                if frames and mode == "json":
                    view.frame_event(decoder, msg, role, kinds, now)
            if mode == "once":
                got_all = all(decoder.latest(r, now) is not None for r in roles)
                if got_all or now - view.start >= wait_s:
                    view.once(decoder, now)
                    return 0 if got_all else 1
                continue
            if now >= next_show:
                next_show = _next_show(next_show, now, interval_s, view.plain)
                view.state(decoder, now)
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
    return 0
