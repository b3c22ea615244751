"""The configuration's typed sections: frozen dataclasses, their defaults and legal ranges.

:class:`Config` is what :func:`estimatord.config.load_config` returns; the ``estimator``, ``supervisor`` and
``output`` sections are the dataclasses of :mod:`estimatord.vocab.settings`, the vehicle is
:class:`estimatord.vocab.vehicle.VehicleParams`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final

import cantools
import numpy as np

from estimatord.calibration.file import Calibration
from estimatord.io.checksum_presets import PRESETS
from estimatord.io.crc import CrcParams
from estimatord.vocab.settings import EstimatorSettings, OutputSettings, SupervisorSettings
from estimatord.vocab.types import INPUT_INDEX, INPUT_NAMES, N_INPUTS
from estimatord.vocab.vehicle import VehicleParams

DEFAULT_TIMEOUT_FACTOR: Final = 3.0
"""Timeout = factor × cycle time, unless a message overrides it (opendbc uses about 3-5 ×)."""
MIN_TIMEOUT_FACTOR: Final = 1.5
MAX_TIMEOUT_FACTOR: Final = 20.0

MESSAGE_CYCLE_MS: Final = (1.0, 10_000.0)
"""Legal cycle time of a supervised message (``messages.<name>.cycle_time_ms``)."""
OUTPUT_CYCLE_MS: Final = (5.0, 1000.0)
"""Legal cycle time of an output frame (``outputs.<role>.cycle_time_ms``)."""
LOG_FORMATS: Final = ("auto", "json", "console")
LOG_LEVELS: Final = ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL")

CHECKSUM_SCHEMES: Final[tuple[str, ...]] = (
    "e2e-profile2",
    "e2e-profile5",
    "xor8",
    "sum8-complement",
    "crc",
    *PRESETS,
)
"""Checksum schemes the codec implements: :mod:`estimatord.io.e2e`, the generic ``crc``
(:mod:`estimatord.io.crc`) and the carmakers' presets (:mod:`estimatord.io.checksum_presets`)."""


@dataclass(frozen=True)
class BusConfig:
    interface: str = "socketcan"
    channel: str = "can0"
    bitrate: int = 500_000
    fd: bool = False
    data_bitrate: int | None = None  # CAN FD data phase; None = same as bitrate / set by the interface
    #: socketcan's receive queue (SO_RCVBUF; the kernel doubles it, capped by net.core.rmem_max): frames wait
    #: here between ticks. 128 KiB stays under the default rmem_max and holds ~170 frames (~768 B each).
    receive_buffer_bytes: int = 131_072


@dataclass(frozen=True)
class StateConfig:
    path: str = "${STATE_DIRECTORY:-~/.local/state/estimatord}/state.json"
    save_interval_s: float = 60.0
    #: HMAC-SHA256 key for the state file's authenticity ("" = none), e.g.
    #: "${CREDENTIALS_DIRECTORY:-/etc/estimatord}/estimatord-state-key" (systemd's LoadCredential=).
    hmac_key_file: str = ""


@dataclass(frozen=True)
class LoggingConfig:
    format: str = "auto"  # auto (console on a TTY, else JSON), json, console
    level: str = "INFO"
    summary_interval_s: float = 60.0


@dataclass(frozen=True)
class QualityCheck:
    """A quality/validity signal in the same message: the input is NaN unless its raw value is accepted."""

    signal: str
    accept: tuple[int, ...]


@dataclass(frozen=True)
class SignSource:
    """The sign of the value in a separate signal of the same message (VW: ESP_Gierrate + ESP_VZ_Gierrate)."""

    signal: str
    negative: tuple[int, ...]  # raw values of ``signal`` that make the value negative


@dataclass(frozen=True)
class LowBits:
    """A value split over two signals: the mapped signal holds the high bits, ``signal`` the low ``bits``."""

    signal: str
    bits: int


@dataclass(frozen=True)
class InputMapping:
    """How one estimator input is read: ``SI = (DBC physical) · scale + offset`` (or via ``map``).

    ``map`` takes the raw integer of an enum signal to the input's value (e.g. a gear enum -> -1/0/1..n);
    raw values it does not list give NaN. ``invert`` turns a 0/1 flag around (after ``map``).
    ``not_available`` are raw values that mean "no value" (default: the value-table entries named like
    "NotAvailable"/"SNA"/"Init"/"Invalid"/"Fault" in the DBC). ``min``/``max`` bound the SI value, in addition
    to the DBC's own physical range (when the DBC gives one). ``sign`` takes the sign from another signal,
    ``low`` joins the raw bits of two signals, ``fine`` adds a fine-resolution signal (Toyota STEER_FRACTION);
    a multiplexed signal is read from the frames whose multiplexer value the DBC gives it. ``allow_overlap``
    accepts a signal of a message that cantools' strict parser rejects (overlapping signals).
    """

    name: str
    message: str
    signal: str
    scale: float = 1.0
    offset: float = 0.0
    map: Mapping[int, float] | None = None
    invert: bool = False
    quality: QualityCheck | None = None
    not_available: tuple[int, ...] = ()
    min: float | None = None
    max: float | None = None
    sign: SignSource | None = None
    low: LowBits | None = None
    fine: str | None = None
    allow_overlap: bool = False

    @property
    def index(self) -> int:
        return INPUT_INDEX[self.name]


@dataclass(frozen=True)
class CounterConfig:
    signal: str
    max: int  # counter runs 0..max and wraps
    max_lost: int = 1  # a jump by up to max_lost+1 is a lost frame, tolerated; larger jumps are errors


@dataclass(frozen=True)
class ChecksumConfig:
    signal: str
    scheme: str  # one of CHECKSUM_SCHEMES
    data_ids: tuple[int, ...] = ()  # profile 2: 16 (one per counter value); profile 5: 1; crc: 0, 1 or 2^bits
    covers: tuple[str, ...] = ()  # byte checksums only: computed over these signals instead of the bytes
    crc: CrcParams | None = None  # the generic crc scheme's parameters
    byte_indices: tuple[int, ...] = ()  # crc: the payload bytes it runs over, in that order
    data_id_first: bool = False  # crc: the data ID before the bytes (else after)


@dataclass(frozen=True)
class MessageSpec:
    """A supervised message: what the codec needs to accept or reject a frame of it."""

    name: str
    frame_id: int
    is_extended: bool
    dlc: int  # expected payload length in bytes
    cycle_time_s: float
    timeout_s: float
    counter: CounterConfig | None = None
    checksum: ChecksumConfig | None = None
    # J1939 (io/j1939.py): None matches the exact identifier; otherwise the PGN, from this source address
    # or from any (ANY_SOURCE, -1).
    j1939_source: int | None = None


@dataclass(frozen=True)
class OutputFrame:
    """One of estimatord's output frames (``mass``, ``gradient``, ``status``)."""

    role: str
    message: str
    enabled: bool
    cycle_time_s: float
    signals: Mapping[str, str]  # role of the field -> signal name


@dataclass(frozen=True)
class Config:
    path: Path | None  # None: the embedded default
    source: str  # how the file is named in messages
    bus: BusConfig
    dbc_paths: tuple[Path, ...]
    inputs: Mapping[str, InputMapping]
    messages: Mapping[str, MessageSpec]  # every message read (inputs) or written (outputs)
    vehicle: VehicleParams
    estimator: EstimatorSettings
    supervisor: SupervisorSettings
    output: OutputSettings
    outputs: Mapping[str, OutputFrame]
    state: StateConfig
    logging: LoggingConfig
    name: str = ""
    database: cantools.database.can.Database = field(repr=False, compare=False, default=None)  # type: ignore[assignment]
    warnings: tuple[str, ...] = ()
    _fingerprint: str = field(repr=False, default="")
    calibration: Calibration | None = field(repr=False, default=None)  # applied (config/calibration.py)
    base_fingerprint: str = field(repr=False, default="")  # before the calibration: what a calibration names

    @property
    def available(self) -> np.ndarray:
        """Bool vector over INPUT_NAMES: True where the configuration maps the input."""
        avail = np.zeros(N_INPUTS, dtype=bool)
        for name in self.inputs:
            avail[INPUT_INDEX[name]] = True
        return avail

    def disabled_inputs(self) -> list[str]:
        """Inputs the mapping leaves out (whatever depends on them is disabled), in vector order."""
        return [name for name in INPUT_NAMES if name not in self.inputs]

    def fingerprint(self) -> str:
        """Hash of what a learned mass depends on: vehicle parameters, input mapping, DBC contents."""
        return self._fingerprint

    @property
    def state_path(self) -> Path:
        return Path(self.state.path)

    def input_messages(self) -> list[MessageSpec]:
        names = dict.fromkeys(m.message for m in self.inputs.values())
        return [self.messages[n] for n in names]
