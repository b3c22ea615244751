"""YAML configuration -> typed, validated :class:`Config`.

One file describes one vehicle: the bus, the DBC files, how every estimator input is read from the DBC
(message, signal, unit conversion, quality signal, enum mapping), per-message supervision (cycle time,
timeout, alive counter, checksum), the vehicle parameters, the estimator/supervisor/output settings, the
output frames, the persisted state and logging.

Validation collects *every* problem before failing: :class:`ConfigError` carries one line per problem, each
naming the file, the dotted key and what is wrong (an unknown message or signal lists the closest names the
DBC has). The ``estimator``, ``supervisor`` and ``output`` sections are built generically from the dataclasses
of :mod:`estimatord.vocab.settings` by field name, so a field added there is a configuration key at once.

Paths (``dbc`` entries, ``state.path``):

* ``${VAR}`` and ``${VAR:-default}`` are expanded from the environment (an unset ``${VAR}`` is an error);
* ``~`` is expanded to the home directory;
* ``builtin:NAME`` is the file ``NAME`` shipped in the package (``estimatord/data/``), e.g.
  ``builtin:estimatord_outputs.dbc`` for estimatord's own output frames;
* any other relative path is relative to the directory of the YAML file (not the working directory).
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import itertools
import json
import math
import os
import re
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Final

import cantools
import numpy as np
import yaml

from estimatord.vocab.settings import EstimatorSettings, OutputSettings, SupervisorSettings
from estimatord.vocab.types import ESTIMATORS, INPUT_INDEX, INPUT_NAMES, N_INPUTS
from estimatord.vocab.vehicle import VehicleParams

DEFAULT_TIMEOUT_FACTOR: Final = 3.0
"""Timeout = factor × cycle time, unless a message overrides it (opendbc uses about 3-5 ×)."""
MIN_TIMEOUT_FACTOR: Final = 1.5
MAX_TIMEOUT_FACTOR: Final = 20.0

CHECKSUM_SCHEMES: Final[tuple[str, ...]] = ("e2e-profile2", "e2e-profile5", "xor8", "sum8-complement")
"""Checksum schemes the codec implements (see :mod:`estimatord.io.e2e`)."""

OUTPUT_FRAMES: Final[dict[str, dict[str, str]]] = {
    # output frame -> role -> default signal name in builtin:estimatord_outputs.dbc
    "mass": {"value": "MassValue", "std": "MassStd", "status": "MassStatus", "restored": "MassRestored"},
    "gradient": {"value": "GradientValue", "std": "GradientStd", "status": "GradientStatus"},
    "status": {
        "reasons": "SupervisorReasons",
        "cond_log10": "CondNumberLog10",
        "daemon_state": "DaemonState",
        "input_timeout": "HealthInputTimeout",
        "frame_errors": "HealthFrameErrors",
        "overrun": "HealthOverrun",
        "state_restore_failed": "HealthStateRestore",
        "overrun_count": "OverrunCount",
    },
}
OUTPUT_MESSAGES: Final[dict[str, str]] = {
    "mass": "ESTD_Mass",
    "gradient": "ESTD_Gradient",
    "status": "ESTD_Status",
}

# Value-table entries whose name means "no value": the raw value is a marker, not a measurement.
_NOT_AVAILABLE_RE: Final = re.compile(
    r"^(sna|n/?a|not[ _-]?avail\w*|not[ _-]?valid|invalid|unavailable|init\w*|error|fault\w*|undefined)$",
    re.IGNORECASE,
)
_ENV_RE: Final = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)(?::-([^}]*))?\}")


class ConfigError(Exception):
    """A configuration that cannot be used. ``errors`` holds one message per problem."""

    def __init__(self, errors: Sequence[str]) -> None:
        self.errors = list(errors)
        super().__init__("\n".join(self.errors))


# ---------------------------------------------------------------------------------------------------------
# Typed sections
# ---------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BusConfig:
    interface: str = "socketcan"
    channel: str = "can0"
    bitrate: int = 500_000
    fd: bool = False
    data_bitrate: int | None = None  # CAN FD data phase; None = same as bitrate / set by the interface


@dataclass(frozen=True)
class StateConfig:
    path: str = "${STATE_DIRECTORY:-~/.local/state/estimatord}/state.json"
    save_interval_s: float = 60.0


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
class InputMapping:
    """How one estimator input is read: ``SI = (DBC physical) · scale + offset`` (or via ``map``).

    ``map`` takes the raw integer of an enum signal to the input's value (e.g. a gear enum -> -1/0/1..n);
    raw values it does not list give NaN. ``invert`` turns a 0/1 flag around (after ``map``).
    ``not_available`` are raw values that mean "no value" (default: the value-table entries named like
    "NotAvailable"/"SNA"/"Init"/"Invalid"/"Fault" in the DBC). ``min``/``max`` bound the SI value, in addition
    to the DBC's own physical range (when the DBC gives one).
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
    data_ids: tuple[int, ...] = ()  # profile 2: 16 (one per counter value); profile 5: 1
    covers: tuple[str, ...] = ()  # byte checksums only: computed over these signals instead of the bytes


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


# ---------------------------------------------------------------------------------------------------------
# Loading
# ---------------------------------------------------------------------------------------------------------


def data_path(name: str) -> Path:
    """A file shipped in the package (``estimatord/data/NAME``)."""
    return Path(str(resources.files("estimatord.data").joinpath(name)))


def default_config_path() -> Path:
    return data_path("reference.yaml")


def load_config(path: str | Path | None) -> Config:
    """Load and validate a configuration file (None: the embedded reference vehicle).

    Raises :class:`ConfigError` listing every problem found.
    """
    p = default_config_path() if path is None else Path(path)
    source = str(p) if path is not None else f"{p} (embedded default)"
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError([f"{source}: cannot read: {exc.strerror or exc}"]) from None
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError([f"{source}: not valid YAML: {exc}"]) from None
    return _Loader(source, p.absolute().parent, None if path is None else p).build(raw)


def suggest(name: str, candidates: Sequence[str], n: int = 3) -> str:
    """', did you mean: A, B?' with the closest candidates (difflib), or ''."""
    close = difflib.get_close_matches(name, list(candidates), n=n, cutoff=0.5)
    if not close:
        lowered = {c.lower(): c for c in candidates}
        close = [lowered[c] for c in difflib.get_close_matches(name.lower(), list(lowered), n=n, cutoff=0.5)]
    return f"; closest: {', '.join(close)}" if close else ""


def not_available_raws(signal: cantools.database.can.Signal) -> tuple[int, ...]:
    """Raw values the DBC's value table marks as "no value" (NotAvailable, SNA, Init, Invalid, Fault...)."""
    if not signal.choices:
        return ()
    return tuple(
        int(raw) for raw, label in signal.choices.items() if _NOT_AVAILABLE_RE.match(str(label).strip())
    )


def signal_range(signal: cantools.database.can.Signal) -> tuple[float, float] | None:
    """The DBC's physical range, or None where it gives none ([0|0], as in many production DBCs)."""
    lo, hi = signal.minimum, signal.maximum
    if lo is None or hi is None or (lo == 0 and hi == 0) or hi < lo:
        return None
    return float(lo), float(hi)


_MISSING: Final = object()


class _Loader:
    """Builds a Config, collecting every error instead of stopping at the first."""

    TOP_KEYS: Final = (
        "name",
        "bus",
        "dbc",
        "inputs",
        "messages",
        "vehicle",
        "estimator",
        "supervisor",
        "output",
        "outputs",
        "state",
        "logging",
    )

    def __init__(self, source: str, base_dir: Path, path: Path | None) -> None:
        self.source = source
        self.base_dir = base_dir
        self.path = path
        self.errors: list[str] = []
        self.warnings: list[str] = []
        self.db = cantools.database.can.Database(strict=False)

    # -- messages ------------------------------------------------------------------------------------------
    def err(self, key: str, problem: str) -> None:
        self.errors.append(f"{self.source}: {key}: {problem}")

    def warn(self, key: str, problem: str) -> None:
        self.warnings.append(f"{self.source}: {key}: {problem}")

    # -- generic helpers -----------------------------------------------------------------------------------
    def section(self, raw: Mapping[str, Any], key: str, required: bool = False) -> Mapping[str, Any]:
        value = raw.get(key, _MISSING)
        if value is _MISSING or value is None:
            if required:
                self.err(key, "missing required section")
            return {}
        if not isinstance(value, Mapping):
            self.err(key, f"must be a mapping, got {type(value).__name__}")
            return {}
        return value

    def check_keys(self, mapping: Mapping[str, Any], allowed: Sequence[str], key: str) -> None:
        for k in mapping:
            if not isinstance(k, str) or k not in allowed:
                self.err(f"{key}.{k}" if key else str(k), f"unknown key{suggest(str(k), allowed)}")

    def coerce(self, value: Any, tp: Any, key: str) -> Any:
        """Check and convert a YAML value to a field type; on error record it and return _MISSING."""
        origin = typing.get_origin(tp)
        if origin in (types.UnionType, typing.Union):
            args = typing.get_args(tp)
            if value is None and type(None) in args:
                return None
            inner = [a for a in args if a is not type(None)]
            return self.coerce(value, inner[0], key)
        if tp is bool:
            if isinstance(value, bool):
                return value
            self.err(key, f"must be true or false, got {value!r}")
            return _MISSING
        if tp is int:
            if isinstance(value, int) and not isinstance(value, bool):
                return value
            self.err(key, f"must be an integer, got {value!r}")
            return _MISSING
        if tp is float:
            if isinstance(value, int | float) and not isinstance(value, bool):
                if not math.isfinite(float(value)):
                    self.err(key, f"must be a finite number, got {value!r}")
                    return _MISSING
                return float(value)
            self.err(key, f"must be a number, got {value!r}")
            return _MISSING
        if tp is str:
            if isinstance(value, str):
                return value
            self.err(key, f"must be a string, got {value!r}")
            return _MISSING
        if origin is tuple:
            args = typing.get_args(tp)
            if not isinstance(value, list | tuple):
                self.err(key, f"must be a list, got {value!r}")
                return _MISSING
            item_tp = args[0]
            items = [self.coerce(v, item_tp, f"{key}[{i}]") for i, v in enumerate(value)]
            return _MISSING if any(v is _MISSING for v in items) else tuple(items)
        if origin is typing.Literal:
            choices = typing.get_args(tp)
            if value in choices:
                return value
            self.err(key, f"must be one of {', '.join(map(repr, choices))}, got {value!r}")
            return _MISSING
        if isinstance(tp, type) and isinstance(value, tp):
            return value  # a field type this loader does not know specially: accept its own instances
        self.err(key, f"cannot be set from YAML value {value!r} (field type {tp!r})")
        return _MISSING

    def build_dataclass(
        self, cls: type, raw: Mapping[str, Any], key: str, kwargs: dict[str, Any] | None = None
    ) -> Any:
        """Build a frozen dataclass by field name; unknown, missing, mistyped keys -> errors.

        ``kwargs`` (if given) receives every value that passed its type check, so that callers can go on
        validating the good fields of a section that has bad ones.
        """
        hints = typing.get_type_hints(cls)
        fields = {f.name: f for f in dataclasses.fields(cls)}
        self.check_keys(raw, list(fields), key)
        if kwargs is None:
            kwargs = {}
        ok = True
        for name, f in fields.items():
            if name in raw:
                v = self.coerce(raw[name], hints[name], f"{key}.{name}")
                if v is _MISSING:
                    ok = False
                else:
                    kwargs[name] = v
            elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                self.err(f"{key}.{name}", "missing required key")
                ok = False
        if not ok:
            return None
        try:
            return cls(**kwargs)
        except (TypeError, ValueError) as exc:
            self.err(key, str(exc))
            return None

    def expand_path(self, value: Any, key: str) -> Path | None:
        if not isinstance(value, str) or not value:
            self.err(key, f"must be a path string, got {value!r}")
            return None
        text = self.expand_env(value, key)
        if text is None:
            return None
        if text.startswith("builtin:"):
            return data_path(text.removeprefix("builtin:"))
        p = Path(text).expanduser()
        return p if p.is_absolute() else self.base_dir / p

    def expand_env(self, value: str, key: str) -> str | None:
        missing: list[str] = []

        def repl(m: re.Match[str]) -> str:
            var, default = m.group(1), m.group(2)
            if var in os.environ and os.environ[var] != "":
                return os.environ[var]
            if default is not None:
                return default
            missing.append(var)
            return ""

        out = _ENV_RE.sub(repl, value)
        if missing:
            self.err(key, f"environment variable {', '.join(missing)} is not set (use ${{VAR:-default}})")
            return None
        return out

    # -- sections ------------------------------------------------------------------------------------------
    def build(self, raw: Any) -> Config:
        if not isinstance(raw, Mapping):
            raise ConfigError([f"{self.source}: the file must be a YAML mapping of sections"])
        self.check_keys(raw, self.TOP_KEYS, "")
        name = raw.get("name", "")
        if not isinstance(name, str):
            self.err("name", "must be a string")
            name = ""

        bus = self.build_dataclass(BusConfig, self.section(raw, "bus"), "bus")
        dbc_paths = self.load_dbcs(raw.get("dbc"))
        vehicle = self.build_vehicle(self.section(raw, "vehicle", required=True))
        estimator = self.build_dataclass(EstimatorSettings, self.section(raw, "estimator"), "estimator")
        if estimator is not None and estimator.method not in ESTIMATORS:
            self.err(
                "estimator.method", f"unknown method {estimator.method!r}; one of {', '.join(ESTIMATORS)}"
            )
        if estimator is not None and not estimator.rate_hz > 0:
            self.err("estimator.rate_hz", "must be positive")
        supervisor = self.build_dataclass(SupervisorSettings, self.section(raw, "supervisor"), "supervisor")
        output = self.build_dataclass(OutputSettings, self.section(raw, "output"), "output")
        state = self.build_dataclass(StateConfig, self.section(raw, "state"), "state")
        if state is not None:
            sp = self.expand_path(state.path, "state.path")
            state = dataclasses.replace(state, path=str(sp)) if sp is not None else None
        logging_cfg = self.build_dataclass(LoggingConfig, self.section(raw, "logging"), "logging")
        if logging_cfg is not None:
            if logging_cfg.format not in ("auto", "json", "console"):
                self.err("logging.format", f"must be auto, json or console, got {logging_cfg.format!r}")
            if logging_cfg.level.upper() not in ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL"):
                self.err("logging.level", f"unknown level {logging_cfg.level!r}")

        db_ok = bool(dbc_paths) and len(self.db.messages) > 0
        msg_overrides = self.section(raw, "messages")
        inputs = self.build_inputs(self.section(raw, "inputs", required=True), db_ok)
        outputs = self.build_outputs(self.section(raw, "outputs"), db_ok)
        used = dict.fromkeys([m.message for m in inputs.values()] + [o.message for o in outputs.values()])
        messages = self.build_messages(msg_overrides, list(used), db_ok)

        if self.errors:
            raise ConfigError(self.errors)
        assert bus is not None and vehicle is not None and estimator is not None
        assert supervisor is not None and output is not None and state is not None and logging_cfg is not None
        cfg = Config(
            path=self.path,
            source=self.source,
            bus=bus,
            dbc_paths=tuple(dbc_paths),
            inputs=inputs,
            messages=messages,
            vehicle=vehicle,
            estimator=estimator,
            supervisor=supervisor,
            output=output,
            outputs=outputs,
            state=state,
            logging=logging_cfg,
            name=name,
            database=self.db,
            warnings=tuple(self.warnings),
            _fingerprint=_fingerprint(vehicle, inputs, dbc_paths),
        )
        return cfg

    def load_dbcs(self, value: Any) -> list[Path]:
        if value is None:
            self.err("dbc", "missing required key (a list of DBC files)")
            return []
        if isinstance(value, str):
            value = [value]
        if not isinstance(value, list) or not value:
            self.err("dbc", "must be a list of DBC file paths")
            return []
        paths: list[Path] = []
        seen_ids: dict[int, str] = {}
        for i, item in enumerate(value):
            key = f"dbc[{i}]"
            p = self.expand_path(item, key)
            if p is None:
                continue
            if not p.is_file():
                self.err(key, f"DBC file not found: {p}")
                continue
            try:
                single = cantools.database.load_file(str(p), database_format="dbc", strict=False)
            except Exception as exc:  # cantools raises many kinds; the message is what matters
                self.err(key, f"cannot load DBC {p}: {exc}")
                continue
            if not isinstance(single, cantools.database.can.Database):
                self.err(key, f"{p} is not a CAN database")
                continue
            for m in single.messages:
                if m.frame_id in seen_ids:
                    self.err(
                        key,
                        f"{p.name}: message {m.name} has frame ID 0x{m.frame_id:X}, "
                        f"already used by {seen_ids[m.frame_id]}",
                    )
                    continue
                seen_ids[m.frame_id] = m.name
            self.db.add_dbc_file(str(p))
            paths.append(p)
        return paths

    def build_vehicle(self, raw: Mapping[str, Any]) -> VehicleParams | None:
        if not raw:
            return None
        d: dict[str, Any] = {}
        v: VehicleParams | None = self.build_dataclass(VehicleParams, raw, "vehicle", d)
        for f in dataclasses.fields(VehicleParams):  # defaults, so that the checks below see every field
            if f.name not in d and f.default is not dataclasses.MISSING:
                d[f.name] = f.default
        bad = len(self.errors)
        positive = (
            "mass_kg",
            "mass_min_kg",
            "mass_max_kg",
            "drag_coefficient",
            "frontal_area_m2",
            "air_density_kg_m3",
            "wheel_radius_m",
            "final_drive_ratio",
            "brake_gain_n_per_bar",
            "reverse_ratio",
        )
        for k in positive:
            if k in d and not d[k] > 0:
                self.err(f"vehicle.{k}", f"must be positive, got {d[k]}")
        for k in ("rolling_resistance", "viscous_loss_n_s_m"):
            if k in d and d[k] < 0:
                self.err(f"vehicle.{k}", f"must not be negative, got {d[k]}")
        masses = [float(d.get(k) or 0.0) for k in ("mass_min_kg", "mass_kg", "mass_max_kg")]
        if all(m > 0 for m in masses) and not masses[0] <= masses[1] <= masses[2]:
            self.err(
                "vehicle",
                "mass bounds inconsistent: need mass_min_kg <= mass_kg <= mass_max_kg, got "
                f"{masses[0]} <= {masses[1]} <= {masses[2]}",
            )
        eta = d.get("driveline_efficiency")
        if eta is not None and not 0 < eta <= 1:
            self.err("vehicle.driveline_efficiency", f"must be in (0, 1], got {eta}")
        c_mu = d.get("rolling_resistance")
        if c_mu is not None and not 0 <= c_mu < 0.1:
            self.err("vehicle.rolling_resistance", f"C_mu must be in [0, 0.1), got {c_mu}")
        ratios = d.get("gear_ratios")
        if ratios is not None:
            if not ratios:
                self.err("vehicle.gear_ratios", "must list at least one gear ratio")
            elif any(r <= 0 for r in ratios):
                self.err("vehicle.gear_ratios", "ratios must be positive")
            elif any(a <= b for a, b in itertools.pairwise(ratios)):
                self.err("vehicle.gear_ratios", "ratios must decrease from first gear to top gear")
            eq = d.get("gear_equivalent_mass_kg") or ()
            if eq and len(eq) != len(ratios):
                self.err(
                    "vehicle.gear_equivalent_mass_kg",
                    f"needs one entry per gear ({len(ratios)}), got {len(eq)}",
                )
        g = d.get("max_gradient_pct")
        if g is not None and not 0 < g <= 100:
            self.err("vehicle.max_gradient_pct", f"must be in (0, 100], got {g}")
        return v if len(self.errors) == bad else None

    def find_message(self, name: Any, key: str) -> cantools.database.can.Message | None:
        if not isinstance(name, str):
            self.err(key, f"must be a message name, got {name!r}")
            return None
        try:
            return self.db.get_message_by_name(name)
        except KeyError:
            names = [m.name for m in self.db.messages]
            self.err(key, f"message {name!r} not in the DBC{suggest(name, names)}")
            return None

    def find_signal(
        self, msg: cantools.database.can.Message, name: Any, key: str
    ) -> cantools.database.can.Signal | None:
        if not isinstance(name, str):
            self.err(key, f"must be a signal name, got {name!r}")
            return None
        for s in msg.signals:
            if s.name == name:
                return s
        elsewhere = [m.name for m in self.db.messages if any(s.name == name for s in m.signals)]
        hint = f"; it is in {', '.join(elsewhere)}" if elsewhere else ""
        self.err(
            key,
            f"signal {name!r} not in message {msg.name}{suggest(name, [s.name for s in msg.signals])}{hint}",
        )
        return None

    def build_inputs(self, raw: Mapping[str, Any], db_ok: bool) -> dict[str, InputMapping]:
        out: dict[str, InputMapping] = {}
        allowed = [f.name for f in dataclasses.fields(InputMapping) if f.name != "name"]
        for name, spec in raw.items():
            key = f"inputs.{name}"
            if name not in INPUT_INDEX:
                self.err(key, f"unknown input{suggest(str(name), INPUT_NAMES)}")
                continue
            if spec is None:
                continue  # explicitly not mapped
            if not isinstance(spec, Mapping):
                self.err(key, "must be a mapping with message and signal (or null: not mapped)")
                continue
            self.check_keys(spec, allowed, key)
            for req in ("message", "signal"):
                if req not in spec:
                    self.err(f"{key}.{req}", "missing required key")
            if "message" not in spec or "signal" not in spec:
                continue
            scale = self.coerce(spec.get("scale", 1.0), float, f"{key}.scale")
            offset = self.coerce(spec.get("offset", 0.0), float, f"{key}.offset")
            invert = self.coerce(spec.get("invert", False), bool, f"{key}.invert")
            lo = self.coerce(spec.get("min"), float | None, f"{key}.min")
            hi = self.coerce(spec.get("max"), float | None, f"{key}.max")
            na = self.coerce(spec.get("not_available", []), tuple[int, ...], f"{key}.not_available")
            if scale is not _MISSING and scale == 0:
                self.err(f"{key}.scale", "must not be zero")
            if lo not in (None, _MISSING) and hi not in (None, _MISSING) and lo >= hi:
                self.err(key, f"min ({lo}) must be below max ({hi})")
            mapping = self.build_enum_map(spec.get("map"), f"{key}.map")
            quality = self.build_quality(spec.get("quality"), f"{key}.quality")
            if not db_ok:
                continue
            msg = self.find_message(spec["message"], f"{key}.message")
            if msg is None:
                continue
            sig = self.find_signal(msg, spec["signal"], f"{key}.signal")
            if sig is None:
                continue
            if quality is not None:
                qsig = self.find_signal(msg, quality.signal, f"{key}.quality.signal")
                if qsig is None:
                    continue
            if _MISSING in (scale, offset, invert, lo, hi, na) or mapping is _MISSING or quality is _MISSING:
                continue
            if not na:
                na = not_available_raws(sig)
            out[name] = InputMapping(
                name=name,
                message=msg.name,
                signal=sig.name,
                scale=scale,
                offset=offset,
                map=mapping,
                invert=invert,
                quality=quality,
                not_available=tuple(na),
                min=lo,
                max=hi,
            )
        return out

    def build_enum_map(self, raw: Any, key: str) -> Any:
        if raw is None:
            return None
        if not isinstance(raw, Mapping) or not raw:
            self.err(key, "must be a non-empty mapping raw value -> input value")
            return _MISSING
        out: dict[int, float] = {}
        ok = True
        for k, v in raw.items():
            if not isinstance(k, int) or isinstance(k, bool):
                self.err(f"{key}.{k}", "raw values must be integers")
                ok = False
                continue
            fv = self.coerce(v, float, f"{key}.{k}")
            if fv is _MISSING:
                ok = False
            else:
                out[k] = fv
        return out if ok else _MISSING

    def build_quality(self, raw: Any, key: str) -> Any:
        if raw is None:
            return None
        if not isinstance(raw, Mapping):
            self.err(key, "must be a mapping with signal and accept")
            return _MISSING
        self.check_keys(raw, ["signal", "accept"], key)
        sig = raw.get("signal")
        acc = raw.get("accept")
        if not isinstance(sig, str):
            self.err(f"{key}.signal", "missing or not a signal name")
            return _MISSING
        if isinstance(acc, int) and not isinstance(acc, bool):
            acc = [acc]
        accept = self.coerce(acc, tuple[int, ...], f"{key}.accept") if acc is not None else _MISSING
        if acc is None:
            self.err(f"{key}.accept", "missing required key (the raw values that mean 'valid')")
        if accept is _MISSING:
            return _MISSING
        return QualityCheck(signal=sig, accept=typing.cast(tuple[int, ...], accept))

    def build_outputs(self, raw: Mapping[str, Any], db_ok: bool) -> dict[str, OutputFrame]:
        out: dict[str, OutputFrame] = {}
        self.check_keys(raw, list(OUTPUT_FRAMES), "outputs")
        for role, defaults in OUTPUT_FRAMES.items():
            key = f"outputs.{role}"
            spec = raw.get(role) or {}
            if not isinstance(spec, Mapping):
                self.err(key, "must be a mapping")
                continue
            self.check_keys(spec, ["message", "enabled", "cycle_time_ms", "signals"], key)
            enabled = self.coerce(spec.get("enabled", True), bool, f"{key}.enabled")
            if enabled is not True:
                continue
            msg = (
                self.find_message(spec.get("message", OUTPUT_MESSAGES[role]), f"{key}.message")
                if db_ok
                else None
            )
            if msg is None:
                if db_ok and spec.get("message", OUTPUT_MESSAGES[role]) == OUTPUT_MESSAGES[role]:
                    self.errors[-1] += " (add builtin:estimatord_outputs.dbc to dbc, or disable the output)"
                continue
            sig_over = spec.get("signals") or {}
            if not isinstance(sig_over, Mapping):
                self.err(f"{key}.signals", "must be a mapping role -> signal name")
                sig_over = {}
            self.check_keys(sig_over, list(defaults), f"{key}.signals")
            signals: dict[str, str] = {}
            for field_role, default_sig in defaults.items():
                s = self.find_signal(
                    msg, sig_over.get(field_role, default_sig), f"{key}.signals.{field_role}"
                )
                if s is not None:
                    signals[field_role] = s.name
            cycle = spec.get("cycle_time_ms", msg.cycle_time)
            cycle_ms = self.coerce(cycle, float, f"{key}.cycle_time_ms") if cycle is not None else None
            if cycle_ms is None:
                self.err(f"{key}.cycle_time_ms", f"{msg.name} has no cycle time in the DBC; set one here")
                continue
            if cycle_ms is _MISSING:
                continue
            if not 5 <= cycle_ms <= 1000:
                self.err(f"{key}.cycle_time_ms", f"must be 5..1000 ms, got {cycle_ms}")
                continue
            if len(signals) == len(defaults):
                out[role] = OutputFrame(role, msg.name, True, cycle_ms / 1000.0, signals)
        return out

    def build_messages(self, raw: Mapping[str, Any], used: list[str], db_ok: bool) -> dict[str, MessageSpec]:
        out: dict[str, MessageSpec] = {}
        allowed = ["cycle_time_ms", "timeout_factor", "timeout_ms", "counter", "checksum"]
        for name, spec in raw.items():
            key = f"messages.{name}"
            if not isinstance(spec, Mapping):
                self.err(key, "must be a mapping")
                continue
            self.check_keys(spec, allowed, key)
            if db_ok:
                msg = self.find_message(name, key)
                if msg is not None and msg.name not in used:
                    self.warn(key, "message is configured but no input or output uses it")
        if not db_ok:
            return out
        outputs = set(OUTPUT_MESSAGES.values())
        for name in used:
            key = f"messages.{name}"
            msg = self.db.get_message_by_name(name)
            spec = raw.get(name) or {}
            if not isinstance(spec, Mapping):
                continue
            if name in outputs:
                spec = {**_default_output_protection(msg), **spec}
            cycle: Any = spec.get("cycle_time_ms", msg.cycle_time or None)
            if cycle is None:
                self.err(
                    f"{key}.cycle_time_ms", f"{name} has no GenMsgCycleTime in the DBC; set its cycle time"
                )
                continue
            cycle_ms = self.coerce(cycle, float, f"{key}.cycle_time_ms")
            if cycle_ms is _MISSING:
                continue
            if not 1 <= cycle_ms <= 10_000:
                self.err(f"{key}.cycle_time_ms", f"must be 1..10000 ms, got {cycle_ms}")
                continue
            if "timeout_ms" in spec and "timeout_factor" in spec:
                self.err(key, "give timeout_ms or timeout_factor, not both")
            if "timeout_ms" in spec:
                t = self.coerce(spec["timeout_ms"], float, f"{key}.timeout_ms")
                if t is _MISSING:
                    continue
                factor = t / cycle_ms
            else:
                f = self.coerce(
                    spec.get("timeout_factor", DEFAULT_TIMEOUT_FACTOR), float, f"{key}.timeout_factor"
                )
                if f is _MISSING:
                    continue
                factor = f
            if not MIN_TIMEOUT_FACTOR <= factor <= MAX_TIMEOUT_FACTOR:
                self.err(
                    key,
                    f"timeout is {factor:g} x cycle time; "
                    f"must be {MIN_TIMEOUT_FACTOR:g}..{MAX_TIMEOUT_FACTOR:g} x",
                )
                continue
            counter = self.build_counter(msg, spec.get("counter"), f"{key}.counter")
            checksum = self.build_checksum(msg, spec.get("checksum"), f"{key}.checksum", counter)
            if counter is _MISSING or checksum is _MISSING:
                continue
            out[name] = MessageSpec(
                name=name,
                frame_id=msg.frame_id,
                is_extended=bool(msg.is_extended_frame),
                dlc=msg.length,
                cycle_time_s=cycle_ms / 1000.0,
                timeout_s=factor * cycle_ms / 1000.0,
                counter=counter,
                checksum=checksum,
            )
        return out

    def build_counter(self, msg: cantools.database.can.Message, raw: Any, key: str) -> Any:
        if raw is None:
            return None
        if isinstance(raw, str):
            raw = {"signal": raw}
        if not isinstance(raw, Mapping):
            self.err(key, "must be a signal name or a mapping with signal, max, max_lost")
            return _MISSING
        self.check_keys(raw, ["signal", "max", "max_lost"], key)
        sig = self.find_signal(msg, raw.get("signal"), f"{key}.signal")
        if sig is None:
            return _MISSING
        full = (1 << sig.length) - 1
        mx = self.coerce(raw.get("max", full), int, f"{key}.max")
        lost = self.coerce(raw.get("max_lost", 1), int, f"{key}.max_lost")
        if mx is _MISSING or lost is _MISSING:
            return _MISSING
        if not 1 <= mx <= full:
            self.err(f"{key}.max", f"must be 1..{full} for a {sig.length}-bit counter, got {mx}")
            return _MISSING
        if not 0 <= lost < mx // 2:
            self.err(f"{key}.max_lost", f"must be 0..{mx // 2 - 1}, got {lost}")
            return _MISSING
        if sig.scale != 1 or sig.offset != 0:
            self.err(f"{key}.signal", f"counter signal {sig.name} must be unscaled (scale 1, offset 0)")
            return _MISSING
        return CounterConfig(signal=sig.name, max=mx, max_lost=lost)

    def build_checksum(self, msg: cantools.database.can.Message, raw: Any, key: str, counter: Any) -> Any:
        if raw is None:
            return None
        if not isinstance(raw, Mapping):
            self.err(key, "must be a mapping with signal, scheme and data_id(s)")
            return _MISSING
        self.check_keys(raw, ["signal", "scheme", "data_id", "data_ids", "covers"], key)
        sig = self.find_signal(msg, raw.get("signal"), f"{key}.signal")
        scheme = raw.get("scheme")
        if scheme not in CHECKSUM_SCHEMES:
            self.err(f"{key}.scheme", f"unknown scheme {scheme!r}{suggest(str(scheme), CHECKSUM_SCHEMES)}")
            return _MISSING
        if sig is None:
            return _MISSING
        ids: tuple[int, ...] = ()
        if "data_id" in raw and "data_ids" in raw:
            self.err(key, "give data_id or data_ids, not both")
            return _MISSING
        if "data_id" in raw:
            one = self.coerce(raw["data_id"], int, f"{key}.data_id")
            if one is _MISSING:
                return _MISSING
            ids = (one,)
        elif "data_ids" in raw:
            many = self.coerce(raw["data_ids"], tuple[int, ...], f"{key}.data_ids")
            if many is _MISSING:
                return _MISSING
            ids = many
        layout_ok = sig.byte_order == "little_endian" and not sig.is_signed
        if scheme == "e2e-profile2":
            if len(ids) == 1:
                ids = ids * 16  # the same data ID for every counter value
            if len(ids) != 16 or any(not 0 <= i <= 255 for i in ids):
                self.err(
                    key, "profile 2 needs data_id (0..255) or data_ids: 16 values 0..255 (one per counter)"
                )
                return _MISSING
            if not (layout_ok and sig.start == 0 and sig.length == 8):
                self.err(f"{key}.signal", f"profile 2 puts the CRC in byte 0: {sig.name} must be 0|8@1+")
                return _MISSING
            if counter is None or counter is _MISSING:
                self.err(key, "profile 2 needs the message's counter (messages.<name>.counter)")
                return _MISSING
            csig = msg.get_signal_by_name(counter.signal)
            if not (csig.start == 8 and csig.length == 4 and csig.byte_order == "little_endian"):
                self.err(
                    f"{key}",
                    f"profile 2 puts the counter in the low nibble of byte 1: {csig.name} must be 8|4@1+",
                )
                return _MISSING
        elif scheme == "e2e-profile5":
            if len(ids) != 1 or not 0 <= ids[0] <= 0xFFFF:
                self.err(key, "profile 5 needs data_id: one value 0..65535")
                return _MISSING
            if not (layout_ok and sig.start == 0 and sig.length == 16):
                self.err(f"{key}.signal", f"profile 5 puts the CRC in bytes 0-1: {sig.name} must be 0|16@1+")
                return _MISSING
            if counter is None or counter is _MISSING:
                self.err(key, "profile 5 needs the message's counter (messages.<name>.counter)")
                return _MISSING
        else:  # xor8 / sum8-complement: a whole byte anywhere
            if ids:
                self.err(key, f"scheme {scheme} takes no data ID")
                return _MISSING
            cov = raw.get("covers")
            if cov is not None:
                names = self.coerce(cov, tuple[str, ...], f"{key}.covers")
                if names is _MISSING:
                    return _MISSING
                found = [self.find_signal(msg, n, f"{key}.covers[{i}]") for i, n in enumerate(names)]
                if any(f is None for f in found):
                    return _MISSING
                if sig.name in names:
                    self.err(f"{key}.covers", "must not include the checksum signal itself")
                    return _MISSING
                return ChecksumConfig(signal=sig.name, scheme=scheme, covers=names)
            if sig.length != 8 or sig.start % 8 != (0 if sig.byte_order == "little_endian" else 7):
                self.err(f"{key}.signal", f"{scheme} needs a checksum signal filling one whole byte")
                return _MISSING
        if "covers" in raw and scheme.startswith("e2e"):
            self.err(
                f"{key}.covers", "E2E profiles cover the whole payload; covers is for the byte checksums"
            )
            return _MISSING
        if msg.length < (2 if scheme == "e2e-profile2" else 4 if scheme == "e2e-profile5" else 2):
            self.err(key, f"message {msg.name} is too short ({msg.length} bytes) for {scheme}")
            return _MISSING
        return ChecksumConfig(signal=sig.name, scheme=scheme, data_ids=ids)


def _default_output_protection(msg: cantools.database.can.Message) -> dict[str, Any]:
    """estimatord's own frames: E2E profile 5, data ID = frame ID, unless configured otherwise."""
    names = {s.name for s in msg.signals}
    counter, crc = f"{msg.name}_Counter", f"{msg.name}_CRC"
    if counter not in names or crc not in names:
        return {}
    return {
        "counter": {"signal": counter},
        "checksum": {"signal": crc, "scheme": "e2e-profile5", "data_id": msg.frame_id},
    }


def _fingerprint(
    vehicle: VehicleParams, inputs: Mapping[str, InputMapping], dbc_paths: Sequence[Path]
) -> str:
    h = hashlib.sha256()
    h.update(json.dumps(dataclasses.asdict(vehicle), sort_keys=True, default=list).encode())
    mapping = {k: dataclasses.asdict(v) for k, v in sorted(inputs.items())}
    h.update(json.dumps(mapping, sort_keys=True, default=str).encode())
    for p in dbc_paths:
        h.update(hashlib.sha256(p.read_bytes()).digest())
    return h.hexdigest()[:16]
