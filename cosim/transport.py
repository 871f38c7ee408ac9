"""How the orchestrator reaches the vehicle controllers: in-process calls, or agents over zenoh
that speak the protocol of docs/protocol.md.

Both transports have one interface (``launch``, ``start``, ``send`` then ``receive``, ``stop``,
``close``, ``counters``) and give identical replies for identical ticks: the agents run the same
``VehicleHost`` and MessagePack carries floats as IEEE doubles. Every reply passes the same checks
(``cosim.replies``) in both.
"""
from __future__ import annotations

import os
import queue
import resource
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Collection, Iterable
from pathlib import Path

import zenoh

from cosim import bus, replies
from cosim import messages as wire
from cosim.host import VehicleHost

POLL_S = 0.1
"""How often a waiting barrier checks that the agent processes still run (s)."""
GONE_EXIT_WAIT_S = 0.5
"""When an agent's token goes, how long to wait for its process to exit and say why, s."""
STOP_WAIT_S = 2.0
"""How long ``close`` waits for the agents to exit before killing them (s)."""
START_BASE_S, START_PER_PROCESS_S = 30.0, 1.0
"""The start-up time-out of built-in agents: START_BASE_S + START_PER_PROCESS_S per process (s)."""
FDS_PER_PROCESS = 4
"""File descriptors the orchestrator holds per agent process (its socket, log, pipes), about."""


class AgentLost(RuntimeError):
    """An agent process died, lost its liveliness token, did not answer in time, or broke the
    protocol; the run fails naming its vehicles."""

    def __init__(self, vehicles: Iterable[str], reason: str) -> None:
        self.vehicles = list(vehicles)
        self.reason = reason
        super().__init__(f"lost the controller of vehicle(s) {', '.join(self.vehicles)}: {reason}")


def group_vehicles(configs: list[wire.VehicleConfig], agents_per_process: int) -> list[list[wire.VehicleConfig]]:
    """Contiguous chunks of ``agents_per_process`` vehicles (the last may be shorter), one per process."""
    if agents_per_process < 1:
        raise ValueError(f"agents_per_process must be >= 1, got {agents_per_process}")
    return [configs[i:i + agents_per_process] for i in range(0, len(configs), agents_per_process)]


def start_timeout_s(processes: int) -> float:
    """The start-up time-out of ``processes`` built-in agent processes (it grows with their number)."""
    return START_BASE_S + START_PER_PROCESS_S * processes


def check_limits(processes: int) -> None:
    """ValueError, with the hint, if this process may not open the descriptors or start the
    processes that ``processes`` agents need."""
    soft, _ = resource.getrlimit(resource.RLIMIT_NOFILE)
    need = 64 + FDS_PER_PROCESS * processes
    if soft != resource.RLIM_INFINITY and need > soft:
        raise ValueError(f"transport: {processes} agent processes need about {need} file descriptors, but "
                         f"`ulimit -n` is {soft}: raise it, or host several vehicles per process "
                         "(transport.agents_per_process)")
    nproc, _ = resource.getrlimit(resource.RLIMIT_NPROC)
    if nproc != resource.RLIM_INFINITY and processes > nproc // 2:
        raise ValueError(f"transport: {processes} agent processes come close to the process limit "
                         f"(`ulimit -u` = {nproc}): host several vehicles per process (transport.agents_per_process)")


class _Lockstep:
    """``send`` then ``receive``; between the two the caller may work while the controllers answer."""

    counters: dict[str, int]

    def send(self, step: int, t_s: float, ticks: list[wire.VehicleTick]) -> None:
        raise NotImplementedError

    def receive(self) -> list[wire.VehicleReply]:
        raise NotImplementedError

    def step(self, step: int, t_s: float, ticks: list[wire.VehicleTick]) -> list[wire.VehicleReply]:
        """Each vehicle's reply to its tick, in the order of ``ticks``."""
        self.send(step, t_s, ticks)
        return self.receive()


def _check_order(step: int, last: int | None) -> None:
    if last is not None and step <= last:
        raise ValueError(f"step {step} does not follow step {last}")


class InprocTransport(_Lockstep):
    """The controllers called directly in this process (for sweeps); they answer in ``send``."""

    def __init__(self, configs: list[wire.VehicleConfig], step_s: float) -> None:
        self._configs, self._step_s = list(configs), step_s
        self._ids = {c.index: c.id for c in configs}
        self._id_list = [self._ids.get(i, "") for i in range(max(self._ids, default=-1) + 1)]
        self._hosts: dict[int, VehicleHost] = {}
        self._last_step: int | None = None
        self._replies: list[wire.VehicleReply] | None = None
        self.counters = {"duplicate_replies": 0, "late_replies": 0, "rejected_replies": 0}
        self.wall_barrier_s: list[float] = []
        """Wall time of each step's controller calls (s)."""

    def launch(self) -> None:
        """Make the hosts."""
        self._hosts = {c.index: VehicleHost(c, self._step_s) for c in self._configs}

    def start(self) -> None:
        """Make the hosts unless ``launch`` did."""
        if not self._hosts:
            self.launch()

    def send(self, step: int, t_s: float, ticks: list[wire.VehicleTick]) -> None:
        """Call each vehicle's controller with its tick."""
        _check_order(step, self._last_step)
        self._last_step = step
        t0 = time.perf_counter()
        answer = wire.Reply(step, "inproc", [self._hosts[t.vehicle].handle(t) for t in ticks])
        self._replies = replies.check(answer, {t.vehicle: t for t in ticks}, self._id_list, self._step_s, "inproc")
        self.wall_barrier_s.append(time.perf_counter() - t0)

    def receive(self) -> list[wire.VehicleReply]:
        """The replies to the ticks of the last ``send``, in their order."""
        if self._replies is None:
            raise RuntimeError("receive() needs a send() first")
        out, self._replies = self._replies, None
        return out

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


class _Peer:
    """What the orchestrator knows of one agent."""

    def __init__(self, name: str, configs: list[wire.VehicleConfig], secret: bus.Secret, external: bool) -> None:
        self.name, self.configs, self.secret, self.external = name, configs, secret, external
        self.key = secret.key_bytes
        self.vehicles = [c.id for c in configs]
        self.session: str | None = None  # of the Hello that joined
        self.process: subprocess.Popen | None = None
        self.publisher: zenoh.Publisher | None = None
        self.tick_key = bus.tick_key(secret.run, name)
        self.reply_key = bus.reply_key(secret.run, name)


class ZenohTransport(_Lockstep):
    """Agents over zenoh: one ``python -m cosim.agent`` process per group of built-in vehicles
    (named ``a0``, ``a1``, ...), and one agent per external vehicle (``e<index>``) that someone
    else starts.

    ``work_dir`` receives each built-in agent's stderr (``<agent>.log``); the secrets (mode 0600)
    live in a private temporary folder removed on ``close``. Without ``endpoint`` this session
    listens on a loopback port that zenoh picks, with user/password authentication, and the agents
    connect to it as peers; with ``endpoint`` (a zenoh router) everyone is a client of the router.
    ``aborted`` is polled while waiting: True ends the wait with KeyboardInterrupt.
    """

    def __init__(self, run_id: str, groups: list[list[wire.VehicleConfig]], work_dir: Path, step_s: float,
                 external: list[wire.VehicleConfig] = (), endpoint: str | None = None,
                 reply_timeout_s: float = 5.0, join_timeout_s: float = 60.0,
                 aborted: Callable[[], bool] = lambda: False) -> None:
        self.run_id, self._step_s = run_id, step_s
        self._work_dir = Path(work_dir)
        self._endpoint = endpoint
        self._reply_timeout_s, self._join_timeout_s = reply_timeout_s, join_timeout_s
        self._start_timeout_s = start_timeout_s(len(groups))
        self._aborted = aborted
        self._groups, self._external = [list(g) for g in groups], list(external)
        all_configs = [c for g in self._groups for c in g] + self._external
        self._ids = [""] * (max((c.index for c in all_configs), default=-1) + 1)
        for c in all_configs:
            self._ids[c.index] = c.id
        self.peers: dict[str, _Peer] = {}
        self._owner: dict[int, str] = {}
        self.counters = {"duplicate_replies": 0, "late_replies": 0, "rejected_replies": 0}
        self.wall_barrier_s: list[float] = []
        """Wall time of each step from publishing the ticks to having the last reply (s)."""
        self._events: queue.SimpleQueue[tuple[str, str, str]] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._session: zenoh.Session | None = None
        self._token = None
        self._secrets_dir: Path | None = None
        self._alive: set[str] = set()
        self._joined: set[str] = set()
        self._expected: dict[str, dict[int, wire.VehicleTick]] = {}
        self._replies: dict[str, list[wire.VehicleReply]] = {}
        self._step: int | None = None
        self._t0 = 0.0
        self._next_poll = 0.0
        self._stopped = self._closed = False
        self.endpoint: str | None = None
        """Where agents connect (known after ``launch``)."""
        self.processes: dict[str, subprocess.Popen] = {}
        """Agent name -> its process (built-in agents, once started)."""

    @property
    def agents(self) -> dict[str, list[str]]:
        """Agent name -> the vehicle ids it hosts."""
        return {name: p.vehicles for name, p in self.peers.items()}

    # -- start ---------------------------------------------------------------------------------
    def launch(self) -> None:
        """Open the session, write the secrets and spawn the built-in agents; returns at once."""
        if self._session is not None or self._closed:
            raise RuntimeError("a ZenohTransport starts once")
        check_limits(len(self._groups))
        token, password = bus.new_run_secrets()
        self._secrets_dir = Path(tempfile.mkdtemp(prefix="cosim-secrets-"))  # (mode 0700)
        if self._endpoint:
            mode, password = "client", ""
            try:
                self._session = zenoh.open(bus.zenoh_config(None, [self._endpoint], mode=mode))
            except zenoh.ZError as err:
                raise ValueError(f"transport.endpoint = {self._endpoint!r}: no zenoh router answers there "
                                 f"({str(err).split(' at ')[0]})") from None
            self.endpoint = self._endpoint
        else:
            mode = "peer"
            dictionary = self._secrets_dir / "users"
            fd = os.open(dictionary, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            with os.fdopen(fd, "w") as f:
                f.write(f"{bus.USER}:{password}\n")
            self._session = zenoh.open(bus.zenoh_config("tcp/127.0.0.1:0", mode=mode, password=password,
                                                        dictionary=dictionary, adminspace=True))
            self.endpoint = bus.listening_endpoint(self._session)
        names = [(f"a{k}", g, False) for k, g in enumerate(self._groups)] + \
                [(f"e{c.index}", [c], True) for c in self._external]
        for name, configs, external in names:
            secret = bus.Secret(wire.PROTOCOL_VERSION, self.endpoint, mode, token, name, bus.new_key(), password)
            secret.write(self._secrets_dir / f"{name}.secret")
            self.peers[name] = _Peer(name, configs, secret, external)
            for c in configs:
                self._owner[c.index] = name
        s = self._session
        for peer in self.peers.values():
            s.declare_queryable(bus.join_key(token, peer.name), self._on_join)
            peer.publisher = s.declare_publisher(peer.tick_key, express=True,
                                                 congestion_control=zenoh.CongestionControl.BLOCK)
        # callback subscribers live as long as the session; the token as long as its object
        s.liveliness().declare_subscriber(bus.alive_key(token, "*"), self._on_alive, history=True)
        s.declare_subscriber(f"cosim/{token}/reply/*", bus.direct(self._on_reply))
        self._token = s.liveliness().declare_token(bus.alive_key(token, bus.ORCHESTRATOR))
        self._work_dir.mkdir(parents=True, exist_ok=True)
        env = {**bus.AGENT_ENV, **os.environ}
        for peer in self.peers.values():
            if peer.external:
                print(f"waiting for external agent: vehicle={peer.vehicles[0]} endpoint={self.endpoint} "
                      f"secret_file={self.secret_file(peer.name)}", file=sys.stderr, flush=True)
                continue
            with open(self._work_dir / f"{peer.name}.log", "wb") as log:
                peer.process = self.processes[peer.name] = subprocess.Popen(
                    [sys.executable, "-m", "cosim.agent", "--run-id", self.run_id, "--agent", peer.name,
                     "--secret-file", str(self.secret_file(peer.name)),
                     "--join-timeout", f"{self._start_timeout_s:g}"],
                    stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=log, env=env,
                    start_new_session=True)  # Ctrl-C reaches the orchestrator only

    def secret_file(self, agent: str) -> Path:
        """The secret file of an agent."""
        return self._secrets_dir / f"{agent}.secret"

    def start(self) -> None:
        """Launch (unless done) and wait until every agent has joined and is ready: built-in ones
        within their start-up time-out, external ones within ``join_timeout_s``."""
        if self._session is None:
            self.launch()
        builtin = [n for n, p in self.peers.items() if not p.external]
        external = [n for n, p in self.peers.items() if p.external]
        self._await(self._alive, builtin, self._start_timeout_s,
                    lambda missing: f"no liveliness token from agent(s) {', '.join(missing)} within "
                                    f"{self._start_timeout_s:g} s of starting {len(builtin)} agent processes "
                                    "(too many for this machine? host several vehicles per process: "
                                    "transport.agents_per_process)")
        self._await(self._alive, external, self._join_timeout_s,
                    lambda missing: f"no external agent joined for vehicle(s) "
                                    f"{', '.join(v for n in missing for v in self.peers[n].vehicles)} within "
                                    f"{self._join_timeout_s:g} s (transport.join_timeout_s)")

    # -- steps ---------------------------------------------------------------------------------
    def send(self, step: int, t_s: float, ticks: list[wire.VehicleTick]) -> None:
        """Publish each agent the ticks of its vehicles (returns at once; they answer meanwhile)."""
        if self._session is None or self._closed:
            raise RuntimeError("send() needs a started, open transport")
        _check_order(step, self._step)
        by_agent: dict[str, list[wire.VehicleTick]] = {}
        for t in ticks:
            by_agent.setdefault(self._owner[t.vehicle], []).append(t)
        with self._lock:
            self._step = step
            self._expected = {a: {t.vehicle: t for t in ts} for a, ts in by_agent.items()}
            self._replies = {}
        self._t0 = time.perf_counter()
        for agent, agent_ticks in by_agent.items():
            peer = self.peers[agent]
            peer.publisher.put(bus.seal(peer.key, peer.tick_key, wire.encode(wire.Tick(step, t_s, agent_ticks))))
        self._order = [t.vehicle for t in ticks]

    def receive(self) -> list[wire.VehicleReply]:
        """Wait for every agent's reply to the last ``send``; the replies in the order of its ticks.

        Raises ``AgentLost`` if an agent dies (noticed within about POLL_S), loses its token, does
        not answer within reply_timeout_s or breaks the protocol."""
        waiting = list(self._expected)
        self._await(self._replies, waiting, self._reply_timeout_s,
                    lambda missing: f"no reply to step {self._step} from agent(s) {', '.join(missing)} "
                                    f"within {self._reply_timeout_s:g} s")
        self.wall_barrier_s.append(time.perf_counter() - self._t0)
        by_vehicle = {r.vehicle: r for rs in self._replies.values() for r in rs}
        return [by_vehicle[v] for v in self._order]

    # -- end -----------------------------------------------------------------------------------
    def stop(self) -> None:
        """Send every agent the Stop (once) and return; the agents exit meanwhile."""
        if self._session is not None and not self._stopped:
            for peer in self.peers.values():
                key = bus.stop_key(peer.secret.run, peer.name)
                self._session.put(key, bus.seal(peer.key, key, wire.encode(wire.Stop("end of run"))),
                                  congestion_control=zenoh.CongestionControl.BLOCK)
        self._stopped = True

    def close(self) -> None:
        """Stop, wait up to STOP_WAIT_S for the agents, kill the rest, close, remove the secrets."""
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
        if self._secrets_dir is not None:
            shutil.rmtree(self._secrets_dir, ignore_errors=True)

    def __enter__(self) -> ZenohTransport:
        try:
            self.start()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *_exc) -> None:
        self.close()

    # -- zenoh callbacks (zenoh's threads): hand over to the waiting thread ---------------------
    def _on_join(self, query: zenoh.Query) -> None:
        name = bus.key_leaf(query.key_expr)
        peer = self.peers.get(name)
        body = bus.unseal(peer.key, str(query.key_expr), query.payload.to_bytes()) if (
            peer is not None and query.payload is not None) else None
        try:
            hello = wire.decode_hello(body) if body is not None else None
        except wire.DecodeError:
            hello = None
        if hello is None:
            with self._lock:
                self.counters["rejected_replies"] += 1
            return  # (not from an invited agent: no answer at all)
        reason = None
        if hello.protocol != wire.PROTOCOL_VERSION:
            reason = f"agent {name} speaks protocol {hello.protocol}; this run speaks {wire.PROTOCOL_VERSION}"
        elif peer.external and hello.vehicles and hello.vehicles != peer.vehicles:
            reason = f"this secret is for vehicle {peer.vehicles[0]}, not {', '.join(hello.vehicles)}"
        with self._lock:
            if reason is None and peer.session is not None and peer.session != hello.session:
                reason = f"vehicle(s) {', '.join(peer.vehicles)} announced a second time (another agent session)"
            elif reason is None:
                peer.session = hello.session
        config = wire.Config(wire.PROTOCOL_VERSION, self.run_id, self._step_s, peer.configs) if reason is None else None
        answer = wire.JoinReply(wire.PROTOCOL_VERSION, reason is None, reason, config)
        reply_key = f"{query.key_expr}/config"
        query.reply(str(query.key_expr), bus.seal(peer.key, reply_key, wire.encode(answer)))
        if reason is not None:
            self._events.put(("fatal", name, reason))

    def _on_alive(self, sample: zenoh.Sample) -> None:
        kind = "alive" if sample.kind == zenoh.SampleKind.PUT else "gone"
        self._events.put((kind, bus.key_leaf(sample.key_expr), ""))

    def _on_reply(self, sample: zenoh.Sample) -> None:
        """Keep a valid reply to the awaited step; wake the waiting thread once all are in."""
        name = bus.key_leaf(sample.key_expr)
        peer = self.peers.get(name)
        payload = sample.payload.to_bytes()
        body = bus.unseal(peer.key, peer.reply_key, payload) if (
            peer is not None and len(payload) <= replies.MAX_REPLY_BYTES) else None
        try:
            reply = wire.decode_reply(body) if body is not None else None
        except wire.DecodeError:
            reply = None
        with self._lock:  # the step cannot move on while this reply is checked
            if reply is None:
                self.counters["rejected_replies"] += 1
                return
            if reply.session != peer.session:
                self._events.put(("fatal", name, f"a reply for vehicle(s) {', '.join(peer.vehicles)} came from "
                                                 "another agent session than the one that joined"))
                return
            if self._step is None or reply.step < self._step:
                self.counters["late_replies"] += 1
                return
            if reply.step > self._step or name not in self._expected:
                self.counters["rejected_replies"] += 1
                return
            if name in self._replies:
                self.counters["duplicate_replies"] += 1
                return
            try:
                self._replies[name] = replies.check(reply, self._expected[name], self._ids, self._step_s, name)
            except replies.ReplyError as err:
                self._events.put(("fatal", name, str(err)))
                return
            if len(self._replies) == len(self._expected):
                self._events.put(("replies", "", ""))

    # -- waiting -------------------------------------------------------------------------------
    def _await(self, have: Collection[str], wanted: list[str], timeout_s: float, what: Callable[[list[str]], str]) -> None:
        """Handle events until ``have`` holds every agent of ``wanted``; AgentLost on a loss, a
        protocol fault or at the time-out."""
        deadline = time.monotonic() + timeout_s
        while any(a not in have for a in wanted):
            if self._aborted():
                raise KeyboardInterrupt
            now = time.monotonic()
            if now >= self._next_poll:  # every POLL_S across steps, not at each step's start
                self._check_processes()
                self._next_poll = now + POLL_S
            if now >= deadline:
                missing = [a for a in wanted if a not in have]
                raise AgentLost([v for a in missing for v in self.peers[a].vehicles], what(missing))
            try:
                kind, agent, reason = self._events.get(timeout=min(POLL_S, deadline - now))
            except queue.Empty:
                continue
            if kind == "alive" and agent in self.peers:
                self._alive.add(agent)
            elif kind == "gone" and agent in self.peers and self._gone(agent):
                self._check_exit(agent, GONE_EXIT_WAIT_S)  # an exited process says why
                raise AgentLost(self.peers[agent].vehicles, f"liveliness token of agent {agent} is gone")
            elif kind == "fatal":
                raise AgentLost(self.peers[agent].vehicles, reason)

    def _gone(self, agent: str) -> bool:
        """Whether an agent's token is really gone (a DELETE can come from another session that
        declared the same key: the token of the agent itself is still there then)."""
        key = bus.alive_key(self.peers[agent].secret.run, agent)
        return not list(self._session.liveliness().get(key, timeout=2.0))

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
            raise AgentLost(self.peers[agent].vehicles, f"agent process {agent} (pid {proc.pid}) exited"
                            f" with status {status}{_last_line(self._work_dir / f'{agent}.log')}")


def _last_line(log: Path) -> str:
    """``': <last line of the log>'`` or ``''``."""
    try:
        lines = log.read_text(errors="replace").strip().splitlines()
    except OSError:
        return ""
    return f": {lines[-1]}" if lines else ""
