"""The decoder's counts per input message, as the replay summary, the report, the daemon's summary line and
``check-config --log`` show them: frames seen, accepted, dropped and why, absences, and the inputs each
message feeds (what a missing message disables).

A message is judged by what happened to its frames (:func:`message_problems`): *never decoded* (no frame of
it on the bus, or every one dropped) or *dropped for more than* a share of its frames (``replay
--max-drop-pct``). Each problem names the message, the reason and the inputs affected.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Final

from estimatord.io.frame_supervisor import DROP_KINDS

if TYPE_CHECKING:
    from estimatord.config import Config

#: Default of ``replay --max-drop-pct``: a message whose frames are dropped more often than this fails.
DEFAULT_MAX_DROP_PCT: Final = 5.0

#: The per-message kinds shown (the reasons a frame or one of its values was refused, and absences), in
#: the order a table lists them.
SHOWN_KINDS: Final[tuple[str, ...]] = (
    "bad_checksum",
    "wrong_dlc",
    "counter_stuck",
    "counter_jump",
    "counter_invalid",
    "frames_lost",
    "remote_frame",
    "decode_error",
    "out_of_range",
    "not_available",
    "quality",
    "unmapped_value",
    "timeout",
)


@dataclass
class MessageDiagnosis:
    """One input message's figures: ``frames`` on the bus (accepted + dropped), ``faults`` the non-zero
    counts of :data:`SHOWN_KINDS`, ``inputs`` the inputs it feeds."""

    name: str
    frames: int
    accepted: int
    dropped: int
    faults: dict[str, int] = field(default_factory=dict)
    inputs: list[str] = field(default_factory=list)

    @property
    def drop_pct(self) -> float:
        return 100.0 * self.dropped / self.frames if self.frames else 0.0

    @property
    def never_decoded(self) -> bool:
        return self.accepted == 0

    def main_drop(self) -> str:
        """The kind that dropped most of its frames ("" if none was dropped)."""
        kinds = {k: self.faults.get(k, 0) for k in DROP_KINDS if self.faults.get(k, 0)}
        return max(kinds, key=lambda k: kinds[k]) if kinds else ""

    def as_dict(self) -> dict[str, Any]:
        return {
            "frames": self.frames,
            "accepted": self.accepted,
            "dropped": self.dropped,
            "drop_pct": round(self.drop_pct, 3),
            "faults": dict(self.faults),
            "inputs": list(self.inputs),
        }


def percent(hi: float = 100.0) -> Callable[[str], float]:
    """An argparse ``type``: a number 0..``hi`` (a percentage option), else a usage error naming it."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = float("nan")
        if not 0.0 <= value <= hi:  # NaN fails too
            raise argparse.ArgumentTypeError(f"must be a number 0..{hi:g}, not {text!r}")
        return value

    return parse


def add_max_drop_argument(p: argparse.ArgumentParser, consequence: str) -> None:
    """``--max-drop-pct`` (replay, check-config): the share of a message's frames that may be dropped."""
    p.add_argument(
        "--max-drop-pct",
        type=percent(),
        default=DEFAULT_MAX_DROP_PCT,
        metavar="PCT",
        help=f"a mapped message with more than PCT %% of its frames dropped (checksum, length, counter) "
        f"{consequence} (default {DEFAULT_MAX_DROP_PCT:g})",
    )


def judge_decoder(decoder: Any, config: Config, max_drop_pct: float, summary: dict[str, Any]) -> list[str]:
    """At the end of the frames (the absences still open are counted): see :func:`judge_counters`."""
    decoder.close()
    return judge_counters(decoder.message_counters, config, max_drop_pct, summary)


def judge_counters(
    message_counters: Mapping[str, Mapping[str, int]], config: Config, max_drop_pct: float,
    summary: dict[str, Any],
) -> list[str]:
    """Every message's figures into ``summary["messages"]`` (:meth:`MessageDiagnosis.as_dict`, worst
    first), and the problems (:func:`message_problems`), returned and, when there are any, in
    ``summary["input_problems"]``. A configured input message without counts was never seen."""
    inputs = inputs_by_message(config)
    counts = {name: message_counters.get(name, {}) for name in inputs}
    diagnoses = diagnose(counts, inputs)
    summary["messages"] = {d.name: d.as_dict() for d in diagnoses}
    problems = message_problems(diagnoses, max_drop_pct)
    if problems:
        summary["input_problems"] = problems
    return problems


def inputs_by_message(config: Config) -> dict[str, list[str]]:
    """Input message -> the inputs mapped to it (in the configuration's order)."""
    out: dict[str, list[str]] = {m.name: [] for m in config.input_messages()}
    for name, mapping in config.inputs.items():
        out.setdefault(mapping.message, []).append(name)
    return out


def diagnose(
    message_counters: Mapping[str, Mapping[str, int]], inputs: Mapping[str, list[str]]
) -> list[MessageDiagnosis]:
    """Every message's figures, worst first (never decoded, then by drop share, then by fault count)."""
    out = []
    for name, c in message_counters.items():
        dropped = sum(c.get(k, 0) for k in DROP_KINDS)
        accepted = c.get("rx", 0)
        faults = {k: c.get(k, 0) for k in SHOWN_KINDS if c.get(k, 0)}
        frames = accepted + dropped
        out.append(MessageDiagnosis(name, frames, accepted, dropped, faults, inputs.get(name, [])))
    return sorted(out, key=_severity)


def from_summary(messages: Mapping[str, Mapping[str, Any]]) -> list[MessageDiagnosis]:
    """The diagnoses back from a summary's ``messages`` (:meth:`MessageDiagnosis.as_dict`), worst first."""
    out = [
        MessageDiagnosis(
            name,
            int(m["frames"]),
            int(m["accepted"]),
            int(m["dropped"]),
            dict(m["faults"]),
            list(m["inputs"]),
        )
        for name, m in messages.items()
    ]
    return sorted(out, key=_severity)


def _severity(d: MessageDiagnosis) -> tuple[int, float, int, str]:
    return (0 if d.never_decoded else 1, -d.drop_pct, -sum(d.faults.values()), d.name)


def why_never_decoded(d: MessageDiagnosis) -> str:
    """Why no frame of ``d`` was accepted, in words."""
    if d.frames == 0:
        return "absent: no frame with its identifier in the log"
    return f"all {d.frames} frames dropped ({_counts(d.faults, DROP_KINDS)})"


def message_problems(diagnoses: Iterable[MessageDiagnosis], max_drop_pct: float) -> list[str]:
    """One sentence per message that was never decoded or dropped more than ``max_drop_pct`` % of its
    frames: the message, the reason, the inputs affected."""
    out = []
    for d in diagnoses:
        affects = f"; disables {', '.join(d.inputs)}" if d.inputs else ""
        if d.never_decoded:
            out.append(f"input message {d.name} never decoded: {why_never_decoded(d)}{affects}")
        elif d.drop_pct > max_drop_pct:
            out.append(
                f"input message {d.name}: {d.dropped} of {d.frames} frames dropped ({d.drop_pct:.1f} % > "
                f"{max_drop_pct:g} %: {_counts(d.faults, DROP_KINDS)}); affects {', '.join(d.inputs) or '-'}"
            )
    return out


def _counts(faults: Mapping[str, int], kinds: Iterable[str]) -> str:
    """The non-zero counts of ``kinds``: the frames dropped first (the cause), each group largest first."""
    parts = [(k, faults[k]) for k in kinds if faults.get(k, 0)]
    parts.sort(key=lambda kv: (kv[0] not in DROP_KINDS, -kv[1]))
    return ", ".join(f"{k} {n}" for k, n in parts) or "none"


def compact(diagnoses: Iterable[MessageDiagnosis], limit: int = 6) -> str:
    """One line: the messages with any fault, worst first, each with its non-zero counts (largest first);
    "" when nothing was counted."""
    parts = []
    for d in diagnoses:
        if not d.faults and not d.never_decoded:
            continue
        if d.frames == 0:
            parts.append(f"{d.name} absent")
            continue
        counts = _counts(d.faults, SHOWN_KINDS)
        share = f" ({d.drop_pct:.0f} % dropped)" if d.dropped else ""
        parts.append(f"{d.name} {counts}{share}")
    if len(parts) > limit:
        parts = [*parts[:limit], f"... {len(parts) - limit} more"]
    return "; ".join(parts)


def nonzero(diagnoses: Iterable[MessageDiagnosis]) -> dict[str, dict[str, int]]:
    """Message -> its non-zero fault counts, worst message first (the daemon's summary line)."""
    return {d.name: dict(sorted(d.faults.items(), key=lambda kv: -kv[1])) for d in diagnoses if d.faults}
