"""The vectorised replay (``replay --engine vector``) gives bit for bit what the frame-by-frame path gives: on
every log format, on logs with faults (bad checksums, lost and repeated counters, unknown IDs, wrong lengths,
error and remote frames, gaps, time going backwards), on a damaged log; and its parts agree with the frame
path's on random payloads (bit extraction vs cantools, checksums vs e2e.py)."""

from __future__ import annotations

from pathlib import Path

import can
import cantools
import numpy as np
import pytest
from tools_support import frames_from_signals, synthetic_signals, with_bad_checksum, with_counter

from estimatord.config import Config, load_config
from estimatord.fleet.vector_replay import replay_log_columns
from estimatord.io.e2e import Checksum
from estimatord.io.frame_columns import FrameColumns
from estimatord.io.logs import LogReader, write_log
from estimatord.io.vector_checks import PAYLOAD_CHECKS, covered_ok, payload_ok
from estimatord.io.vector_decode import signal_raw, vectorisable
from estimatord.pipeline import LIVE_FRAME_STAMP, TickPipeline
from estimatord.replay_collector import ReplayResult
from estimatord.vocab.types import INPUT_INDEX

FORMATS = ["log", "asc", "blf", "trc", "csv", "mf4"]
#: The rarer frame kinds each format's python-can writer keeps (TRC and CSV write neither as such).
KEPT = {"log": ("remote_frame", "error_frame"), "asc": ("remote_frame", "error_frame"),
        "blf": ("remote_frame", "error_frame"), "mf4": ("remote_frame", "error_frame")}


@pytest.fixture(scope="module")
def config() -> Config:
    return load_config(None)


def _counter_of(config: Config, msg: can.Message) -> tuple[int, int] | None:
    """(counter value, counter max) of a configured frame with an alive counter; None otherwise."""
    spec = next((s for s in config.messages.values() if s.frame_id == msg.arbitration_id), None)
    if spec is None or spec.counter is None:
        return None
    raw = config.database.get_message_by_name(spec.name).decode(bytes(msg.data), scaling=False)
    return int(raw[spec.counter.signal]), spec.counter.max


def _faulty(config: Config, frames: list[can.Message], rare: bool = True) -> list[can.Message]:
    """The drive with faults of every kind the supervisor counts, and jumps of the log's time; ``rare``:
    error and remote frames too (which send the BLF and MF4 files to the frame reader)."""
    protected = {s.frame_id for s in config.messages.values() if s.checksum is not None}
    previous: dict[int, can.Message] = {}
    out: list[can.Message] = []
    for i, msg in enumerate(frames):
        t, before = msg.timestamp, previous.get(msg.arbitration_id)
        previous[msg.arbitration_id] = msg
        if i % 997 == 0 and msg.arbitration_id in protected:
            msg = with_bad_checksum(config, msg)
        elif i % 1499 == 0:  # one byte short
            short = bytes(msg.data)[:-1]
            msg = can.Message(arbitration_id=msg.arbitration_id, data=short, is_extended_id=False)
        elif i % 1777 == 0 and before is not None and (c := _counter_of(config, before)) is not None:
            # the previous frame's counter again (a frozen sender), or one far ahead (a jump)
            msg = with_counter(config, msg, c[0] if i % 2 else (c[0] + 5) % (c[1] + 1))
        msg.timestamp = t
        out.append(msg)
        if i % 2003 == 0:
            out.append(can.Message(timestamp=t, arbitration_id=0x7E5, data=b"\x01\x02", is_extended_id=False))
        if rare and i % 3001 == 0:
            out.append(can.Message(timestamp=t, is_error_frame=True))
        if rare and i % 4001 == 0:
            out.append(can.Message(timestamp=t, arbitration_id=msg.arbitration_id, is_remote_frame=True,
                                   is_extended_id=False, dlc=8))
    # A gap of 30 s (a new segment), a frame slightly behind, a jump backwards (another segment).
    n = len(out)
    for m in out[n // 2:]:
        m.timestamp += 30.0
    out[n // 3].timestamp -= 0.004
    for m in out[3 * n // 4:]:
        m.timestamp -= 40.0
    return out


@pytest.fixture(scope="module")
def drives(tmp_path_factory: pytest.TempPathFactory, config: Config) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("vector")
    sig = synthetic_signals(config, 40.0, door_stop_s=4.0)
    clean = frames_from_signals(config, sig, drop_every=89)
    out = {}
    for fmt in FORMATS:
        out[f"clean.{fmt}"] = d / f"clean.{fmt}"
        write_log(out[f"clean.{fmt}"], clean)
        out[f"faulty.{fmt}"] = d / f"faulty.{fmt}"
        write_log(out[f"faulty.{fmt}"], _faulty(config, frames_from_signals(config, sig, drop_every=89)))
        out[f"jumps.{fmt}"] = d / f"jumps.{fmt}"
        jumps = _faulty(config, frames_from_signals(config, sig, drop_every=89), rare=False)
        write_log(out[f"jumps.{fmt}"], jumps)
    lines = out["faulty.log"].read_text().splitlines(keepends=True)
    damaged = d / "damaged.log"
    damaged.write_text("".join(lines[:9000]) + "(1700000000.5) can0 12G#00\n" + "".join(lines[9000:]))
    out["damaged.log"] = damaged
    return out


def _frame_path(config: Config, log: Path) -> tuple[ReplayResult, dict[str, int], dict[str, dict[str, int]]]:
    """The frame path's result, its decoder's counts after the replay, and its per-message counts once the
    absences still open at the end are counted (as the per-message verdict counts them), those not zero."""
    pipe = TickPipeline(config)
    reader = LogReader(log)
    res = pipe.replay(reader, stamp=LIVE_FRAME_STAMP, position=lambda: reader.position)
    counters = dict(pipe.decoder.counters)
    pipe.decoder.close()
    by_message = {m: {k: n for k, n in c.items() if n} for m, c in pipe.decoder.message_counters.items()}
    return res, counters, by_message


def _identical(config: Config, log: Path) -> tuple[ReplayResult, ReplayResult, dict[str, int], FrameColumns,
                                                   dict[str, dict[str, int]]]:
    """Both engines on ``log``, their results and counts asserted equal: (frame path's result, the vector
    engine's result, counts, columns and per-message counts)."""
    ref, ref_counters, ref_by = _frame_path(config, log)
    got, counters, cols, by_msg = replay_log_columns(TickPipeline(config), str(log))
    _same(ref, got)
    assert counters == ref_counters and by_msg == ref_by
    return ref, got, counters, cols, by_msg


def _same(a: ReplayResult, b: ReplayResult) -> None:
    for name in ("t_s", "rows", "inputs", "restored", "inputs_timed_out"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape, name
        assert np.array_equal(x, y, equal_nan=True), name
    assert (a.frames, a.time_backwards, a.events) == (b.frames, b.time_backwards, b.events)
    assert [vars(s) for s in a.segments] == [vars(s) for s in b.segments]
    assert str(a.error) == str(b.error)


@pytest.mark.parametrize("kind", ["clean", "faulty", "jumps"])
@pytest.mark.parametrize("fmt", FORMATS)
def test_vector_equals_frame_path(kind: str, fmt: str, config: Config, drives: dict[str, Path]) -> None:
    log = drives[f"{kind}.{fmt}"]
    ref, got, counters, cols, _by_msg = _identical(config, log)
    if fmt in ("log", "blf", "mf4") and kind != "faulty":
        assert not cols.positions  # read by the fast reader (the frame reader's columns record positions)
    assert len(ref.rows) > 3000 and any(e.kind == "mass_suspect" for _, e in ref.events)
    if kind != "clean":  # the faults are really there, and counted
        rare = KEPT.get(fmt, ()) if kind == "faulty" else ()
        for fault in ("bad_checksum", "wrong_dlc", "unknown_id", "frames_lost", "timeout", *rare):
            assert counters[fault] > 0, fault
        assert counters["counter_stuck"] + counters["counter_jump"] > 0
        # (python-can's MF4 reader merges its frame groups by time, which splits the jumps further)
        assert {"gap", "backwards"} <= {s.reason for s in got.segments}
        assert got.time_backwards > 0


def test_damaged_log_same_error_and_estimates(config: Config, drives: dict[str, Path]) -> None:
    ref, _got, _counters, _cols, _by_msg = _identical(config, drives["damaged.log"])
    assert ref.error is not None and "line 9001" in str(ref.error)


def _random_payloads(n: int, dlc: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, size=(n, dlc), dtype=np.uint8)


def _databases(config: Config, shared_dir: Path) -> list[cantools.database.can.Database]:
    dbs = [config.database]
    ford = shared_dir / "dbc" / "ford_cgea1_2_ptcan_2011.dbc"
    if ford.is_file():  # big-endian, signed, multiplexed signals of a production DBC
        dbs.append(cantools.database.load_file(str(ford), strict=False))
    return dbs


def _random_signals(n: int) -> list[cantools.database.can.Signal]:
    """Signals of every byte order, sign, length and position in an 8-byte frame."""
    rng = np.random.default_rng(3)
    out = []
    for k in range(n):
        length = int(rng.integers(1, 33)) if k % 4 else int(rng.integers(33, 58))
        big = bool(k % 2)
        if big:  # Motorola: the start bit is the MSB in the DBC's sawtooth numbering
            msb = int(rng.integers(0, 64 - length + 1))
            start = 8 * (msb // 8) + 7 - msb % 8
        else:
            start = int(rng.integers(0, 64 - length + 1))
        out.append(cantools.database.can.Signal(
            name=f"S{k}", start=start, length=length, byte_order="big_endian" if big else "little_endian",
            is_signed=bool(k % 3 == 0),
        ))
    return out


def test_bit_extraction_equals_cantools(config: Config, shared_dir: Path) -> None:
    checked = 0
    payloads = _random_payloads(64, 8, 17)
    for sig in _random_signals(300):
        single = cantools.database.can.Message(frame_id=1, name="one", length=8, signals=[sig], strict=False)
        want = [int(single.decode(bytes(p), decode_choices=False, scaling=False)[sig.name]) for p in payloads]
        assert signal_raw(payloads, sig).tolist() == want, vars(sig)
        checked += 1
    for db in _databases(config, shared_dir):
        for msg in db.messages:
            data = _random_payloads(32, msg.length, msg.frame_id)
            for sig in msg.signals:
                if vectorisable(sig):
                    want = [_cantools_raw(msg, sig, bytes(p)) for p in data]
                    assert signal_raw(data, sig).tolist() == want, f"{msg.name}.{sig.name}"
                    checked += 1
    assert checked > 350


def _cantools_raw(msg: cantools.database.can.Message, sig: cantools.database.can.Signal, data: bytes) -> int:
    """The raw value cantools' own codec gives (a one-signal message, so multiplexing does not hide it)."""
    single = cantools.database.can.Message(
        frame_id=1, name="one", length=msg.length, signals=[_plain_copy(sig)], strict=False
    )
    return int(single.decode(data, decode_choices=False, scaling=False)[sig.name])


def _plain_copy(sig: cantools.database.can.Signal) -> cantools.database.can.Signal:
    return cantools.database.can.Signal(
        name=sig.name, start=sig.start, length=sig.length, byte_order=sig.byte_order, is_signed=sig.is_signed
    )


@pytest.mark.parametrize("scheme", [*sorted(PAYLOAD_CHECKS), "e2e-profile2 one id"])
@pytest.mark.parametrize("dlc", [8, 5])
def test_vectorised_checksums_equal_e2e(scheme: str, dlc: int) -> None:
    data_ids = {"e2e-profile2": list(range(40, 56)), "e2e-profile5": [0x3A0], "e2e-profile2 one id": [0x42]}
    cs = Checksum(scheme.split()[0], data_ids.get(scheme, []), byte_index=3)
    payloads = _random_payloads(2000, dlc, 11)
    for row in payloads[::2]:  # half of them made right
        fixed = cs.apply(bytearray(row.tobytes()))
        row[:] = np.frombuffer(bytes(fixed), dtype=np.uint8)
    want = [cs.check(bytes(p)) for p in payloads]
    got = payload_ok(cs, payloads)
    assert got.tolist() == want and 900 <= sum(want) <= 1100


@pytest.mark.parametrize("scheme", ["xor8", "sum8-complement"])
def test_vectorised_covered_checksums_equal_e2e(scheme: str) -> None:
    cs = Checksum(scheme, covers=("A", "B"))
    rng = np.random.default_rng(5)
    raws = {"A": rng.integers(-40000, 40000, 500), "B": rng.integers(0, 16, 500)}
    pairs = zip(raws["A"].tolist(), raws["B"].tolist(), strict=True)
    expect = np.array([cs.compute_signals({"A": a, "B": b}) for a, b in pairs])
    got = np.where(rng.random(500) < 0.5, expect, (expect + 1) % 256)
    assert covered_ok(cs, raws, got).tolist() == (got == expect).tolist()


def test_candump_blank_lines_and_fd_payload(config: Config, drives: dict[str, Path], tmp_path: Path) -> None:
    """The candump reader's payload array is 8 bytes wide for classic CAN and 64 wide once a CAN FD frame
    is longer; a line's number counts the blank lines before it (segment positions as the frame path's)."""
    lines = drives["jumps.log"].read_text().splitlines(keepends=True)
    classic = replay_log_columns(TickPipeline(config), str(drives["jumps.log"]))[2]
    assert classic.data.shape[1] == 8 and not classic.positions
    n = len(lines)
    stamp = lines[n // 5][1:].split(")")[0]
    fd = f"({stamp}) can0 7E6##1" + "11" * 12 + "\n"
    edited = [*lines[: n // 5], "\n", fd, *lines[n // 5 : n // 2], "\n", "  \n", *lines[n // 2 :]]
    log = tmp_path / "blank_fd.log"
    log.write_text("".join(edited))
    _ref, got, _counters, cols, _by_msg = _identical(config, log)
    assert cols.data.shape[1] == 64 and not cols.positions  # the fast reader, widened
    assert int(cols.length.max()) == 12
    starts = [s.position for s in got.segments[1:]]
    assert any(f"line {n // 2 + 5}" in p for p in starts), starts  # after 3 blank lines and the FD line


def test_mf4_records_reader_equals_asammdf(drives: dict[str, Path]) -> None:
    """The project's MF4 record reader (zlib and transposed blocks) gives asammdf's columns; a file with
    error or remote frame groups goes to asammdf's path, with the reason logged."""
    from structlog.testing import capture_logs

    from estimatord.io.frame_columns import read_whole
    from estimatord.io.mf4_columns import _read_with_asammdf, read_mf4_columns
    from estimatord.io.mf4_records import read_records

    log = drives["jumps.mf4"]
    ours = read_mf4_columns(log)
    ref = _read_with_asammdf(log)
    assert ours is not None and ref is not None and len(ours) == len(ref) > 1000
    assert read_records(read_whole(log)).fields["DataBytes"].shape[1] == 8
    for name in ("t_s", "can_id", "is_extended", "is_error", "is_remote", "length"):
        assert np.array_equal(getattr(ours, name), getattr(ref, name)), name
    present = np.arange(8)[None, :] < ours.length[:, None]
    assert np.array_equal(np.where(present, ours.data, 0), np.where(present, ref.data[:, :8], 0))
    with capture_logs() as logs:
        rare = read_mf4_columns(drives["faulty.mf4"])
    assert rare is None  # error and remote frames: the frame reader's
    assert [e["reason"] for e in logs if e["event"] == "mf4_columns_asammdf"] == [
        e["reason"] for e in logs if "another data group with records" in e.get("reason", "")
    ] != []


def test_mf4_records_widened_by_a_later_fd_block(tmp_path: Path) -> None:
    """Blocks are read one at a time with 8-byte payloads until a block holds longer CAN FD frames: the
    payload array is widened then, the rows before kept (asammdf's columns, frame for frame)."""
    from estimatord.io.mf4_columns import _read_with_asammdf, read_mf4_columns

    rng = np.random.default_rng(3)
    frames = [
        can.Message(timestamp=1.7e9 + k * 1e-3, arbitration_id=0x100 + k % 7, is_extended_id=False,
                    data=rng.integers(0, 256, 8, dtype=np.uint8).tobytes())
        for k in range(120_000)  # several of the writer's blocks
    ]
    frames += [
        can.Message(timestamp=1.7e9 + 120 + k * 1e-3, arbitration_id=0x200, is_extended_id=False, is_fd=True,
                    data=rng.integers(0, 256, (12, 64)[k % 2], dtype=np.uint8).tobytes())
        for k in range(50)
    ]
    log = tmp_path / "late_fd.mf4"
    write_log(log, frames)
    ours, ref = read_mf4_columns(log), _read_with_asammdf(log)
    assert ours is not None and ref is not None and len(ours) == len(ref) == len(frames)
    assert ours.data.shape[1] == 64 and int(ours.length.max()) == 64
    for name in ("t_s", "can_id", "is_extended", "length"):
        assert np.array_equal(getattr(ours, name), getattr(ref, name)), name
    present = np.arange(64)[None, :] < ours.length[:, None]
    assert np.array_equal(np.where(present, ours.data, 0), np.where(present, ref.data[:, :64], 0))
    assert [bytes(ours.data[k, : ours.length[k]]) for k in (0, 119_999, 120_001)] == [
        bytes(frames[k].data) for k in (0, 119_999, 120_001)
    ]


def test_uncompressed_mf4_records_and_damage(config: Config, drives: dict[str, Path], tmp_path: Path) -> None:
    """An uncompressed MF4 file is read from its ##DT blocks; with time going backwards in it (a damaged
    record to the frame reader's checks) the vector engine gives the frame path's error and estimates."""
    from estimatord.io.mf4_columns import read_mf4_columns

    frames = list(LogReader(drives["clean.log"]))
    plain = tmp_path / "plain.mf4"
    write_log(plain, frames, compression_level=0)
    cols = read_mf4_columns(plain)
    assert cols is not None and len(cols) == len(frames) and cols.data.shape[1] == 8
    _identical(config, plain)
    back = tmp_path / "back.mf4"
    write_log(back, list(LogReader(drives["jumps.log"])), compression_level=0)
    assert read_mf4_columns(back) is None  # the frame reader names the damage
    ref, _got, _counters, _cols, _by_msg = _identical(config, back)
    assert ref.error is not None and "implausible" in str(ref.error)


def test_candump_reader_equals_frame_reader_on_damage(tmp_path: Path) -> None:
    """The one-pass candump parser takes a damaged file only where it reads exactly the frames the frame
    reader does, to the end (else it leaves the file to the frame reader)."""
    import random

    from fuzz_logs import clean_frames, damage

    from estimatord.io.candump_columns import read_candump_columns
    from estimatord.io.frame_columns import columns_from_reader

    clean = tmp_path / "clean.log"
    write_log(clean, clean_frames(1.0))
    taken = 0
    for seed in range(60):
        log = tmp_path / f"damaged{seed}.log"
        log.write_bytes(damage(clean.read_bytes(), "log", random.Random(seed), jumps=(60.0,)).data)
        fast = read_candump_columns(log, False)
        if fast is None:
            continue
        taken += 1
        ref = columns_from_reader(log, 5.0)
        assert ref.error is None and len(fast) == len(ref) > 0, seed
        for name in ("t_s", "can_id", "is_extended", "is_error", "is_remote", "length"):
            assert np.array_equal(getattr(fast, name), getattr(ref, name)), (seed, name)
        width = min(fast.data.shape[1], ref.data.shape[1])
        present = np.arange(width)[None, :] < fast.length[:, None]
        ours, theirs = (np.where(present, c.data[:, :width], 0) for c in (fast, ref))
        assert np.array_equal(ours, theirs), seed
        assert [fast.position(k) for k in ref.positions] == list(ref.positions.values()), seed
    assert 5 <= taken < 60  # some damage keeps the plain shape (time jumps, repeated lines), some does not


def test_j1939_groups_by_pgn_equal_frame_path(tmp_path: Path) -> None:
    """The truck's J1939 groups matched by PGN (whatever the priority; from any sender or only from the
    configured one), and groups from a sender the configuration refuses: the vector engine counts and
    decodes them as the frame path does."""
    from estimatord.config import data_path
    from estimatord.io import j1939

    truck = load_config(data_path("truck_j1939.yaml"))
    sig = synthetic_signals(truck, 30.0, mass_kg=30000.0, door_stop_s=3.0)
    frames = frames_from_signals(truck, sig, drop_every=97)
    assert frames and all(m.is_extended_id for m in frames)
    sources = {s.j1939_source for s in truck.input_messages()}
    assert j1939.ANY_SOURCE in sources and len(sources - {j1939.ANY_SOURCE, None}) >= 1
    edited = []
    for i, m in enumerate(frames):
        can_id = m.arbitration_id
        if i % 3 == 0:  # another priority
            can_id = (can_id & ~(0x7 << 26)) | ((i // 3 % 8) << 26)
        if i % 7 == 0:  # another sender: taken where any sender is, refused where the configured one is
            can_id = (can_id & ~0xFF) | 0x33
        edited.append(can.Message(timestamp=m.timestamp, arbitration_id=can_id, data=m.data,
                                  is_extended_id=True))
    log = tmp_path / "truck.log"
    write_log(log, edited)
    _ref, _got, counters, _cols, _by_msg = _identical(truck, log)
    assert counters["unknown_id"] > 0 and counters["rx"] > 0.8 * len(edited)


def test_input_parts_equal_frame_path(tmp_path: Path) -> None:
    """Inputs joined from a high and a low signal, a coarse and a fine one, a multiplexed one with its
    direction bit as sign (test_input_parts' DBC), from random payloads (unknown multiplexer values and
    out-of-range values among them): the vector engine's inputs are the frame path's."""
    import copy

    from test_input_parts import PARTS_INPUTS, _load, _parts_raw

    from estimatord.fleet.vector_replay import unsupported

    cfg = _load(tmp_path, _parts_raw(tmp_path, copy.deepcopy(PARTS_INPUTS)))
    assert unsupported(cfg) is None
    assert {p for m in cfg.inputs.values() for p in ("sign", "low", "fine") if getattr(m, p)} == {
        "sign", "low", "fine"
    }
    rng = np.random.default_rng(3)
    frames = []
    for k in range(1500):
        for name in ("SpeedSplit", "AccelPair", "WheelMux"):
            msg = cfg.database.get_message_by_name(name)
            data = rng.integers(0, 256, 8, dtype=np.uint8)
            data[0] = data[0] % 3 if name == "WheelMux" else data[0] % 40  # some unknown multiplexer values
            t = 1.7e9 + 0.02 * k + 0.003 * len(name)
            frames.append(can.Message(timestamp=t, arbitration_id=msg.frame_id, data=bytes(data),
                                      is_extended_id=False))
    log = tmp_path / "parts.log"
    write_log(log, frames)
    _ref, got, counters, _cols, _by_msg = _identical(cfg, log)
    assert counters["decode_error"] > 0
    for name in ("v_mps", "ax_mps2", "wheel_speed_fr_mps"):
        values = got.inputs[:, INPUT_INDEX[name]]
        assert np.isfinite(values).mean() > 0.5, name
    assert np.nanmin(got.inputs[:, INPUT_INDEX["wheel_speed_fr_mps"]]) < 0  # the sign applied


def test_generic_crc_checksums_equal_frame_path(tmp_path: Path) -> None:
    """Messages protected by the generic ``scheme: crc`` (io/frame_checksum.CrcChecksum: per-counter data
    IDs, one data ID, and the data ID first), some frames corrupted: the vector engine (frame by frame for
    these schemes) counts and keeps the frames the frame path does."""
    import yaml

    from estimatord.config import data_path
    from estimatord.fleet.vector_replay import unsupported

    raw = yaml.safe_load(data_path("reference.yaml").read_text())
    raw["dbc"] = [str(data_path(p.split(":", 1)[1])) if p.startswith("builtin:") else p for p in raw["dbc"]]
    crc8 = {"scheme": "crc", "width": 8, "poly": 0x2F, "init": 0xFF, "xor_out": 0xFF, "bytes": {"first": 1}}
    wheels = raw["messages"]["ESP_WheelSpeeds"]["checksum"]
    wheels.update(crc8, data_ids=wheels.pop("data_ids"))
    raw["messages"]["ECM_Engine1"]["checksum"] = {"signal": "ECM_Engine1_CRC", **crc8, "data_id": 0x2A}
    raw["messages"]["ESP_Brake"]["checksum"] = {"signal": "ESP_Brake_CRC", **crc8, "data_id": 0x51,
                                                "data_id_at": "start"}
    path = tmp_path / "crc.yaml"
    path.write_text(yaml.safe_dump(raw))
    cfg = load_config(path)
    assert unsupported(cfg) is None
    protected = ("ESP_WheelSpeeds", "ECM_Engine1", "ESP_Brake")
    assert {getattr(cfg.messages[n].checksum, "scheme", None) for n in protected} == {"crc"}
    frames = frames_from_signals(cfg, synthetic_signals(cfg, 20.0, door_stop_s=3.0), drop_every=89)
    for i, m in enumerate(frames):
        if i % 401 == 0:
            m.data = bytearray(m.data)
            m.data[0] ^= 0x5A  # the CRC byte of the reference messages
    log = tmp_path / "crc.log"
    write_log(log, frames)
    _ref, _got, _counters, _cols, by_msg = _identical(cfg, log)
    for name in ("ESP_WheelSpeeds", "ECM_Engine1", "ESP_Brake"):
        assert by_msg[name]["bad_checksum"] > 0 and by_msg[name]["rx"] > 500, name
