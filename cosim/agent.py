"""The reference agent of the protocol (docs/protocol.md): hosts vehicles' controllers and answers
ticks over zenoh. The co-simulator starts it for its built-in agents; a person starts it for an
external vehicle:

    python -m cosim.agent --vehicle v5 --secret-file PATH [--connect ENDPOINT]

The secret (``--secret-file``, mode 0600, or the environment variable COSIM_SECRET) says where to
connect, the run's key token, the agent's name and key, and the zenoh password; it is never taken
from the command line. Exit status: 0 after the run's Stop; 1 when the orchestrator is gone, a
controller fails or the join times out; 2 on bad arguments or secret; 3 when the orchestrator
refuses the agent (another protocol version, another vehicle). It writes to stderr only.
"""
from __future__ import annotations

import argparse
import os
import queue
import secrets
import sys
import time
from pathlib import Path

import zenoh

from cosim import bus
from cosim import messages as wire
from cosim.host import ControllerError, VehicleHost

JOIN_TIMEOUT_S = 60.0
"""How long the agent tries to join by default (s)."""
JOIN_RETRY_S = 0.5
"""Wait between join attempts while the orchestrator does not answer (s)."""
EXIT_OK, EXIT_LOST, EXIT_BAD_INPUT, EXIT_REFUSED = 0, 1, 2, 3

_STOP, _GONE, _CRASH = "stop", "gone", "crash"


class Agent:
    """The hosted vehicles and the step last answered; pure (no I/O), fed one tick at a time."""

    def __init__(self, config: wire.Config, session: str) -> None:
        self.hosts = {v.index: VehicleHost(v, config.step_s) for v in config.vehicles}
        self.session = session
        self.last_step: int | None = None
        self.rejected = self.late = 0

    def answer(self, body: bytes | None) -> bytes | None:
        """The encoded reply to an unsealed tick, or None (counted) if it is not a valid new tick."""
        if body is None:
            self.rejected += 1
            return None
        try:
            tick = wire.decode_tick(body)
        except wire.DecodeError:
            self.rejected += 1
            return None
        if any(v.vehicle not in self.hosts for v in tick.vehicles):
            self.rejected += 1
            return None
        if self.last_step is not None and tick.step <= self.last_step:
            self.late += 1
            return None
        self.last_step = tick.step
        return wire.encode(wire.Reply(tick.step, self.session,
                                      [self.hosts[v.vehicle].handle(v) for v in tick.vehicles]))


class Refused(Exception):
    """The orchestrator refused to configure this agent."""


def join(session: zenoh.Session, secret: bus.Secret, hello: wire.Hello, timeout_s: float) -> wire.Config:
    """Ask the orchestrator for this agent's Config until it answers (Refused on a refusal)."""
    key = bus.join_key(secret.run, secret.agent)
    payload = bus.seal(secret.key_bytes, key, wire.encode(hello))
    deadline = time.monotonic() + timeout_s
    while True:
        for reply in session.get(key, payload=payload, timeout=max(min(5.0, deadline - time.monotonic()), 0.1)):
            if reply.ok is None:
                continue
            body = bus.unseal(secret.key_bytes, key + "/config", reply.ok.payload.to_bytes())
            try:
                answer = wire.decode_join_reply(body) if body is not None else None
            except wire.DecodeError:
                answer = None
            if answer is None:
                continue  # (not from the orchestrator)
            if not answer.ok or answer.config is None:
                raise Refused(answer.reason or "refused")
            return answer.config
        if time.monotonic() >= deadline:
            raise TimeoutError(f"no orchestrator answered at {secret.endpoint} within {timeout_s:g} s")
        time.sleep(JOIN_RETRY_S)


def serve(secret: bus.Secret, vehicles: list[str], join_timeout_s: float = JOIN_TIMEOUT_S) -> int:
    """Join, then answer ticks until the run's Stop (0) or until the orchestrator is gone (1)."""
    events: queue.SimpleQueue[str] = queue.SimpleQueue()
    run, key, name = secret.run, secret.key_bytes, secret.agent
    mode = secret.mode
    with zenoh.open(bus.zenoh_config(None, [secret.endpoint], mode=mode, password=secret.password)) as session:
        session_id = secrets.token_hex(8)
        config = join(session, secret, wire.Hello(wire.PROTOCOL_VERSION, name, session_id, vehicles), join_timeout_s)
        agent = Agent(config, session_id)
        orchestrator = bus.alive_key(run, bus.ORCHESTRATOR)

        def on_orchestrator(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.DELETE:
                events.put(_GONE)

        def on_stop(sample: zenoh.Sample) -> None:
            body = bus.unseal(key, bus.stop_key(run, name), sample.payload.to_bytes())
            if body is None:
                agent.rejected += 1
            else:
                events.put(_STOP)

        tick_key, reply_key = bus.tick_key(run, name), bus.reply_key(run, name)
        reply = session.declare_publisher(reply_key, express=True, congestion_control=zenoh.CongestionControl.BLOCK)

        def on_tick(sample: zenoh.Sample) -> None:  # answered on zenoh's thread: no hand-over
            try:
                out = agent.answer(bus.unseal(key, tick_key, sample.payload.to_bytes()))
                if out is not None:
                    reply.put(bus.seal(key, reply_key, out))
            except ControllerError as err:
                print(f"agent {name}: {err}", file=sys.stderr)
                events.put(_CRASH)
            except Exception as err:  # noqa: BLE001 - anything else ends the agent, which the run reports
                print(f"agent {name}: {type(err).__name__}: {err}", file=sys.stderr)
                events.put(_CRASH)

        # callback subscribers live as long as the session; the token as long as its object
        session.liveliness().declare_subscriber(orchestrator, on_orchestrator)
        session.declare_subscriber(bus.stop_key(run, name), on_stop)
        session.declare_subscriber(tick_key, bus.direct(on_tick))
        token = session.liveliness().declare_token(bus.alive_key(run, name))  # ready
        while True:
            event = events.get()
            if event != _GONE or not list(session.liveliness().get(orchestrator, timeout=2.0)):
                break  # (a DELETE of the orchestrator's token is confirmed: nobody can fake it away)
        token.undeclare()
    if agent.rejected or agent.late:
        print(f"agent {name}: dropped {agent.rejected} unauthenticated or malformed and {agent.late} "
              "late message(s)", file=sys.stderr)
    if event == _GONE:
        print(f"agent {name}: the orchestrator of run {config.run_id} is gone", file=sys.stderr)
    return EXIT_OK if event == _STOP else EXIT_LOST


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m cosim.agent", description=__doc__.split("\n")[0])
    ap.add_argument("--secret-file", type=Path, help="the agent's secret (mode 0600); default: $COSIM_SECRET")
    ap.add_argument("--vehicle", action="append", default=[], help="a vehicle this agent offers to host (external agents)")
    ap.add_argument("--connect", help="zenoh endpoint of the orchestrator or router (default: the secret's)")
    ap.add_argument("--mode", choices=("peer", "client"), help="zenoh mode (default: the secret's)")
    ap.add_argument("--run-id", help="the run's id (for logs; the secret decides what the agent joins)")
    ap.add_argument("--agent", help="the agent's name (checked against the secret's)")
    ap.add_argument("--join-timeout", type=float, default=JOIN_TIMEOUT_S, help="how long to try to join, s")
    args = ap.parse_args(argv)
    os.environ.setdefault("ZENOH_RUNTIME", bus.AGENT_RUNTIME)  # before zenoh starts
    try:
        secret = bus.Secret.read(args.secret_file)
        if args.agent is not None and args.agent != secret.agent:
            raise bus.BusError(f"--agent {args.agent}: the secret is for agent {secret.agent}")
        if args.connect:
            bus.check_endpoint(args.connect, "--connect")
        secret = bus.Secret(secret.protocol, args.connect or secret.endpoint, args.mode or secret.mode,
                            secret.run, secret.agent, secret.key, secret.password)
    except bus.BusError as err:
        print(f"agent: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        return serve(secret, args.vehicle, args.join_timeout)
    except Refused as err:
        print(f"agent {secret.agent}: refused by the orchestrator: {err}", file=sys.stderr)
        return EXIT_REFUSED
    except (TimeoutError, ValueError, ControllerError) as err:
        print(f"agent {secret.agent}: {err}", file=sys.stderr)
        return EXIT_LOST
    except zenoh.ZError as err:  # e.g. nobody listening at the endpoint, or the password refused
        print(f"agent {secret.agent}: zenoh: {err}", file=sys.stderr)
        return EXIT_LOST
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
