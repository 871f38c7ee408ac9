"""A controller-host process: hosts one or more vehicles' controllers and answers ticks over zenoh.

    python -m cosim.agent --run-id ID --agent AGENT --connect tcp/127.0.0.1:PORT --hosts FILE

FILE holds ``encode_hosts`` bytes of the vehicles this process hosts. The agent answers every tick
message (``encode(list[Tick])``, one Tick per hosted vehicle, all for one step later than the last
it answered) with ``encode(list[Reply])``; anything else on its tick key is counted and dropped.
It exits with status 0 on the run's stop message and with status 1 when the orchestrator's
liveliness token goes away (or is not there at start). It writes to stderr only.
"""
from __future__ import annotations

import argparse
import os
import queue
import sys
import traceback
from pathlib import Path

import zenoh

from cosim import bus
from cosim.host import VehicleHost, decode_hosts
from cosim.messages import DecodeError, Tick, decode_ticks, encode

START_TIMEOUT_S = 5.0
"""How long the agent looks for the orchestrator's liveliness token at start (s)."""

_STOP, _GONE, _CRASH = "stop", "gone", "crash"


class Agent:
    """The hosted vehicles and the step they last answered; pure (no I/O), fed one payload at a time."""

    def __init__(self, hosts: list[VehicleHost]) -> None:
        self.hosts = {h.vehicle_id: h for h in hosts}
        self.last_step: int | None = None
        self.dropped = 0

    def answer(self, payload: bytes) -> bytes | None:
        """The encoded replies to a tick message, or None (and one more dropped) if it is malformed."""
        ticks = self._valid(payload)
        if ticks is None:
            self.dropped += 1
            return None
        self.last_step = ticks[0].step
        return encode([self.hosts[t.vehicle].handle(t) for t in ticks])

    def _valid(self, payload: bytes) -> list[Tick] | None:
        try:
            ticks = decode_ticks(payload)
        except DecodeError:
            return None
        vehicles = [t.vehicle for t in ticks]
        steps = {t.step for t in ticks}
        if len(vehicles) != len(self.hosts) or set(vehicles) != self.hosts.keys() or len(steps) != 1:
            return None
        step = steps.pop()
        return ticks if self.last_step is None or step > self.last_step else None


def run(run_id: str, agent_id: str, connect: list[str], hosts: list[VehicleHost],
        mode: str = "peer") -> int:
    """Serve ticks until the stop message (returns 0) or the orchestrator is gone (returns 1)."""
    agent = Agent(hosts)
    events: queue.SimpleQueue[tuple[str, bytes]] = queue.SimpleQueue()
    orchestrator = bus.alive_key(run_id, bus.ORCHESTRATOR)

    def on_orchestrator(sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.DELETE:
            events.put((_GONE, b""))

    with zenoh.open(bus.zenoh_config(connect=connect, mode=mode)) as session:
        # callback subscribers live as long as the session; the token as long as its object
        session.liveliness().declare_subscriber(orchestrator, on_orchestrator)
        if not list(session.liveliness().get(orchestrator, timeout=START_TIMEOUT_S)):
            print(f"agent {agent_id}: no orchestrator for run {run_id}", file=sys.stderr)
            return 1
        session.declare_subscriber(bus.stop_key(run_id), lambda _: events.put((_STOP, b"")))
        reply = session.declare_publisher(bus.reply_key(run_id, agent_id), express=True,
                                          congestion_control=zenoh.CongestionControl.BLOCK)

        def on_tick(sample: zenoh.Sample) -> None:  # answered on zenoh's thread: no hand-over
            try:
                if (out := agent.answer(sample.payload.to_bytes())) is not None:
                    reply.put(out)
            except Exception:  # noqa: BLE001 - a controller error ends the agent, which the run reports
                traceback.print_exc()
                events.put((_CRASH, b""))

        session.declare_subscriber(bus.tick_key(run_id, agent_id), bus.direct(on_tick))
        token = session.liveliness().declare_token(bus.alive_key(run_id, agent_id))  # ready
        event = events.get()
        token.undeclare()
    if agent.dropped:
        print(f"agent {agent_id}: dropped {agent.dropped} malformed tick message(s)", file=sys.stderr)
    if event[0] == _CRASH:
        return 1
    if event[0] == _GONE:
        print(f"agent {agent_id}: orchestrator of run {run_id} is gone", file=sys.stderr)
        return 1
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m cosim.agent", description=__doc__.split("\n")[0])
    ap.add_argument("--run-id", required=True)
    ap.add_argument("--agent", required=True, help="agent id, one key chunk (no '/')")
    ap.add_argument("--connect", required=True, action="append",
                    help="zenoh endpoint of the orchestrator or router (repeatable)")
    ap.add_argument("--hosts", required=True, type=Path, help="encode_hosts bytes of the vehicles")
    ap.add_argument("--mode", choices=("peer", "client"), default="peer",
                    help="zenoh mode: peer of the orchestrator, client of a router")
    args = ap.parse_args(argv)
    os.environ.setdefault("ZENOH_RUNTIME", bus.AGENT_RUNTIME)  # before zenoh starts
    hosts = [VehicleHost(v, i, cfg) for v, i, cfg in decode_hosts(args.hosts.read_bytes())]
    try:
        return run(args.run_id, args.agent, args.connect, hosts, args.mode)
    except zenoh.ZError as e:  # e.g. nobody listening at the endpoints
        print(f"agent {args.agent}: zenoh: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
