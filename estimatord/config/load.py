"""Loading a configuration: the file, every section built and checked, one :class:`Config` or one error."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Final

from estimatord.calibration.file import Calibration, CalibrationFileError, read_calibration
from estimatord.config.calibration import calibrated_inputs, calibrated_vehicle
from estimatord.config.coerce import excerpt
from estimatord.config.context import LoadContext
from estimatord.config.errors import ConfigError
from estimatord.config.fingerprint import fingerprint
from estimatord.config.inputs import build_inputs
from estimatord.config.messages import build_messages
from estimatord.config.outputs import build_outputs
from estimatord.config.ranges import range_problems
from estimatord.config.schema import LOG_FORMATS, LOG_LEVELS, BusConfig, Config, LoggingConfig, StateConfig
from estimatord.config.vehicle import build_vehicle
from estimatord.config.yaml_load import default_config_path, read_yaml
from estimatord.vocab.settings import EstimatorSettings, OutputSettings, SupervisorSettings
from estimatord.vocab.types import ESTIMATORS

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
    "calibration",
)


def load_config(path: str | Path | None, calibration: str | Path | None = None,
                apply_calibration: bool = True) -> Config:
    """Load and validate a configuration file (None: the embedded reference vehicle).

    ``calibration``: a calibration file to apply instead of the configuration's ``calibration:`` key (a
    command's ``--calibration``); ``apply_calibration=False``: neither (what ``calibrate`` fits against).
    Raises :class:`ConfigError` listing every problem found.
    """
    p = default_config_path() if path is None else Path(path)
    source = str(p) if path is not None else f"{p} (embedded default)"
    raw = read_yaml(p, source)
    ctx = LoadContext(source, p.absolute().parent)
    cal = _CalibrationRequest(apply_calibration, None if calibration is None else Path(calibration))
    return build_config(ctx, raw, None if path is None else p, cal)


@dataclasses.dataclass(frozen=True)
class _CalibrationRequest:
    apply: bool = True
    override: Path | None = None  # --calibration FILE (relative to the working directory)


def build_config(ctx: LoadContext, raw: Any, path: Path | None,
                 calibration: _CalibrationRequest | None = None) -> Config:
    """Every section of the parsed document ``raw``; raises :class:`ConfigError` with all problems."""
    if not isinstance(raw, Mapping):
        raise ConfigError([f"{ctx.source}: the file must be a YAML mapping of sections"])
    ctx.check_keys(raw, TOP_KEYS, "")
    name = raw.get("name", "")
    if not isinstance(name, str):
        ctx.err("name", "must be a string")
        name = ""
    settings = _build_settings(ctx, raw)
    dbc_paths = settings["dbc_paths"]
    db_ok = bool(dbc_paths) and len(ctx.db.messages) > 0
    msg_overrides = ctx.section(raw, "messages")
    inputs = build_inputs(ctx, ctx.section(raw, "inputs", required=True), db_ok)
    outputs = build_outputs(ctx, ctx.section(raw, "outputs"), db_ok)
    used = dict.fromkeys([m.message for m in inputs.values()] + [o.message for o in outputs.values()])
    messages = build_messages(ctx, msg_overrides, list(used), db_ok, [o.message for o in outputs.values()])
    if ctx.errors:
        raise ConfigError(ctx.errors)
    assert all(v is not None for v in settings.values())
    base_fp = fingerprint(settings["vehicle"], inputs, dbc_paths)
    cal = _calibration(ctx, raw, calibration or _CalibrationRequest(), base_fp)
    if ctx.errors:
        raise ConfigError(ctx.errors)
    vehicle = settings["vehicle"]
    if cal is not None:
        vehicle = calibrated_vehicle(vehicle, cal)
        inputs = calibrated_inputs(inputs, cal)
    return Config(
        path=path,
        source=ctx.source,
        bus=settings["bus"],
        dbc_paths=tuple(dbc_paths),
        inputs=inputs,
        messages=messages,
        vehicle=vehicle,
        estimator=settings["estimator"],
        supervisor=settings["supervisor"],
        output=settings["output"],
        outputs=outputs,
        state=settings["state"],
        logging=settings["logging"],
        name=name,
        database=ctx.db,
        warnings=tuple(ctx.warnings),
        _fingerprint=fingerprint(vehicle, inputs, dbc_paths) if cal is not None else base_fp,
        calibration=cal,
        base_fingerprint=base_fp,
    )


def _calibration(ctx: LoadContext, raw: Mapping[str, Any], req: _CalibrationRequest,
                 base_fp: str) -> Calibration | None:
    """The calibration file to apply (the override, else the ``calibration`` key), checked against the
    configuration's fingerprint; None when there is none or it is not to be applied."""
    if not req.apply:
        return None
    cal_path: Path | None = req.override
    if cal_path is None:
        value = raw.get("calibration")
        if value is None:
            return None
        cal_path = ctx.expand_path(value, "calibration")
        if cal_path is None:
            return None
    try:
        cal = read_calibration(cal_path)
    except CalibrationFileError as exc:
        ctx.err("calibration", str(exc))
        return None
    if cal.fingerprint != base_fp:
        ctx.err("calibration", f"{cal_path}: made for configuration fingerprint {cal.fingerprint}, this "
                f"configuration's (vehicle, inputs, DBC) is {base_fp}: calibrate again for it")
        return None
    return cal


def _build_settings(ctx: LoadContext, raw: Mapping[str, Any]) -> dict[str, Any]:
    """The sections that need no DBC, and the DBC files, in the order their problems are listed."""
    s: dict[str, Any] = {"bus": _build_ranged(ctx, raw, BusConfig, "bus")}
    s["dbc_paths"] = ctx.load_dbcs(raw.get("dbc"))
    s["vehicle"] = build_vehicle(ctx, ctx.section(raw, "vehicle", required=True))
    estimator = _build_ranged(ctx, raw, EstimatorSettings, "estimator")
    if estimator is not None and estimator.method not in ESTIMATORS:
        choices = ", ".join(ESTIMATORS)
        ctx.err("estimator.method", f"unknown method {excerpt(estimator.method)}; one of {choices}")
    s["estimator"] = estimator
    s["supervisor"] = _build_ranged(ctx, raw, SupervisorSettings, "supervisor")
    s["output"] = _build_ranged(ctx, raw, OutputSettings, "output")
    state = ctx.build_dataclass(StateConfig, ctx.section(raw, "state"), "state")
    if state is not None:
        sp = ctx.expand_path(state.path, "state.path")
        key_file = state.hmac_key_file
        kp = ctx.expand_path(key_file, "state.hmac_key_file") if key_file else None
        ok = sp is not None and (kp is not None or not key_file)
        state = dataclasses.replace(state, path=str(sp), hmac_key_file=str(kp) if kp else "") if ok else None
    s["state"] = state
    logging_cfg = ctx.build_dataclass(LoggingConfig, ctx.section(raw, "logging"), "logging")
    if logging_cfg is not None:
        if logging_cfg.format not in LOG_FORMATS:
            ctx.err("logging.format", f"must be auto, json or console, got {excerpt(logging_cfg.format)}")
        if logging_cfg.level.upper() not in LOG_LEVELS:
            ctx.err("logging.level", f"unknown level {excerpt(logging_cfg.level)}")
    s["logging"] = logging_cfg
    return s


def _build_ranged(ctx: LoadContext, raw: Mapping[str, Any], cls: type, section: str) -> Any:
    """A settings section by field name, every numeric value checked against its legal range."""
    built = ctx.build_dataclass(cls, ctx.section(raw, section), section)
    if built is not None:
        for key, problem in range_problems(section, built):
            ctx.err(key, problem)
    return built
