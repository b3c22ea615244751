"""The checksum of one message as the receiver checks it and the encoder applies it (:class:`FrameCheck`).

:class:`CrcChecksum` is the generic CRC: chosen payload bytes (in the order given), an optional data ID
(one, or one per counter value) before or after them, the result written into the CRC signal's bits.
:class:`SumChecksum` wraps an OEM sum (:mod:`estimatord.io.oem_sums`). The profile 2/5 and byte checksums
of :mod:`estimatord.io.e2e` have the same interface.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Protocol

from estimatord.io.crc import BitField, CrcEngine


class FrameCheck(Protocol):
    """What the frame supervisor and the encoder need of a message's checksum."""

    covers: tuple[str, ...]  # non-empty: computed over these signals' raw values (compute_signals)

    def check(self, payload: bytes | bytearray) -> bool: ...

    def apply(self, payload: bytearray) -> bytearray: ...

    def compute_signals(self, raw: Mapping[str, int]) -> int: ...


class _FieldChecksum:
    """A checksum over the payload bytes, kept in one bit field; subclasses give ``compute``."""

    covers: tuple[str, ...] = ()

    def __init__(self, field: BitField, n_bytes: int) -> None:
        self.field = field
        self.n_bytes = n_bytes

    def compute(self, payload: bytes | bytearray) -> int:
        raise NotImplementedError

    def check(self, payload: bytes | bytearray) -> bool:
        return len(payload) == self.n_bytes and self.field.get(payload) == self.compute(payload)

    def apply(self, payload: bytearray) -> bytearray:
        self.field.set(payload, self.compute(payload))
        return payload

    def compute_signals(self, raw: Mapping[str, int]) -> int:
        raise TypeError("this checksum covers payload bytes, not signals")


class CrcChecksum(_FieldChecksum):
    """A CRC over ``byte_indices`` with an optional data ID (``data_ids``: one entry, or one per counter).

    Each data ID is given as the bytes the CRC runs over (prepared once at load); ``counter`` selects the
    entry per frame when there is more than one.
    """

    def __init__(
        self,
        engine: CrcEngine,
        field: BitField,
        n_bytes: int,
        byte_indices: Sequence[int],
        data_ids: Sequence[bytes] = (),
        data_id_first: bool = False,
        counter: BitField | None = None,
        xor_out: int | None = None,
    ) -> None:
        super().__init__(field, n_bytes)
        if len(data_ids) > 1 and (counter is None or len(data_ids) != 1 << counter.length):
            raise ValueError("one data ID per counter value needs the counter and 2^bits data IDs")
        if any(not 0 <= i < n_bytes for i in byte_indices):
            raise ValueError(f"CRC bytes must lie in the {n_bytes}-byte payload")
        self.engine = engine
        self.byte_indices = tuple(byte_indices)
        self.data_ids = tuple(data_ids)
        self.data_id_first = data_id_first
        self.counter = counter
        self.xor_out = engine.params.xor_out if xor_out is None else xor_out  # a preset's per-message XOR

    def compute(self, payload: bytes | bytearray) -> int:
        covered = [payload[i] for i in self.byte_indices]
        engine = self.engine
        if not self.data_ids:
            reg = engine.register(covered)
        else:
            ids = self.data_ids[0] if self.counter is None else self.data_ids[self.counter.get(payload)]
            if self.data_id_first:
                reg = engine.register(covered, engine.register(ids))
            else:
                reg = engine.register(ids, engine.register(covered))
        return engine.finish(reg) ^ engine.params.xor_out ^ self.xor_out


class SumChecksum(_FieldChecksum):
    """An OEM sum ``function(frame_id, payload)`` kept in ``field``."""

    def __init__(
        self, function: Callable[[int, bytes | bytearray], int], frame_id: int, field: BitField, n_bytes: int
    ) -> None:
        super().__init__(field, n_bytes)
        self.function = function
        self.frame_id = frame_id

    def compute(self, payload: bytes | bytearray) -> int:
        return self.function(self.frame_id, payload)
