"""User controllers for the tests (``controller = "tests.cosim.controllers:Name"``): each takes
``(vehicle_id, params, step_s)`` and satisfies ``vehicles.VehicleController``."""
from __future__ import annotations

from vehicles import Command, Outgoing, Received, Sensing


class RaisesAt:
    """Holds its speed, and divides by zero at step ``params["step"]``."""

    def __init__(self, vehicle_id: str, params: dict, step_s: float) -> None:
        self.fail_at, self.k = int(params["step"]), 0

    def receive(self, delivery: Received) -> bool:
        return False

    def step(self, sensing: Sensing) -> Command:
        self.k += 1
        if self.k > self.fail_at:
            return Command(1.0 / 0.0)
        return Command(0.0)


JOIN_PSID = 0x8001
"""PSID of the platoon join messages of the tests (a private-use PSID)."""


class JoinFollower:
    """Asks to join the platoon (an application message ``join?``) every second until the leader's
    ``welcome`` arrives, then accelerates by ``params["after_mps2"]``: its command shows when it was let in."""

    def __init__(self, vehicle_id: str, params: dict, step_s: float) -> None:
        self.id, self.after = vehicle_id, float(params.get("after_mps2", 0.5))
        self.welcomed_s: float | None = None

    def receive(self, delivery: Received) -> bool:
        m = delivery.message
        if getattr(m, "psid", None) == JOIN_PSID and m.payload == b"welcome " + self.id.encode():
            self.welcomed_s = delivery.t_rx_s if self.welcomed_s is None else self.welcomed_s
            return True
        return False

    def step(self, sensing: Sensing) -> Command:
        if self.welcomed_s is not None:
            return Command(self.after)
        ask = round(sensing.t_s * 10) % 10 == 0  # once a second
        return Command(0.0, messages=(Outgoing(JOIN_PSID, b"join? " + self.id.encode(), "traffic_efficiency",
                                               "AC_BE", relay=False, offset_s=0.01),) if ask else ())


class JoinLeader:
    """Holds its speed and answers every ``join?`` with ``welcome <id>``."""

    def __init__(self, vehicle_id: str, params: dict, step_s: float) -> None:
        self.pending: list[bytes] = []

    def receive(self, delivery: Received) -> bool:
        m = delivery.message
        if getattr(m, "psid", None) == JOIN_PSID and m.payload.startswith(b"join? "):
            self.pending.append(b"welcome " + m.payload[len(b"join? "):])
            return True
        return False

    def step(self, sensing: Sensing) -> Command:
        out, self.pending = tuple(Outgoing(JOIN_PSID, p, "traffic_efficiency", "AC_BE", relay=False, offset_s=0.02)
                                  for p in self.pending), []
        return Command(0.0, messages=out)


class NanAt:
    """Holds its speed, and commands NaN from step ``params["step"]`` on (a broken controller)."""

    def __init__(self, vehicle_id: str, params: dict, step_s: float) -> None:
        self.fail_at, self.k = int(params["step"]), 0

    def receive(self, delivery: Received) -> bool:
        return False

    def step(self, sensing: Sensing) -> Command:
        self.k += 1
        return Command(float("nan") if self.k > self.fail_at else 0.0)
