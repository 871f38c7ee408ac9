"""The zenoh bus between the orchestrator and the agents: session configuration and key names.

Topology: on loopback (the default) the orchestrator is a peer listening on a free port and every
agent a peer connecting to it; with a zenoh router everyone is a client of the router (a 1.x router
does not forward between peers). Every key lives under ``cosim/<run_id>/`` so that two runs on one
machine or one router never see each other.

Threads: an agent runs zenoh on one worker thread (``AGENT_RUNTIME``) and answers a tick in its
callback on that thread (``direct``); with zenoh's defaults a tick woke three threads in an agent
(network, callback, transmit): 40 context switches per step in 5 agents against 6, and the
barrier about 20 % shorter (8 paired runs of ``bench/barrier.py``). The orchestrator keeps zenoh's
threads (one worker thread did not make its barrier shorter) but takes the replies on them too:
once those threads keep their Python thread state (``direct``), that is about 7 % off the
barrier and less CPU than handing each reply to a Python thread (4 paired runs of 2000 steps).
"""
from __future__ import annotations

import ctypes
import json
import socket
import threading
from collections.abc import Callable, Sequence

import zenoh

AGENT_RUNTIME = ("(app: (worker_threads: 1), rx: (handover: app), tx: (handover: app), "
                 "acc: (handover: app), net: (handover: app))")
"""zenoh's runtimes in an agent process (environment variable ZENOH_RUNTIME, read when zenoh
first starts in a process; a value already set wins): all handed over to one worker thread."""
AGENT_ENV = {"OPENBLAS_NUM_THREADS": "1"}
"""Environment of the agent processes unless already set: numpy's OpenBLAS without its thread pool
(the controllers do scalar work; starting and spinning its threads took 60 ms of CPU per agent)."""
CONNECT_TIMEOUT_MS = 10_000
"""How long opening a session waits for its connect endpoints before failing (ms)."""


def free_port() -> int:
    """A TCP port on 127.0.0.1 that is free now (zenoh cannot report the port of a port-0 listener)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def zenoh_config(listen: str | None = None, connect: Sequence[str] = (), *,
                 mode: str = "peer") -> zenoh.Config:
    """A session listening on ``listen`` only (None: no listener) and connecting to ``connect``.

    No multicast or gossip scouting, so nothing is discovered beyond the given endpoints; opening
    fails after ``CONNECT_TIMEOUT_MS`` if no connect endpoint answers.
    """
    cfg = zenoh.Config()
    for key, value in (("mode", mode),
                       ("scouting/multicast/enabled", False),
                       ("scouting/gossip/enabled", False),
                       ("listen/endpoints", [listen] if listen else []),
                       ("connect/endpoints", list(connect)),
                       ("connect/timeout_ms", CONNECT_TIMEOUT_MS),
                       ("connect/exit_on_failure", True)):
        cfg.insert_json5(key, json.dumps(value))
    return cfg


def direct(callback: Callable[[zenoh.Sample], None]) -> zenoh.handlers.Callback:
    """``callback`` as a subscriber's handler run on zenoh's network thread, not handed over to a
    Python thread: it must be quick and must not wait for another message.

    The thread keeps its Python thread state from the first call on: otherwise every call makes
    and deletes one, with a fresh 16 KiB frame stack (an mmap and an munmap per message; 34 µs
    of CPU per tick in an agent, 5 agents on 2 cores).
    """
    kept = threading.local()  # per-thread attributes live in the thread state, so persist with it

    def run(sample: zenoh.Sample) -> None:
        if not hasattr(kept, "state"):
            kept.state = ctypes.pythonapi.PyGILState_Ensure()  # never released
        callback(sample)

    return zenoh.handlers.Callback(run, indirect=False)


ORCHESTRATOR = "orchestrator"
"""The name under which the orchestrator announces itself (``alive_key(run_id, ORCHESTRATOR)``)."""


def tick_key(run_id: str, agent: str) -> str:
    """Ticks to one agent: ``encode(list[Tick])``, one Tick per hosted vehicle."""
    return f"cosim/{run_id}/tick/{agent}"


def reply_key(run_id: str, agent: str) -> str:
    """An agent's replies: ``encode(list[Reply])``."""
    return f"cosim/{run_id}/reply/{agent}"


def alive_key(run_id: str, agent: str) -> str:
    """Liveliness token of an agent, or of the orchestrator (``agent=ORCHESTRATOR``)."""
    return f"cosim/{run_id}/alive/{agent}"


def stop_key(run_id: str) -> str:
    """Any message here ends every agent of the run."""
    return f"cosim/{run_id}/stop"


def key_leaf(key: zenoh.KeyExpr | str) -> str:
    """The last chunk of a key: the agent name of a reply or liveliness key."""
    return str(key).rsplit("/", 1)[-1]
