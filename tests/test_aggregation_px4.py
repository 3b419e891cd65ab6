"""The aggregation example on four emulated PX4s, with nothing changed but the driver lines: real MAVSDK
over loopback, in real time."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

pytest.importorskip("mavsdk")

from hail import parse_config, run_async  # noqa: E402
from px4_harness import FAST, Emulator, free_port_range, udp_port_free  # noqa: E402

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _on_px4(data: dict, base_port: int, duration_s: float) -> dict:
    """The driver lines: ``mavsdk``, an address per vehicle, and the driver's minimum layer height lowered
    (the ideal emulator's positions are exact, so 1.5 m is safe on it)."""
    data["defaults"]["driver"] = "mavsdk"
    data["defaults"]["options"] = {"min_height_m": 0.0}
    for i, v in enumerate(data["vehicles"]):
        v["address"] = f"udpin://127.0.0.1:{base_port + i}"
        v["options"] = {"system_id": i + 1}
        v.pop("start")  # the emulator boots each vehicle there instead
    data["run"]["duration_s"] = duration_s
    data["run"]["progress"] = False
    return data


@pytest.mark.slow
@pytest.mark.realtime
async def test_the_aggregation_example_runs_on_four_emulated_px4s(monkeypatch):
    monkeypatch.setenv("HAIL_AGGREGATION_SECRET", "a secret for the emulated flight")
    data = yaml.safe_load((EXAMPLES / "aggregation.yaml").read_text())
    o = data["world"]["origin"]
    starts = [f"{v['start'][0]},{v['start'][1]}" for v in data["vehicles"]]
    base = free_port_range(4)
    emu = Emulator(["--base-port", str(base), "--count", "4", "--fix-delay", "0.2", *FAST,
                    f"--origin={o['lat_deg']},{o['lon_deg']},{o['alt_m']}",
                    *[a for s in starts for a in ("--start", s)]], 4)
    try:
        result = await run_async(parse_config(_on_px4(data, base, 45.0)), stop_on_signals=False)
    finally:
        assert emu.stop() == 0, emu.stderr
    assert result.stopped_by == "duration" and result.clock == "real", result.error
    assert all(udp_port_free(base + i) for i in range(4))
    summary = result.algorithm
    done = [r for r in summary["cycles"] if not r["timed_out"]]
    assert len(done) >= 2, summary["cycles"]
    assert summary["messages"]["coordination"] == 0 and summary["messages"]["data"] >= len(done)
    assert summary["min_separation_m"] >= summary["safety_distance_m"]
    assert summary["outside_fence_samples"] == 0
    for vid, v in result.vehicles.items():
        assert v["rejected"] == 0, (vid, v)
