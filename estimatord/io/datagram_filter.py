"""The bus's frame filters in the kernel for python-can's ``udp_multicast`` interface, as socketcan has them.

On socketcan the kernel drops every frame whose identifier no filter passes (``CAN_RAW_FILTER``). On
``udp_multicast`` python-can filters in the process, so every datagram on the group costs a ``recvmsg`` and a
msgpack parse before it is thrown away: the daemon's own output frames (the group loops them back to every
member) and, on a full bus, the nine frames in ten that it does not read (issue 15). :func:`attach` gives the
socket a classic BPF program (``SO_ATTACH_FILTER``, Linux) that reads the identifier where python-can's
datagram carries it and drops a frame that no filter's ``can_id``/``can_mask`` passes. It is a pre-filter:
it ignores the filters' ``extended`` key (the process still applies python-can's whole rule,
:mod:`.datagram_rx`), and it passes error frames and anything not laid out as expected, which the process
then reads, counts or skips as before.

The layout is python-can 4.x's (``can/interfaces/udp_multicast/utils.py``, ``pack_message``): a msgpack map
whose first entries are ``timestamp`` (a float64) and ``arbitration_id``, then ``is_extended_id``,
``is_remote_frame`` and ``is_error_frame`` (booleans). :func:`datagram_layout` finds the offsets by packing
probe frames with the installed python-can, and refuses a layout it cannot read.
"""

from __future__ import annotations

import ctypes
import socket
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Final

import can

#: linux/filter.h and asm-generic/socket.h.
SO_ATTACH_FILTER: Final = 26
_LD_W, _LD_H, _LD_B = 0x20, 0x28, 0x30  # BPF_LD | BPF_ABS | size
_TAX, _TXA = 0x07, 0x87  # BPF_MISC: X = A, A = X (X keeps the identifier while A reads the error flag)
_LD_LEN, _AND_K, _JEQ_K, _JGE_K, _RET_K = 0x80, 0x54, 0x15, 0x35, 0x06
_KEEP, _DROP = 0xFFFFFFFF, 0
#: A UDP socket's filter sees the datagram from its UDP header (8 bytes) on.
_UDP_HEADER: Final = 8
_ID_KEY: Final = b"\xaearbitration_id"  # msgpack fixstr(14)
_TRUE: Final = 0xC3
#: msgpack's type byte of an identifier that is not a positive fixint -> its BPF load, the encoding's width.
_TYPED: Final = ((0xCC, _LD_B, 2), (0xCD, _LD_H, 3), (0xCE, _LD_W, 5))
_PROBE_IDS: Final = (0x05, 0x7F, 0x80, 0xFF, 0x100, 0x7FF, 0xFFFF, 0x10000, 0x1FFFFFFF)


@dataclass(frozen=True)
class DatagramLayout:
    """Where python-can's datagram carries a frame's identifier and its error-frame flag."""

    id_at: int  # the identifier's msgpack type byte (a positive fixint is the value itself)
    error_after_id: int  # the error flag's offset from the type byte, for a one-byte (fixint) identifier


def _pack(**fields: Any) -> bytes:
    from can.interfaces.udp_multicast.utils import pack_message

    return bytes(pack_message(can.Message(**fields)))


def _width(can_id: int) -> tuple[int, int | None]:
    """The msgpack encoding of an unsigned ``can_id``: its width in bytes and type byte (None: fixint)."""
    if can_id < 0x80:
        return 1, None
    return next((width, kind) for kind, _load, width in _TYPED if can_id < 1 << 8 * (width - 1))


def datagram_layout() -> DatagramLayout | str:
    """The installed python-can's datagram layout, or why it is not one this filter reads."""
    try:
        plain = _pack(arbitration_id=0x05)
        id_at = plain.index(_ID_KEY) + len(_ID_KEY)
        for can_id in _PROBE_IDS:
            ext = can_id > 0x7FF
            ok, err = _pack(arbitration_id=can_id, is_extended_id=ext), _pack(
                arbitration_id=can_id, is_extended_id=ext, is_error_frame=True
            )
            w, kind = _width(can_id)
            flag = next((i for i, (a, b) in enumerate(zip(ok, err, strict=True)) if a != b), -1)
            value = int.from_bytes(ok[id_at + (w > 1) : id_at + w], "big")
            readable = ok[:id_at] == plain[:id_at] and value == can_id and (kind is None or ok[id_at] == kind)
            if not readable or err[flag] != _TRUE or flag < id_at + w:
                return f"python-can's datagram carries id {can_id:#x} where this filter does not read it"
            error_after_id = flag - id_at - w + 1
            if can_id == _PROBE_IDS[0]:
                first = error_after_id
            elif error_after_id != first:
                return "python-can's datagram moves its error flag other than by the identifier's width"
    except Exception as exc:  # an interface that cannot pack (no msgpack): nothing to filter for
        return f"cannot probe python-can's datagram layout: {exc!r}"
    return DatagramLayout(id_at=_UDP_HEADER + id_at, error_after_id=first)


#: One instruction: (code, k, jt, jf); a conditional jump's targets may be labels (str entries).
_Ins = tuple[int, int, "int | str", "int | str"]


def _assemble(items: Sequence[_Ins | str]) -> list[bytes]:
    """Classic BPF from instructions and labels: a label target becomes the jump's forward offset."""
    at: dict[str, int] = {}
    n = 0
    for item in items:
        if isinstance(item, str):
            at[item] = n
        else:
            n += 1
    out: list[bytes] = []
    for item in items:
        if isinstance(item, str):
            continue
        code, k, jt, jf = item
        here = len(out)
        jt_value, jf_value = (t if isinstance(t, int) else at[t] - here - 1 for t in (jt, jf))
        if not (0 <= jt_value <= 255 and 0 <= jf_value <= 255 and isinstance(k, int)):
            raise ValueError(f"BPF jump out of range at instruction {here}")
        out.append(struct.pack("HBBI", code, jt_value, jf_value, k))
    return out


def _key_check(layout: DatagramLayout) -> list[_Ins | str]:
    """On to "keep" unless the identifier's key stands right before its value (else: not our layout)."""
    key_at = layout.id_at - len(_ID_KEY)
    # A load beyond the datagram's end would end the program with "drop": a shorter one is kept instead.
    longest = layout.id_at + _TYPED[-1][2] + layout.error_after_id
    out: list[_Ins | str] = [(_LD_LEN, 0, 0, 0), (_JGE_K, longest, 0, "keep")]
    for at, n, load in [(0, 1, _LD_B), (1, 4, _LD_W), (5, 4, _LD_W), (9, 4, _LD_W), (13, 2, _LD_H)]:
        out.append((load, key_at + at, 0, 0))
        out.append((_JEQ_K, int.from_bytes(_ID_KEY[at : at + n], "big"), 0, "keep"))
    return out


def _id_branch(layout: DatagramLayout, width: int, load: int | None) -> list[_Ins | str]:
    """The identifier of an encoding ``width`` bytes long into X; an error frame kept; on to the match."""
    value: list[_Ins | str] = [] if load is None else [(load, layout.id_at + 1, 0, 0)]
    flag_at = layout.id_at + width - 1 + layout.error_after_id
    return [*value, (_TAX, 0, 0, 0), (_LD_B, flag_at, 0, 0), (_JEQ_K, _TRUE, "keep", "match")]


def filter_program(layout: DatagramLayout, filters: Sequence[Mapping[str, Any]]) -> list[bytes]:
    """The classic BPF instructions: keep a frame that a filter passes, an error frame, or a datagram not
    laid out as python-can's; drop the rest."""
    program: list[_Ins | str] = [*_key_check(layout), (_LD_B, layout.id_at, 0, 0), (_JGE_K, 0x80, "typed", 0)]
    program += _id_branch(layout, 1, None)  # a positive fixint: the type byte is the identifier
    program.append("typed")
    for i, (kind, _load, _width) in enumerate(_TYPED):
        program.append((_JEQ_K, kind, f"uint{i}", 0 if i < len(_TYPED) - 1 else "keep"))
    for i, (_kind, load, width) in enumerate(_TYPED):
        program += [f"uint{i}", *_id_branch(layout, width, load)]
    program += ["keep", (_RET_K, _KEEP, 0, 0), "match"]
    for f in filters:
        mask = int(f["can_mask"]) & 0x1FFFFFFF
        program += [(_TXA, 0, 0, 0), (_AND_K, mask, 0, 0), (_JEQ_K, int(f["can_id"]) & mask, 0, 1)]
        program.append((_RET_K, _KEEP, 0, 0))
    program.append((_RET_K, _DROP, 0, 0))
    return _assemble(program)


def attach(sock: socket.socket, filters: Sequence[Mapping[str, Any]]) -> str | None:
    """Give ``sock`` the filters' kernel pre-filter. None once attached; otherwise why not (nothing changes:
    the process filters every frame, as without it)."""
    layout = datagram_layout()
    if isinstance(layout, str):
        return layout
    program = filter_program(layout, filters)
    if len(program) > 4096:  # BPF_MAXINSNS
        return f"{len(filters)} filters are more than one classic BPF program holds"
    code = ctypes.create_string_buffer(b"".join(program))
    fprog = struct.pack("HL", len(program), ctypes.addressof(code))
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_ATTACH_FILTER, fprog)
    except OSError as exc:
        return f"the kernel refused the filter: {exc}"
    return None


def filter_in_kernel(
    sock: socket.socket, filters: Sequence[Mapping[str, Any]] | None, log: Any, channel: str
) -> None:
    """:func:`attach`, logged (once per open of the bus): ``udp_kernel_filter``, or a warning saying why
    not, every frame then being read and filtered in the process as before."""
    if filters is None:
        return  # every frame is read: nothing to drop
    problem = attach(sock, filters)
    if problem is None:
        log.info("udp_kernel_filter", channel=channel, filters=len(filters))
    else:
        note = "every frame on the group is read and filtered in the process"
        log.warning("udp_kernel_filter_unavailable", channel=channel, problem=problem, note=note)
