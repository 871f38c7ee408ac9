"""How the orchestrator reaches the vehicle controllers: in-process calls or agent processes over zenoh.

Both transports have one interface (``launch``, ``start``, ``send`` and ``receive`` or both in
one ``step``, ``stop``, ``close``, ``wall_barrier_s``) and give identical replies for identical
ticks: the agents run the same ``VehicleHost`` and MessagePack carries floats as IEEE doubles.
"""
from __future__ import annotations

import os
import queue
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Collection, Iterable
from pathlib import Path

import zenoh

from cosim import bus
from cosim.host import HostEntry, VehicleHost, encode_hosts
from cosim.messages import DecodeError, Reply, Tick, decode_replies, encode

POLL_S = 0.1
"""How often a waiting barrier checks that the agent processes still run (s)."""
GONE_EXIT_WAIT_S = 0.5
"""When an agent's token goes, how long to wait for its process to exit and say why, s."""
STOP_WAIT_S = 2.0
"""How long ``close`` waits for the agents to exit before killing them (s)."""


class AgentLost(RuntimeError):
    """An agent process died, lost its liveliness token or did not answer in time."""

    def __init__(self, vehicles: Iterable[str], reason: str) -> None:
        self.vehicles = list(vehicles)
        self.reason = reason
        super().__init__(f"lost the controller of vehicle(s) {', '.join(self.vehicles)}: {reason}")


def group_vehicles(entries: list[HostEntry], agents_per_process: int) -> list[list[HostEntry]]:
    """Contiguous chunks of ``agents_per_process`` vehicles (the last may be shorter), one per process."""
    if agents_per_process < 1:
        raise ValueError(f"agents_per_process must be >= 1, got {agents_per_process}")
    return [entries[i:i + agents_per_process] for i in range(0, len(entries), agents_per_process)]


def _check_ticks(ticks: list[Tick], vehicles: Collection[str], last_step: int | None) -> int:
    """The step of ``ticks`` if they are one per vehicle, all for one step after ``last_step``."""
    steps = {t.step for t in ticks}
    names = [t.vehicle for t in ticks]
    if len(steps) != 1 or len(names) != len(vehicles) or set(names) != set(vehicles):
        raise ValueError(f"a step needs one tick per vehicle {sorted(vehicles)} and one step number;"
                         f" got vehicles {names}, steps {sorted(steps)}")
    step = steps.pop()
    if last_step is not None and step <= last_step:
        raise ValueError(f"step {step} does not follow step {last_step}")
    return step


class _Lockstep:
    """``step``: ``send`` then ``receive``; between the two the caller may do other work while the
    controllers answer."""

    def send(self, ticks: list[Tick]) -> None:
        raise NotImplementedError

    def receive(self) -> list[Reply]:
        raise NotImplementedError

    def step(self, ticks: list[Tick]) -> list[Reply]:
        """Each vehicle's reply to its tick, in the order of ``ticks``."""
        self.send(ticks)
        return self.receive()


class InprocTransport(_Lockstep):
    """The controllers called directly in this process (for sweeps); they answer in ``send``."""

    def __init__(self, entries: list[HostEntry]) -> None:
        self._entries = list(entries)
        self._hosts: dict[str, VehicleHost] = {}
        self._last_step: int | None = None
        self._replies: list[Reply] | None = None
        self.wall_barrier_s: list[float] = []
        """Wall time of each step's controller calls (s)."""

    def launch(self) -> None:
        """Make the hosts."""
        self._hosts = {v: VehicleHost(v, i, cfg) for v, i, cfg in self._entries}

    def start(self) -> None:
        """Make the hosts unless ``launch`` did."""
        if not self._hosts:
            self.launch()

    def send(self, ticks: list[Tick]) -> None:
        """Call each vehicle's controller with its tick."""
        self._last_step = _check_ticks(ticks, self._hosts.keys(), self._last_step)
        t0 = time.perf_counter()
        self._replies = [self._hosts[t.vehicle].handle(t) for t in ticks]
        self.wall_barrier_s.append(time.perf_counter() - t0)

    def receive(self) -> list[Reply]:
        """The replies to the ticks of the last ``send``, in their order."""
        if self._replies is None:
            raise RuntimeError("receive() needs a send() first")
        replies, self._replies = self._replies, None
        return replies

    def stop(self) -> None:
        """Drop the hosts (nothing runs in the background: the same as ``close``)."""
        self.close()

    def close(self) -> None:
        self._hosts = {}

    def __enter__(self) -> InprocTransport:
        self.start()
        return self

    def __exit__(self, *_exc) -> None:
        self.close()


class ZenohTransport(_Lockstep):
    """One ``python -m cosim.agent`` process per group of vehicles, in lockstep over zenoh.

    Agents are named ``a0``, ``a1``, ... in the order of ``groups``; ``work_dir`` receives each
    one's hosts file (``<agent>.hosts``) and stderr (``<agent>.log``). Without ``endpoint`` this
    session listens on a free loopback port and the agents connect to it as peers; with
    ``endpoint`` (a zenoh router) everyone connects to the router as a client.
    """

    def __init__(self, run_id: str, groups: list[list[HostEntry]], work_dir: Path,
                 endpoint: str | None = None, reply_timeout_s: float = 5.0,
                 start_timeout_s: float = 60.0, aborted: Callable[[], bool] = lambda: False) -> None:
        self.run_id = run_id
        self._groups = {f"a{i}": list(g) for i, g in enumerate(groups)}
        self.agents: dict[str, list[str]] = {a: [v for v, _, _ in g] for a, g in self._groups.items()}
        """Agent name -> the vehicles it hosts."""
        self._vehicles = [v for vs in self.agents.values() for v in vs]
        self._owner = {v: a for a, vs in self.agents.items() for v in vs}
        self._work_dir = Path(work_dir)
        self._endpoint = endpoint
        self._reply_timeout_s = reply_timeout_s
        self._start_timeout_s = start_timeout_s
        self._aborted = aborted  # polled while waiting: True ends the wait with KeyboardInterrupt
        self.processes: dict[str, subprocess.Popen] = {}
        """Agent name -> its process (once started)."""
        self.wall_barrier_s: list[float] = []
        """Wall time of each step from publishing the ticks to having the last reply (s)."""
        self.dropped_replies = 0
        """Replies that were undecodable or not for the step awaited (ignored)."""
        self._events: queue.SimpleQueue[tuple[str, str]] = queue.SimpleQueue()
        self._replies_lock = threading.Lock()
        self._session: zenoh.Session | None = None
        self._token: zenoh.LivelinessToken | None = None
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._alive: set[str] = set()
        self._replies: dict[str, list[Reply]] = {}
        self._step: int | None = None
        self._sent: tuple[list[Tick], float] | None = None
        self._next_poll = 0.0
        self._stopped = self._closed = False

    def launch(self) -> None:
        """Open the session and spawn the agents; returns at once (they start meanwhile)."""
        if self._session is not None or self._closed:
            raise RuntimeError("a ZenohTransport starts once")
        if self._endpoint:
            listen, connect, mode = None, self._endpoint, "client"
        else:
            listen = connect = f"tcp/127.0.0.1:{bus.free_port()}"
            mode = "peer"
        self._session = s = zenoh.open(
            bus.zenoh_config(listen, [self._endpoint] if self._endpoint else [], mode=mode))
        run = self.run_id
        # callback subscribers live as long as the session; the token as long as its object
        s.liveliness().declare_subscriber(bus.alive_key(run, "*"), self._on_alive, history=True)
        s.declare_subscriber(bus.reply_key(run, "*"), bus.direct(self._on_reply))
        self._token = s.liveliness().declare_token(bus.alive_key(run, bus.ORCHESTRATOR))
        self._publishers = {a: s.declare_publisher(bus.tick_key(run, a), express=True,
                                                   congestion_control=zenoh.CongestionControl.BLOCK)
                            for a in self.agents}
        self._work_dir.mkdir(parents=True, exist_ok=True)
        env = {**bus.AGENT_ENV, **os.environ}
        for agent, group in self._groups.items():
            hosts = self._work_dir / f"{agent}.hosts"
            hosts.write_bytes(encode_hosts(group))
            with open(self._work_dir / f"{agent}.log", "wb") as log:
                self.processes[agent] = subprocess.Popen(
                    [sys.executable, "-m", "cosim.agent", "--run-id", run, "--agent", agent,
                     "--connect", connect, "--hosts", str(hosts), "--mode", mode],
                    stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=log, env=env,
                    start_new_session=True)  # Ctrl-C reaches the orchestrator only

    def start(self) -> None:
        """Launch (unless done) and wait up to start_timeout_s until each agent's liveliness
        token is there."""
        if self._session is None:
            self.launch()
        self._await(self._alive, self._start_timeout_s, "liveliness token")

    def send(self, ticks: list[Tick]) -> None:
        """Publish each agent its ticks (returns at once; the agents answer meanwhile)."""
        if self._session is None or self._closed:
            raise RuntimeError("send() needs a started, open transport")
        self._step = _check_ticks(ticks, self._vehicles, self._step)
        by_agent: dict[str, list[Tick]] = {a: [] for a in self.agents}
        for t in ticks:
            by_agent[self._owner[t.vehicle]].append(t)
        with self._replies_lock:
            self._replies = {}
        self._sent = (ticks, time.perf_counter())
        for agent, agent_ticks in by_agent.items():
            self._publishers[agent].put(encode(agent_ticks))

    def receive(self) -> list[Reply]:
        """Wait for every agent's reply to the last ``send``; the replies in the order of its ticks.

        Raises ``AgentLost`` if an agent dies (noticed within about POLL_S), loses its token or
        does not answer within reply_timeout_s.
        """
        if self._sent is None:
            raise RuntimeError("receive() needs a send() first")
        (ticks, t0), self._sent = self._sent, None
        self._await(self._replies, self._reply_timeout_s, f"reply to step {self._step}")
        self.wall_barrier_s.append(time.perf_counter() - t0)
        by_vehicle = {r.vehicle: r for rs in self._replies.values() for r in rs}
        return [by_vehicle[t.vehicle] for t in ticks]

    def stop(self) -> None:
        """Send the stop message (once) and return; the agents exit meanwhile."""
        if self._session is not None and not self._stopped:
            self._session.put(bus.stop_key(self.run_id), b"",
                              congestion_control=zenoh.CongestionControl.BLOCK)
        self._stopped = True

    def close(self) -> None:
        """Stop, wait up to STOP_WAIT_S for the agents, kill the rest, close."""
        if self._closed:
            return
        self.stop()
        self._closed = True
        deadline = time.monotonic() + STOP_WAIT_S
        for proc in self.processes.values():
            try:
                proc.wait(timeout=max(deadline - time.monotonic(), 0.0))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        if self._session is not None:
            self._session.close()

    def __enter__(self) -> ZenohTransport:
        try:
            self.start()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *_exc) -> None:
        self.close()

    # zenoh callbacks (zenoh's threads): hand over to the waiting thread
    def _on_alive(self, sample: zenoh.Sample) -> None:
        kind = "alive" if sample.kind == zenoh.SampleKind.PUT else "gone"
        self._events.put((kind, bus.key_leaf(sample.key_expr)))

    def _on_reply(self, sample: zenoh.Sample) -> None:
        """Keep a valid reply to the awaited step; wake the waiting thread once all are in."""
        agent = bus.key_leaf(sample.key_expr)
        payload = sample.payload.to_bytes()
        with self._replies_lock:  # the step cannot move on while this reply is checked
            replies = self._valid_replies(agent, payload) if agent in self.agents else None
            if replies is None:
                self.dropped_replies += 1
            elif agent not in self._replies:
                self._replies[agent] = replies
                if len(self._replies) == len(self.agents):
                    self._events.put(("replies", ""))

    def _await(self, have: Collection[str], timeout_s: float, what: str) -> None:
        """Handle events until ``have`` holds every agent; AgentLost on a loss or at the timeout."""
        deadline = time.monotonic() + timeout_s
        while len(have) < len(self.agents):
            if self._aborted():
                raise KeyboardInterrupt
            now = time.monotonic()
            if now >= self._next_poll:  # every POLL_S across steps, not at each step's start
                self._check_processes()
                self._next_poll = now + POLL_S
            if now >= deadline:
                missing = [a for a in self.agents if a not in have]
                raise AgentLost([v for a in missing for v in self.agents[a]],
                                f"no {what} from agent(s) {', '.join(missing)} within {timeout_s} s")
            try:
                kind, agent = self._events.get(timeout=min(POLL_S, deadline - now))
            except queue.Empty:
                continue
            if kind == "alive" and agent in self.agents:
                self._alive.add(agent)
            elif kind == "gone" and agent in self.agents:
                self._check_exit(agent, GONE_EXIT_WAIT_S)  # an exited process says why
                raise AgentLost(self.agents[agent], f"liveliness token of agent {agent} is gone")

    def _valid_replies(self, agent: str, payload: bytes) -> list[Reply] | None:
        try:
            replies = decode_replies(payload)
        except DecodeError:
            return None
        names = [r.vehicle for r in replies]
        ok = (len(names) == len(self.agents[agent]) and set(names) == set(self.agents[agent])
              and all(r.step == self._step for r in replies))
        return replies if ok else None

    def _check_processes(self) -> None:
        for agent in self.processes:
            self._check_exit(agent)

    def _check_exit(self, agent: str, wait_s: float = 0.0) -> None:
        """AgentLost with the exit status and last log line if ``agent``'s process has exited
        (or exits within ``wait_s``)."""
        proc = self.processes.get(agent)
        if proc is None:
            return
        try:
            status = proc.wait(timeout=wait_s) if wait_s > 0 else proc.poll()
        except subprocess.TimeoutExpired:
            return
        if status is not None:
            raise AgentLost(self.agents[agent], f"agent process {agent} (pid {proc.pid}) exited"
                            f" with status {status}{_last_line(self._work_dir / f'{agent}.log')}")


def _last_line(log: Path) -> str:
    """``': <last line of the log>'`` or ``''``."""
    try:
        lines = log.read_text(errors="replace").strip().splitlines()
    except OSError:
        return ""
    return f": {lines[-1]}" if lines else ""
