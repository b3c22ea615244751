"""Issue 16 finding 1, the daemon's side: a mapped input message that stops arriving is named once in the log
(with the inputs it disables) when its absence begins and once when it returns, the status frame's
HealthInputMissing bit is set while it is absent, and the periodic summary counts it per message. A message
whose every frame is dropped (a wrong data ID, finding 3) is absent too, and the line says why. The real
daemon in-process on a virtual bus and a virtual clock (test_daemon_state.run_daemon), through its own tick
path: nothing depends on timing."""

from __future__ import annotations

from pathlib import Path

import can
import pytest
from test_daemon_state import named, run_daemon
from tools_support import synthetic_signals

from estimatord.config import Config, load_config

GAP = (1.0, 2.0)  # s after READY: no ESP_Dynamics frame in this window
DURATION_S = 3.5


@pytest.fixture(scope="module")
def cfg() -> Config:
    return load_config(None)


def test_an_absent_message_is_named_once_with_its_inputs_and_sets_the_health_bit(
    cfg: Config, tmp_path: Path
) -> None:
    dyn = cfg.messages["ESP_Dynamics"]

    def in_gap(m: can.Message) -> bool:  # the player stamps each frame with its time from the start
        return m.arbitration_id == dyn.frame_id and GAP[0] <= m.timestamp < GAP[1]

    signals = synthetic_signals(cfg, DURATION_S)
    run = run_daemon(cfg, tmp_path / "state.json", DURATION_S, signals, lose=in_gap)
    assert run.rc == 0
    missing = named(run, "input_message_missing")
    returned = named(run, "input_message_returned")
    assert [e["message"] for e in missing] == ["ESP_Dynamics"], missing
    assert missing[0]["disables"] == ["ax_mps2", "ay_mps2", "yaw_rate_rps", "abs_active", "esc_active"]
    assert missing[0]["timeout_ms"] == pytest.approx(dyn.timeout_s * 1e3)
    assert missing[0]["why"] == "no frame of it on the bus"
    assert [e["message"] for e in returned] == ["ESP_Dynamics"]
    # The absence lasted the gap less the timeout (frames every 10 ms: within a cycle of it).
    gap_s = GAP[1] - GAP[0]
    assert gap_s - dyn.timeout_s - 0.02 <= returned[0]["absent_s"] <= gap_s
    # The bit: set in the status frames sent while absent, clear before and after: one edge up, one down.
    status = [(t, v) for t, (r, v) in zip(run.output_times, run.outputs, strict=True) if r == "status"]
    bits = [v["input_missing"] for _, v in status]
    edges = [i for i in range(1, len(bits)) if bits[i] != bits[i - 1]]
    assert bits[0] == 0.0 and bits[-1] == 0.0 and len(edges) == 2, bits
    on_s = status[edges[1]][0] - status[edges[0]][0]
    cycle = cfg.outputs["status"].cycle_time_s
    assert gap_s - dyn.timeout_s - 2 * cycle <= on_s <= gap_s + 2 * cycle
    # The periodic summary's fields, as the "stopped" line carries them: counted per message, none missing.
    stopped = named(run, "stopped")[0]
    assert stopped["message_faults"]["ESP_Dynamics"]["timeout"] == 1
    assert all("timeout" not in c for n, c in stopped["message_faults"].items() if n != "ESP_Dynamics")
    assert stopped["messages_missing"] == []
    assert stopped["rx_kernel_drops"] is None  # python-can's virtual bus has no kernel drop count to give


def test_a_message_whose_every_frame_is_dropped_is_missing_and_says_why(cfg: Config, tmp_path: Path) -> None:
    dyn = cfg.messages["ESP_Dynamics"]
    run = run_daemon(
        cfg,
        tmp_path / "state.json",
        DURATION_S,
        synthetic_signals(cfg, DURATION_S),
        corrupt=lambda _k, m: m.arbitration_id == dyn.frame_id,  # its checksum fails, as with a wrong data ID
    )
    missing = named(run, "input_message_missing")
    assert [e["message"] for e in missing] == ["ESP_Dynamics"]
    assert missing[0]["dropped_because"] == "bad_checksum" and missing[0]["dropped_frames"] >= 1
    assert missing[0]["why"] == "its frames arrive but are dropped (bad_checksum)"
    assert not named(run, "input_message_returned")
    status = [v for r, v in run.outputs if r == "status"]
    assert status[-1]["input_missing"] == 1.0
    stopped = named(run, "stopped")[0]
    assert stopped["messages_missing"] == ["ESP_Dynamics"]
    assert stopped["message_faults"]["ESP_Dynamics"]["bad_checksum"] > 100
    assert next(iter(stopped["message_faults"])) == "ESP_Dynamics"  # worst first
