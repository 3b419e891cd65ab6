"""Simulator fidelity profiles for the ferrying experiments.

``ideal``: instant speed changes, contacts exchange instantly; the simulator then
matches the analytical predictions.

``emulation``: what the paper's emulation added (it blames "finite acceleration
and Wi-Fi-connection times" for Table II's excess over the predictions):
- ``max_accel_m_s2``: the ferry accelerates and brakes at a finite rate, and stops
  at each user (it turns there), so every leg costs ``speed / accel`` more than
  ``length / speed``;
- ``association_delay_s``: at each contact the ferry hovers while its radio
  associates with the user's access point before the exchange.
Both parameters were fitted to the paper's Table II measured columns (N = 2 and
N = 3 at once); see ``docs/stigmergy.md``.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Profile:
    name: str
    max_accel_m_s2: float | None = None
    association_delay_s: float = 0.0

    def sim_options(self) -> dict:
        return {"max_accel_m_s2": self.max_accel_m_s2, "stop_at_waypoints": True}

    def comms(self) -> dict:
        return {"association_delay_s": self.association_delay_s}


PROFILES = {
    "ideal": Profile("ideal"),
    "emulation": Profile("emulation", max_accel_m_s2=40.0, association_delay_s=2.5),
}


def profile(name: str) -> Profile:
    try:
        return PROFILES[name]
    except KeyError:
        raise ValueError(f"unknown fidelity profile '{name}' (one of: {', '.join(PROFILES)})") from None
