#!/usr/bin/env python3
"""Fuzz and fault suite (issue 13, item 6): bad input and faults on purpose, one table of what held.

    PYTHONPATH=$PWD .venv/bin/python scripts/fuzz.py [--quick] [--jobs 2] [--seed 13]

Default sizes: 10⁶ frames, 500 configuration mutations, 200 damaged logs per format, 200 kills. ``--quick``
runs a small sample of each. Every row counts *tried*, *passed*, *tracebacks*, *hangs*, *data lost* and
*wrong* (the class's other failures); an item passes when it has none of them. Per class:

frames (reference and Ford configurations, half each): tests/fuzz_frames.py's fuzzer (random IDs and
    lengths, bit flips, stuck and jumping counters, all-ones/zeros, random and extreme raw values with a good
    checksum, FD/remote/error frames, timing gaps) through InputDecoder (rx.py, frame_supervisor.py).
    traceback: decode raised, or its last-resort handler swallowed an exception (``decode_error``); hang: a
    frame took > 1 s (or a chunk of frames its timeout); wrong: a frame that must be dropped (error/remote/
    unknown ID, wrong length, wrong checksum by cantools' CRC, a repeated counter) was accepted, an input
    the oracle calls invalid came out valid, a valid value came out different, or a dropped frame changed an
    input; data lost: a valid value of an accepted frame came out NaN.
configs: tests/fuzz_configs.py's mutations of the reference and Ford YAML. passed: the loader refuses with
    a ConfigError naming the mutated key (the file with a line, for text damage) in ≤ 4000 characters, or it
    accepts and a 12 s drive through Estimator gives finite outputs on every tick. traceback: any other
    exception (load or drive); hang: no verdict in the timeout (or the worker died of its memory limit:
    counted as traceback); wrong: a refusal that names neither, or non-finite outputs.
logs <fmt>: tests/fuzz_logs.py's damage of a clean 8 s drive, replayed by ``estimatord replay`` as a
    subprocess (several files per call; a call that fails is repeated file by file). passed: exit 0, or 1
    with ``error: <file>`` on stderr; no Python traceback; within the timeout; the rows of the clean replay
    up to two ticks before the last intact frame are in the CSV (else data lost) and equal (else wrong).
kills: tests/fuzz_state.py: SIGKILL a process saving state without pause at a random moment; passed: the
    file loads as the last completed or the interrupted state (older: data lost; torn, other: wrong) and no
    temporary file is left after the next start's remove_stale_temps (else wrong).
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import random
import subprocess
import sys
import tempfile
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
sys.path.insert(0, str(REPO))
COLUMNS = ("tried", "passed", "tracebacks", "hangs", "data_lost", "wrong")
FRAME_CHUNK = 25_000
LOG_BATCH = 20
LOG_FORMATS = ("log", "asc", "blf", "trc", "mf4", "mf4-raw")


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(REPO), "ESTIMATORD_SHARED": os.environ.get(
        "ESTIMATORD_SHARED", str(REPO.parent / "shared"))}  # fmt: skip


class Table:
    def __init__(self) -> None:
        self.rows: dict[str, Counter[str]] = {}
        self.examples: dict[str, list[str]] = {}

    def add(self, row: str, passed: bool, *, detail: str = "", **fails: int) -> None:
        c = self.rows.setdefault(row, Counter())
        c["tried"] += 1
        c["passed"] += int(passed)
        c.update({k: v for k, v in fails.items() if v})
        if detail and not passed and len(self.examples.setdefault(row, [])) < 3:
            self.examples[row].append(detail.replace("\n", " | ")[:400])

    def print(self) -> None:
        print(f"{'class':26}" + "".join(f"{c:>11}" for c in COLUMNS))
        for row, c in self.rows.items():
            print(f"{row:26}" + "".join(f"{c[k]:>11}" for k in COLUMNS))
        for row, ex in self.examples.items():
            for e in ex:
                print(f"  {row}: {e}")


# ---------------------------------------------------------------------------------------------------------
# The worker side (frames, configs): one JSON task per line
# ---------------------------------------------------------------------------------------------------------


def _worker() -> None:
    from fuzz_configs import Mutation, check_config_text
    from fuzz_frames import FrameFuzzer, FrameOracle, judge_frame

    from estimatord.config import load_config
    from estimatord.io.rx import InputDecoder

    workdir = Path(tempfile.mkdtemp(prefix="fuzz-worker-"))
    for line in sys.stdin:
        task = json.loads(line)
        if task["kind"] == "frames":
            cfg = load_config(task["config"])
            dec, oracle, tally = InputDecoder(cfg), FrameOracle(cfg), Counter[str]()
            for msg, _kind, now in FrameFuzzer(cfg, task["seed"]).frames(task["n"]):
                tally.update(judge_frame(dec, oracle, msg, now))
            answer: dict[str, Any] = {"counts": dict(tally)}
        else:
            m = Mutation(base64.b64decode(task["text"]), task["what"], task["must_name"])
            v = check_config_text(m, workdir)
            answer = {"passed": v.passed, "traceback": v.traceback, "detail": v.detail}
        print(json.dumps(answer), flush=True)


def _frame_answer(table: Table, task: dict[str, Any], a: dict[str, Any]) -> None:
    row = f"frames {task['name']}"
    if "counts" not in a:
        table.add(row, False, hangs=int("hang" in a), tracebacks=int("crash" in a), detail=str(a))
        table.rows[row]["tried"] += task["n"] - 1
        return
    counts = Counter(a["counts"])
    bad = {k: v for k, v in counts.items() if not k.startswith("example:")}
    c = table.rows.setdefault(row, Counter())
    c["tried"] += task["n"]
    c["tracebacks"] += bad.get("traceback", 0)
    c["hangs"] += bad.get("hang", 0)
    c["data_lost"] += bad.get("data_lost", 0)
    c["wrong"] += bad.get("wrong", 0) + bad.get("invalid_valid", 0)
    c["passed"] += task["n"] - sum(bad.values())
    for k in counts:
        if k.startswith("example:") and len(table.examples.setdefault(row, [])) < 3:
            table.examples[row].append(k[8:].replace("\n", " | "))


def fuzz_frames(table: Table, n: int, jobs: int, seed: int, timeout_s: float) -> None:
    from fuzz_configs import FORD_YAML, ford_dbc_present
    from fuzz_runner import run_tasks

    configs = [("reference", None)] + ([("ford", str(FORD_YAML))] if ford_dbc_present() else [])
    tasks = []
    for i in range(0, n, FRAME_CHUNK):
        name, path = configs[(i // FRAME_CHUNK) % len(configs)]
        tasks.append(
            {"kind": "frames", "config": path, "name": name, "seed": seed + i, "n": min(FRAME_CHUNK, n - i)}
        )
    run_tasks(tasks, lambda t, a: _frame_answer(table, t, a), jobs, timeout_s, _env())


def fuzz_configs(table: Table, n: int, jobs: int, seed: int, timeout_s: float) -> None:
    from fuzz_configs import REFERENCE_YAML, base_documents, damage_text, mutate_document
    from fuzz_runner import run_tasks

    os.environ.update(_env())
    docs, rng, tasks = base_documents(), random.Random(seed), []
    for _ in range(n):
        name = rng.choice(sorted(docs))
        m = (
            damage_text(REFERENCE_YAML.read_bytes(), rng)
            if rng.random() < 0.1
            else mutate_document(docs[name], rng)
        )
        tasks.append(
            {
                "kind": "config",
                "text": base64.b64encode(m.text).decode(),
                "what": m.what,
                "must_name": m.must_name,
            }
        )

    def answer(task: dict[str, Any], a: dict[str, Any]) -> None:
        if "passed" not in a:
            table.add(
                "configs",
                False,
                hangs=int("hang" in a),
                tracebacks=int("crash" in a),
                detail=f"{task['what']}: {a}",
            )
        else:
            wrong = int(not a["passed"] and not a["traceback"])
            table.add("configs", a["passed"], tracebacks=int(a["traceback"]), wrong=wrong, detail=a["detail"])

    run_tasks(tasks, answer, jobs, timeout_s, _env())


# ---------------------------------------------------------------------------------------------------------
# Damaged logs: estimatord replay as a subprocess
# ---------------------------------------------------------------------------------------------------------


def _replay(logs: list[Path], out_dir: Path, timeout_s: float) -> tuple[int | None, str]:
    from fuzz_runner import limit_memory

    out = str(out_dir / "{stem}.csv")
    cmd = [sys.executable, "-m", "estimatord", "replay", *map(str, logs), "--out", out, "--jobs", "1",
           "--progress", "never"]  # fmt: skip
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s * len(logs), env=_env(),
                              preexec_fn=limit_memory)  # fmt: skip
    except subprocess.TimeoutExpired:
        return None, ""
    return done.returncode, done.stderr


def _replay_batch(
    items: list[dict[str, Any]], out_dir: Path, timeout_s: float
) -> list[tuple[dict[str, Any], Any]]:
    from fuzz_logs import judge_replay

    def verdict(item: dict[str, Any], rc: int | None, err: str) -> Any:
        csv = out_dir / f"{item['path'].stem}.csv"
        return judge_replay(rc, err, csv, item["path"], item["reference"], item["intact_s"])

    rc, err = _replay([i["path"] for i in items], out_dir, timeout_s)
    if rc in (0, 1) and "Traceback" not in err:
        return [(i, verdict(i, 1 if f"error: {i['path']}" in err else 0, err)) for i in items]
    out = []
    for i in items:  # the call failed as a whole: find which file(s), one call each
        rc1, err1 = _replay([i["path"]], out_dir, timeout_s)
        out.append((i, verdict(i, rc1, err1)))
    return out


def _damaged_logs(work: Path, n: int, seed: int, formats: list[str] | None) -> list[dict[str, Any]]:
    from fuzz_logs import clean_frames, damage, intact_frames, write_clean

    frames = clean_frames()
    clean = write_clean(work / "clean", frames)
    refs: dict[str, Path] = {}
    for fmt, path in clean.items():
        rc, err = _replay([path], work / "clean", 600.0)
        assert rc == 0, f"the clean {fmt} log does not replay: {err[-800:]}"
        refs[fmt] = work / "clean" / f"{path.stem}.csv"
    rng, items = random.Random(seed), []
    counts = {"log": n, "asc": n, "blf": n, "trc": n, "mf4": (n + 1) // 2, "mf4-raw": n // 2}
    for fmt, count in counts.items():
        data = clean[fmt].read_bytes()
        for k in range(count):
            d = damage(data, fmt, rng)
            if formats and fmt not in formats:
                continue  # drawn all the same: the formats kept get the damage of a full run
            p = work / "damaged" / f"d{fmt.replace('-', '')}{k:04d}.{fmt.split('-')[0]}"
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_bytes(d.data)
            intact = intact_frames(data, fmt, d.offset, work)
            intact_s = frames[intact - 1].timestamp - frames[0].timestamp if intact else -1.0
            items.append(
                {"fmt": fmt, "path": p, "what": d.what, "reference": refs[fmt], "intact_s": intact_s}
            )
    return items


def fuzz_logs(
    table: Table, n: int, jobs: int, seed: int, timeout_s: float, work: Path, formats: list[str] | None = None
) -> None:
    items = _damaged_logs(work, n, seed, formats)
    batches = [items[i : i + LOG_BATCH] for i in range(0, len(items), LOG_BATCH)]
    out_dir = work / "out"
    out_dir.mkdir(exist_ok=True)
    with ThreadPoolExecutor(jobs) as pool:
        for results in pool.map(lambda b: _replay_batch(b, out_dir, timeout_s), batches):
            for item, v in results:
                table.add(f"logs {item['fmt']}", v.passed, tracebacks=int(v.traceback), hangs=int(v.hang),
                          data_lost=int(v.data_lost), wrong=int(v.wrong),
                          detail=f"{item['path'].name} ({item['what']}): {v.detail}")  # fmt: skip


def fuzz_kills(table: Table, n: int, jobs: int, seed: int, work: Path) -> None:
    from fuzz_state import kill_once

    def one(k: int) -> Any:
        return kill_once(work / "state" / str(k), random.Random(seed + k))

    temps = 0
    with ThreadPoolExecutor(jobs) as pool:
        for v in pool.map(one, range(n)):
            temps += v.temps_before_start
            table.add("kills", v.passed, tracebacks=int(v.traceback), hangs=int(v.hang),
                      data_lost=int(v.data_lost), wrong=int(v.wrong), detail=v.detail)  # fmt: skip
    print(f"kills: {temps} temporary files found after the kills, before the next start's cleanup")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="a small run of every class")
    ap.add_argument("--frames", type=int, default=None)
    ap.add_argument("--configs", type=int, default=None)
    ap.add_argument("--logs", type=int, default=None, help="damaged logs per format")
    ap.add_argument("--kills", type=int, default=None)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seed", type=int, default=13)
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds per item before it is a hang")
    ap.add_argument("--only", nargs="*", default=None, choices=("frames", "configs", "logs", "kills"))
    ap.add_argument("--formats", nargs="*", default=None, choices=LOG_FORMATS,
                    help="only these formats in the logs class (mf4: compressed, mf4-raw: not)")  # fmt: skip
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        _worker()
        return 0
    quick = args.quick
    sizes = {
        "frames": args.frames or (20_000 if quick else 1_000_000),
        "configs": args.configs or (40 if quick else 500),
        "logs": args.logs or (6 if quick else 200),
        "kills": args.kills or (10 if quick else 200),
    }
    only = args.only or list(sizes)
    print("sizes: " + ", ".join(f"{k} {v}" for k, v in sizes.items() if k in only), flush=True)
    table = Table()
    with tempfile.TemporaryDirectory(prefix="estimatord-fuzz-") as tmp:
        work = Path(tmp)
        for cls in only:
            t0 = time.perf_counter()
            if cls == "frames":
                fuzz_frames(table, sizes["frames"], args.jobs, args.seed, max(args.timeout, 600.0))
            elif cls == "configs":
                fuzz_configs(table, sizes["configs"], args.jobs, args.seed, args.timeout)
            elif cls == "logs":
                fuzz_logs(table, sizes["logs"], args.jobs, args.seed, args.timeout, work, args.formats)
            else:
                fuzz_kills(table, sizes["kills"], args.jobs, args.seed, work)
            print(f"{cls}: {time.perf_counter() - t0:.0f} s", flush=True)
    table.print()
    failed = sum(c["tried"] - c["passed"] for c in table.rows.values())
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
