"""examples/aggregation_crazyflie.yaml on four emulated Crazyflies, two per emulator (the paper's two per
radio), through the real cflib in real time."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

pytest.importorskip("cflib")

from hail import parse_config, run_async  # noqa: E402
from crazyflie_harness import Emulator  # noqa: E402

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_the_crazyflie_example_is_the_simulated_one_with_the_driver_lines_changed():
    sim = yaml.safe_load((EXAMPLES / "aggregation.yaml").read_text())
    cf = yaml.safe_load((EXAMPLES / "aggregation_crazyflie.yaml").read_text())
    assert cf["defaults"]["driver"] == "crazyflie"
    for key in ("world", "ground_nodes", "algorithm", "run"):
        assert cf[key] == sim[key], key
    prefixes = {v["address"].rsplit(":", 1)[1][:-1] for v in cf["vehicles"]}
    assert len(prefixes) == 2 and all(sum(v["address"].rsplit(":", 1)[1][:-1] == p for v in cf["vehicles"]) == 2
                                      for p in prefixes)  # two Crazyflies per radio (URI prefix)
    parse_config(cf)


@pytest.mark.slow
@pytest.mark.realtime
async def test_the_aggregation_example_runs_on_four_emulated_crazyflies(tmp_path, monkeypatch):
    monkeypatch.setenv("HAIL_AGGREGATION_SECRET", "a secret for the Crazyflie flight")
    data = yaml.safe_load((EXAMPLES / "aggregation_crazyflie.yaml").read_text())
    corners = [n["position"][:2] for n in data["ground_nodes"]]
    starts = [["--start", f"{x},{y}"] for x, y in corners]
    with Emulator(starts[0] + starts[1], count=2) as radio0, Emulator(starts[2] + starts[3], count=2) as radio1:
        ports = radio0.ports + radio1.ports
        for v, port in zip(data["vehicles"], ports):
            v["address"] = f"udp://127.0.0.1:{port}"
        data["defaults"]["options"] = {"cache_dir": str(tmp_path)}
        data["run"].update(duration_s=45.0, progress=False)
        result = await run_async(parse_config(data), stop_on_signals=False)
    assert result.stopped_by == "duration" and result.clock == "real", result.error
    summary = result.algorithm
    done = [r for r in summary["cycles"] if not r["timed_out"]]
    assert len(done) >= 2, summary["cycles"]
    assert summary["messages"]["coordination"] == 0 and summary["messages"]["data"] >= len(done)
    assert summary["min_separation_m"] >= summary["safety_distance_m"]
    assert summary["outside_fence_samples"] == 0
    for vid, v in result.vehicles.items():
        assert v["rejected"] == 0, (vid, v)
