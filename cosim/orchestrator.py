"""The lockstep loop of one co-simulation run (DESIGN.md, "Data flow of one step").

Step k (t_k -> t_{k+1}): read ground truth and sensing from SUMO at t_k; hand every controller
its sensing and the V2X deliveries of the last step (a barrier: every reply or an error); give
their beacons to the network model and run it to t_{k+1}; apply the commands in SUMO and step it.
The results of step k are written while the controllers answer step k+1.
"""
from __future__ import annotations

import signal
import threading
import time
import uuid
from contextlib import ExitStack
from pathlib import Path

import numpy as np

from cosim import summary
from cosim.messages import Report, Sense, Tick
from cosim.progress import Progress
from cosim.recorder import Recorder, write_json
from cosim.scenario import Scenario, to_toml
from cosim.sumo import SumoSim, VehicleStart, VehicleType
from cosim.transport import AgentLost, InprocTransport, ZenohTransport, group_vehicles
from cosim.v2x import V2xLink
from netmodel.longrun import setup_frozen
from netmodel.wsmp import SERIAL_MODULUS


class StopRequest:
    """SIGINT/SIGTERM handler: the first asks the loop to stop after the current step (so every
    recorded step is whole), a second one interrupts at once."""

    def __init__(self) -> None:
        self.requested = False

    def __call__(self, signum, frame) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def install(self) -> dict:
        """Install for SIGINT and SIGTERM (main thread only); returns the previous handlers."""
        if threading.current_thread() is not threading.main_thread():
            return {}
        return {sig: signal.signal(sig, self) for sig in (signal.SIGINT, signal.SIGTERM)}


def _transport(scenario: Scenario, out: Path):
    entries = scenario.host_entries()
    t = scenario.transport
    if t.kind == "inproc":
        return InprocTransport(entries)
    per = t.agents_per_process or (1 if len(entries) <= 20 else -(-len(entries) // 8))
    run_id = f"{scenario.name}-{uuid.uuid4().hex[:10]}"
    return ZenohTransport(run_id, group_vehicles(entries, per), out / "agents",
                          endpoint=t.endpoint or None, reply_timeout_s=t.reply_timeout_s)


def _sense(scenario: Scenario, truth, i: int) -> Sense:
    gap = float(truth.gap_m[i])
    if not np.isfinite(gap) or gap > scenario.sensing.range_m:
        return Sense(truth.t_s, float(truth.x_m[i]), float(truth.v_mps[i]), None, None)
    return Sense(truth.t_s, float(truth.x_m[i]), float(truth.v_mps[i]), gap, float(truth.rel_speed_mps[i]))


def run(scenario: Scenario, out: Path, gui: bool = False, quiet: bool = False) -> dict:
    """Run ``scenario`` into the folder ``out``; returns the summary (also in summary.json).

    The summary's ``status`` is ``ok``, ``failed`` (with ``error``) or ``interrupted``.
    """
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.toml").write_text(to_toml(scenario.table))
    ids = [v.id for v in scenario.vehicles]
    base = {"scenario": scenario.name, "transport": scenario.transport.kind, "seed": scenario.run.seed,
            "step_s": scenario.run.step_s, "duration_s": scenario.run.duration_s}
    write_json(out / "summary.json", {**base, "status": "running"})
    p, run_cfg = scenario.automaton, scenario.run
    n_steps = int(round(run_cfg.duration_s / run_cfg.step_s))
    status, error, collisions, done = "ok", None, [], 0
    t_wall = time.perf_counter()
    sim = transport = recorder = link = pending = None
    frozen = ExitStack()  # the set-up kept out of the garbage collector's passes over the loop
    stop = StopRequest()

    def record() -> None:
        """Write the rows of the last step (they wait for the next step's ``send``)."""
        nonlocal pending, done
        if pending is not None:
            rows, pending = pending, None
            recorder.step(*rows)
            done += 1

    previous = stop.install()
    try:
        transport = _transport(scenario, out)
        transport.launch()  # agent processes start while SUMO and the network are set up
        sim = SumoSim(out / "sumo", scenario.road.kind, scenario.road.length_m,
                      VehicleType(p.length, p.min_gap, p.a_max, p.v_max),
                      [VehicleStart(v.id, v.x_m, v.v_mps) for v in scenario.vehicles],
                      run_cfg.step_s, seed=run_cfg.seed, gui=gui)
        link = V2xLink(scenario.network, ids, scenario.road.kind, scenario.road.length_m, run_cfg.seed)
        recorder = Recorder(out, ids, link.trace)
        transport.start()
        progress = Progress(n_steps, not quiet)
        frozen.enter_context(setup_frozen())  # (three full passes of 15 ms each in the paper run)
        deliveries, colliding = [[] for _ in ids], set()
        truth = sim.truth()
        for k in range(n_steps):
            if stop.requested:
                status, error = "interrupted", "interrupted by the user"
                break
            t = k * run_cfg.step_s
            reports = [Report(vid, k, t, float(truth.x_m[i]), float(truth.v_mps[i]))
                       for i, vid in enumerate(ids)]
            ticks = [Tick(k, vid, _sense(scenario, truth, i), deliveries[i], reports)
                     for i, vid in enumerate(ids)]
            transport.send(ticks)
            record()  # while the controllers answer
            replies = transport.receive()
            u = np.array([r.u_mps2 for r in replies])
            beacons = [(r.vehicle, b) for r in replies for b in r.beacons]
            next_deliveries = link.advance(t, run_cfg.step_s, truth.x_m, truth.v_mps, beacons)
            step_collisions = sim.step(u)
            after = sim.truth()
            pending = (_rows(truth, after, replies, ticks), _handed(link, deliveries, t))
            pairs = {(c.collider, c.victim) for c in step_collisions}
            collisions += [c for c in step_collisions if (c.collider, c.victim) not in colliding]
            colliding = pairs  # SUMO repeats a collision every step while the vehicles overlap
            deliveries, truth = next_deliveries, after
            progress.update(k + 1)
            if collisions and run_cfg.stop_on_collision:
                status, error = "failed", f"collision at t = {collisions[0].t_s:g} s"
                break
    except AgentLost as err:
        status, error = "failed", str(err)
    except KeyboardInterrupt:
        status, error = "interrupted", "interrupted by the user"
    except Exception as err:  # noqa: BLE001 - a failed run says so in its summary, then re-raises
        status, error = "failed", f"{type(err).__name__}: {err}"
        raise
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        frozen.close()
        if transport is not None:
            transport.stop()  # the agents exit while the files are closed and summarised
        try:
            if recorder is not None:
                record()
            for part in (sim, recorder):
                if part is not None:
                    part.close()
            wall = time.perf_counter() - t_wall
            result = {**base, "status": status, "error": error, "steps": done,
                      "wall_time_s": wall, **summary.summarize(out, scenario, collisions, wall,
                                                               link.busy_ratio() if link is not None else None)}
            write_json(out / "summary.json", result)
        finally:
            if transport is not None:
                transport.close()
    return result


def _rows(before, after, replies, ticks) -> dict[str, list]:
    """Vehicle rows of one step: state at t_k, the command over [t_k, t_{k+1}) and a as applied."""
    return {
        "t_s": [before.t_s] * len(replies), "vehicle": [r.vehicle for r in replies],
        "x_m": before.x_m.tolist(), "v_mps": before.v_mps.tolist(), "a_mps2": after.a_mps2.tolist(),
        "u_mps2": [r.u_mps2 for r in replies], "gap_m": before.gap_m.tolist(),
        "rel_speed_mps": before.rel_speed_mps.tolist(), "mode": [r.mode for r in replies],
        "alpha_t": [r.alpha_t for r in replies], "alpha_t_oracle": [r.alpha_t_oracle for r in replies],
        "v_n": [r.v_n for r in replies], "n_ahead": [r.n_ahead for r in replies],
        "knowledge_age_s": [r.knowledge_age_s for r in replies], "guarded": [r.guarded for r in replies],
        "deliveries": [len(t.deliveries) for t in ticks], "accepted": [r.accepted for r in replies],
    }


def _handed(link: V2xLink, deliveries, t_s: float) -> dict[str, list]:
    """The deliveries handed to the controllers at t_s, as messages.parquet rows."""
    out = {"time_s": [], "node": [], "source": [], "serial": [], "delay_s": []}
    for node, items in enumerate(deliveries):
        for d in items:
            out["time_s"].append(t_s)
            out["node"].append(node)
            out["source"].append(link.index[d.report.source])
            out["serial"].append(d.report.serial % SERIAL_MODULUS)  # the WSM's serial
            out["delay_s"].append(t_s - d.report.t_gen_s)
    return out
