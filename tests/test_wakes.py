"""How often the daemon wakes (estimatord.wakes): one output slot, on buses whose frames carry a time."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from estimatord.config import Config, load_config
from estimatord.wakes import ticks_per_wake

REPO = Path(__file__).resolve().parents[1]


def _with_cycles(cfg: Config, **cycle_s: float) -> Config:
    outputs = {
        role: dataclasses.replace(f, cycle_time_s=cycle_s.get(role, f.cycle_time_s))
        for role, f in cfg.outputs.items()
    }
    return dataclasses.replace(cfg, outputs=outputs)


def test_the_reference_car_wakes_at_its_shortest_output_cycle() -> None:
    cfg = load_config(None)
    assert sorted(f.cycle_time_s for f in cfg.outputs.values()) == [0.05, 0.1, 0.1]
    assert ticks_per_wake(cfg, 0.01, "socketcan", custom_bus=False) == 5
    assert ticks_per_wake(cfg, 0.01, "udp_multicast", custom_bus=False) == 5


def test_the_truck_wakes_at_most_every_50_ms() -> None:
    cfg = load_config(REPO / "config" / "truck_j1939.yaml")
    assert min(f.cycle_time_s for f in cfg.outputs.values() if f.enabled) >= 0.1  # 100 ms and 1 s
    assert ticks_per_wake(cfg, 0.01, "socketcan", custom_bus=False) == 5


@pytest.mark.parametrize(
    ("cycles", "want"),
    [({"gradient": 0.02}, 2), ({"gradient": 0.03}, 1), ({"gradient": 0.04, "mass": 0.2, "status": 0.2}, 4),
     ({"gradient": 0.025}, 1)],  # 25 ms is off the 10 ms tick grid: every tick
)
def test_the_wake_divides_every_output_cycle(cycles: dict[str, float], want: int) -> None:
    cfg = _with_cycles(load_config(None), **cycles)
    assert ticks_per_wake(cfg, 0.01, "socketcan", custom_bus=False) == want


def test_buses_without_receive_times_wake_at_every_tick() -> None:
    cfg = load_config(None)
    assert ticks_per_wake(cfg, 0.01, "virtual", custom_bus=False) == 1
    assert ticks_per_wake(cfg, 0.01, "pcan", custom_bus=False) == 1
    assert ticks_per_wake(cfg, 0.01, "socketcan", custom_bus=True) == 1  # the demo's in-process bus
