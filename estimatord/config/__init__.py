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

The rooms: :mod:`~estimatord.config.schema` (the typed sections), :mod:`~estimatord.config.yaml_load` (the
file and its path rules), :mod:`~estimatord.config.coerce` (YAML value -> field type),
:mod:`~estimatord.config.context` (collecting problems, DBC lookups), one builder per section
(:mod:`~estimatord.config.inputs`, :mod:`~estimatord.config.messages` with
:mod:`~estimatord.config.checksums`, :mod:`~estimatord.config.outputs`, :mod:`~estimatord.config.vehicle`),
:mod:`~estimatord.config.load` (putting them together), :mod:`~estimatord.config.fingerprint`. What a DBC
says is :mod:`estimatord.io.dbc`.
"""

from estimatord.config.errors import EXIT_CONFIG, ConfigError, report_config_error
from estimatord.config.load import load_config
from estimatord.config.schema import (
    CHECKSUM_SCHEMES,
    DEFAULT_TIMEOUT_FACTOR,
    MAX_TIMEOUT_FACTOR,
    MIN_TIMEOUT_FACTOR,
    BusConfig,
    ChecksumConfig,
    Config,
    CounterConfig,
    InputMapping,
    LoggingConfig,
    MessageSpec,
    OutputFrame,
    QualityCheck,
    StateConfig,
)
from estimatord.config.yaml_load import data_path, default_config_path
from estimatord.io.dbc import OUTPUT_FRAMES, OUTPUT_MESSAGES, not_available_raws, signal_range, suggest

__all__ = [
    "CHECKSUM_SCHEMES",
    "DEFAULT_TIMEOUT_FACTOR",
    "EXIT_CONFIG",
    "MAX_TIMEOUT_FACTOR",
    "MIN_TIMEOUT_FACTOR",
    "OUTPUT_FRAMES",
    "OUTPUT_MESSAGES",
    "BusConfig",
    "ChecksumConfig",
    "Config",
    "ConfigError",
    "CounterConfig",
    "InputMapping",
    "LoggingConfig",
    "MessageSpec",
    "OutputFrame",
    "QualityCheck",
    "StateConfig",
    "data_path",
    "default_config_path",
    "load_config",
    "not_available_raws",
    "report_config_error",
    "signal_range",
    "suggest",
]
