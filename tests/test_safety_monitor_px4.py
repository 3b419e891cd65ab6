"""The safety monitor on an emulated PX4 through the real MAVSDK, in real time: a gust pushes the
vehicle hovering near the fence's edge out of the fence; the monitor closes the gate with
OUT_OF_BOUNDS, brings it back inside to its layer and Autonomy Mode resumes. Once per emulator
profile (ideal: exact estimate; realistic: a wandering estimate and PX4-like response)."""

from __future__ import annotations

import asyncio

import pytest

pytest.importorskip("mavsdk")
pytest.importorskip("pymavlink")

pytestmark = pytest.mark.slow  # real MAVSDK against emulator processes, in real time

from hail import Algorithm, CommandCancelled, CommandRejected, Reason, build_run, clock, parse_config, registry, run_async  # noqa: E402
from px4_harness import FAST, ORIGIN, Emulator, free_port_range, udp_port_free  # noqa: E402

HALF_M = 15.0  # the fence: a 30 m square about the origin
EDGE_X_M = 10.0  # where the vehicle hovers, 5 m from the east edge
# East gusts (m/s, s) stronger than the vehicle can hold against: it drifts several metres out.
# (Offboard, PX4's position loop holds a gust of w m/s off at about w / MPC_XY_P metres.)
GUST = {"ideal": (6.0, 3.0), "realistic": (8.0, 4.0)}
GUST_AT_S = {"ideal": 25.0, "realistic": 40.0}  # after the emulator starts: hovering by then
DURATION_S = {"ideal": 70.0, "realistic": 75.0}
ARMABLE_AFTER_S = {"ideal": 0.0, "realistic": 11.0}  # realistic PX4 refuses to arm for 5-10 s after boot


class HoverNearTheEdge(Algorithm):
    """Fly to (EDGE_X_M, 0) at the launch layer and hover there; after a closed gate, fly there again."""

    async def run(self, ctx):
        agent = ctx.agents[0]
        while True:
            try:
                await agent.wait_autonomous()
                z = agent.layer_m if agent.layer_m is not None else agent.state.position.z
                cmd = await agent.goto((EDGE_X_M, 0.0, z), 2.0)
                await cmd.arrived(timeout_s=60)
                ctx.recorder.record("at_edge", clock.now(), agent.id)
                while agent.autonomous:
                    await clock.sleep(0.2)
            except CommandRejected as exc:
                if not isinstance(exc, CommandCancelled) and exc.reason is not Reason.NOT_AUTONOMOUS:
                    raise
                await clock.sleep(0.5)


@pytest.fixture
def hover():
    local = {g: dict(v) for g, v in registry._local.items()}
    registry.register(registry.ALGORITHMS, "t-hover-near-the-edge", HoverNearTheEdge)
    yield
    for g, v in local.items():
        registry._local[g].clear()
        registry._local[g].update(v)
        for key in [k for k in registry._loaded if k[0] == g and k[1] not in v]:
            del registry._loaded[key]


def _config(port: int, duration_s: float) -> dict:
    square = [[-HALF_M, -HALF_M], [HALF_M, -HALF_M], [HALF_M, HALF_M], [-HALF_M, HALF_M]]
    return {
        "world": {"origin": {"lat_deg": ORIGIN[0], "lon_deg": ORIGIN[1], "alt_m": ORIGIN[2]},
                  "geofence": {"polygon": square, "altitude_min_m": -5.0, "altitude_max_m": 25.0},
                  "limits": {"max_speed_m_s": 2.0, "max_vertical_speed_m_s": 1.5},
                  # The fence is what this test is about: the speed a gust gives the vehicle must not trip
                  # first (a speed trip brakes, and only then looks whether it ended outside).
                  "safety": {"speed_for_s": 5.0}},
        "vehicles": [{"id": "px4", "driver": "mavsdk", "address": f"udpin://127.0.0.1:{port}",
                      "options": {"system_id": 1}}],
        "algorithm": {"name": "t-hover-near-the-edge"},
        "run": {"duration_s": duration_s, "progress": False, "connect_timeout_s": 30,
                "launch": {"altitude_m": 5.0, "timeout_s": 60}},
    }


@pytest.mark.realtime
@pytest.mark.parametrize("profile", ["ideal", "realistic"])
async def test_a_gust_out_of_the_fence_is_brought_back_inside(hover, profile):
    base = free_port_range(1)
    ve, duration_s = GUST[profile]
    emu = Emulator(["--base-port", str(base), "--count", "1", "--fix-delay", "0.2", *FAST,
                    "--origin=" + ",".join(map(str, ORIGIN)), "--start", "0,0", "--profile", profile,
                    "--seed", "3", "--gust", f"{GUST_AT_S[profile]:g}:{ve:g},0:{duration_s:g}"], 1)
    try:
        await asyncio.sleep(ARMABLE_AFTER_S[profile])
        run = build_run(parse_config(_config(base, DURATION_S[profile])))
        events: list[dict] = []
        commands: list[dict] = []
        xs: list[tuple[float, float]] = []

        def follow(kind: str, rec: dict) -> None:
            if kind == "state" and rec["state"].position.is_finite():
                xs.append((rec["state"].time_s, rec["state"].position.x))
            elif kind in ("event", "command"):
                (events if kind == "event" else commands).append({"t": clock.now(), **rec})

        run.events.listen(follow)
        result = await run_async(run, stop_on_signals=False)
        print(f"at edge {result.recorder.series('at_edge', 'px4')}")
        print("\n".join(f"{e['t']:.1f} {e['event']} {e['detail']}" for e in events))
        print("\n".join(f"{c['t']:.1f} {c['path']} {c['command']} {c['accepted']} {c.get('target')}" for c in commands))
        print(" ".join(f"{t:.0f}:{x:.1f}" for t, x in xs[::20]))
    finally:
        assert emu.stop() == 0, emu.stderr
    assert udp_port_free(base)
    assert result.stopped_by == "duration", result.error
    names = [e["event"] for e in events]
    at_edge = result.recorder.series("at_edge", "px4")
    assert at_edge, f"never hovered near the edge: {names}"

    # The gust trips the monitor, not the approach (a gust that keeps pushing may trip it again while
    # it recovers: the recovery restarts).
    trips = [e for e in events if e["event"] == "safety_trip"]
    assert trips and trips[0]["t"] > at_edge[0][0], events
    assert {e["reason"] for e in trips} == {"OUT_OF_BOUNDS"}, trips
    assert "m outside the geofence at (" in trips[0]["detail"] and trips[0]["value"] > 0
    assert max(x for _, x in xs) > HALF_M + 1.0  # it really was pushed out
    off = [e for e in events if e["event"] == "autonomy_off" and e["t"] >= trips[0]["t"]][0]
    assert off["detail"].startswith("OUT_OF_BOUNDS: ")

    recovered = [e for e in events if e["event"] == "safety_recovered"]
    assert recovered, [(e["event"], e["detail"]) for e in events]
    assert not [e for e in events if e["event"] == "safety_recovery_failed"]
    t_back = recovered[-1]["t"]
    back_xs = [x for t, x in xs if t >= t_back]
    assert back_xs and max(back_xs) < HALF_M  # inside from then on
    safety = [c for c in commands if c["path"] == "safety"]
    gotos = [c for c in safety if c["command"] == "goto"]
    assert gotos and all(c["accepted"] for c in safety)
    assert gotos[0]["target"][0] == pytest.approx(HALF_M - 1.0, abs=0.01)  # inset 1 m
    assert all(c["speed_m_s"] <= 1.0 for c in gotos)
    resumed = [e for e in events if e["event"] == "autonomy_on" and e["t"] >= t_back]
    assert resumed, "Autonomy Mode did not resume"
    assert [t for t, _ in at_edge if t > resumed[0]["t"]], "the algorithm did not carry on"
