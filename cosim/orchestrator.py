"""The lockstep loop of one co-simulation run, in four phases: start, loop, stop, summarise.

Step k (t_k -> t_{k+1}): read ground truth and sensing from SUMO at t_k; hand every controller
its sensing and the V2X deliveries of the last step (a barrier: every reply or an error); give
their beacons to the network model and run it to t_{k+1}; apply the commands in SUMO and step it.
The results of step k are written while the controllers answer step k+1.

Every resource (agents, SUMO, the network's recorder, the garbage-collector freeze) belongs to one
``ExitStack``, closed in the reverse order of the start whatever ends the loop; the summary is
written after that, and written as ``failed`` with the error if the clean-up itself fails.
"""
from __future__ import annotations

import errno
import math
import time
import uuid
from contextlib import ExitStack
from pathlib import Path

import numpy as np

from cosim import results, summary
from cosim import messages as wire
from cosim.beacons import BeaconClock
from cosim.host import ControllerError
from cosim.progress import Progress
from cosim.replies import ReplyError
from cosim.provenance import provenance, toml_header
from cosim.recorder import Recorder, write_json
from cosim.scenario import Scenario, ScenarioError, to_toml
from cosim.signals import StopRequest
from cosim.sumo import SumoSim, VehicleStart, VehicleType
from cosim.transport import AgentLost, InprocTransport, ZenohTransport, group_vehicles
from cosim.v2x import Arrival, Send, V2xLink
from netmodel.longrun import setup_frozen
from vehicles import ActuatorLag, Vdt


TRACE_SCHEMA = 2
"""Version of the traces' layout and conventions (docs/traces.md; changes listed in CHANGELOG.md)."""


class Interrupted(Exception):
    """The run was asked to stop (a signal); it ends as ``interrupted``."""


def _transport(scenario: Scenario, out: Path, stop: StopRequest):
    configs = scenario.vehicle_configs()
    t = scenario.transport
    if t.kind == "inproc":
        external = [v.id for v in scenario.vehicles if v.agent == "external"]
        if external:
            raise ScenarioError(f"vehicles {', '.join(external)}: agent = 'external' needs transport.kind = 'zenoh'")
        return InprocTransport(configs, scenario.run.step_s)
    builtin = [c for c, v in zip(configs, scenario.vehicles) if v.agent == "builtin"]
    external = [c for c, v in zip(configs, scenario.vehicles) if v.agent == "external"]
    per = t.agents_per_process or (1 if len(builtin) <= 20 else -(-len(builtin) // 8))
    run_id = f"{scenario.name}-{uuid.uuid4().hex[:10]}"
    return ZenohTransport(run_id, group_vehicles(builtin, per), out / "agents", scenario.run.step_s,
                          external=external, endpoint=t.endpoint or None, reply_timeout_s=t.reply_timeout_s,
                          join_timeout_s=t.join_timeout_s, aborted=lambda: stop.abort)


class Oracle:
    """alpha_T of each automaton vehicle from the true speeds of the vehicles ahead (an instrument
    of the run, compared with the controller's alpha_T from V2X; never sent to a controller)."""

    def __init__(self, scenario: Scenario) -> None:
        self._vdt = [Vdt(scenario.vdt) for _ in scenario.vehicles]

    def update(self, truth) -> list[float]:
        """alpha_T of every vehicle at ``truth.t_s``."""
        x, v = truth.x_m, truth.v_mps
        return [vdt.update(truth.t_s, float(v[i]), v[x > x[i]].tolist()).alpha_t for i, vdt in enumerate(self._vdt)]


class Run:
    """One run of ``scenario`` into the folder ``out`` (which must not hold another run)."""

    def __init__(self, scenario: Scenario, out: Path, gui: bool = False, quiet: bool = False,
                 overwrite: bool = False) -> None:
        self.scenario, self.out, self.gui, self.quiet = scenario, Path(out), gui, quiet
        self.overwrite = overwrite
        self.provenance = provenance()
        self.ids = [v.id for v in scenario.vehicles]
        self.base = {"scenario": scenario.name, "transport": {"kind": scenario.transport.kind}, "seed": scenario.run.seed,
                     "step_s": scenario.run.step_s, "duration_s": scenario.run.duration_s,
                     "trace_schema": TRACE_SCHEMA}
        self.n_steps = int(round(scenario.run.duration_s / scenario.run.step_s))
        self.status, self.error, self.collisions, self.done = "ok", None, [], 0
        self.sim = self.transport = self.recorder = self.link = self._pending = None

    # -- phases ------------------------------------------------------------------------------
    def execute(self) -> dict:
        """Start, loop, stop and summarise; returns the summary (also in summary.json).

        Its ``status`` is ``ok``, ``failed`` (with ``error``) or ``interrupted``; an exception
        that is not the run's own failure is re-raised after the summary is written."""
        t_wall = time.perf_counter()
        self._prepare()
        stop = StopRequest()
        raised: BaseException | None = None
        with stop:
            try:
                with ExitStack() as stack:
                    self._start(stack, stop)
                    self._loop(stop)
            except (AgentLost, ReplyError, ControllerError) as err:  # an agent's or a controller's fault
                self.status, self.error = "failed", str(err)
            except (Interrupted, KeyboardInterrupt):
                self.status, self.error = "interrupted", "interrupted by the user"
            except OSError as err:  # the machine, not the model: a full disk, a folder gone, limits
                self.status, self.error = "failed", os_error(err)
            except ValueError as err:
                if self.done == 0:  # bad input found while starting: no folder that looks like a result
                    self._unprepare()
                    raise
                self.status, self.error, raised = "failed", f"{type(err).__name__}: {err}", err
            except Exception as err:  # noqa: BLE001 - a failed run says so in its summary, then re-raises
                self.status, self.error = "failed", f"{type(err).__name__}: {err}"
                raised = err
            if stop.requested and self.status == "ok":  # a signal during the stop phase
                self.status, self.error = "interrupted", "interrupted by the user"
            result = self._summarise(time.perf_counter() - t_wall)
        if raised is not None:
            raise raised
        return result

    def _prepare(self) -> None:
        """The folder, the resolved scenario (with the provenance as a comment header) and a
        ``running`` summary naming this process; ResultsError if ``out`` cannot take the run."""
        made = self.out.absolute()
        while not made.parent.exists():
            made = made.parent
        self._made_folder = None if self.out.exists() else made  # the top folder this run creates
        results.prepare_folder(self.out, self.overwrite)
        (self.out / "config.toml").write_text(toml_header(self.provenance) + to_toml(self.scenario.table))
        write_json(self.out / "summary.json", {**self.base, "status": "running", **results.owner(),
                                               "started_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                                               "provenance": self.provenance})

    def _unprepare(self) -> None:
        """Remove what this run wrote into its folder (and the folder if the run made it)."""
        import shutil

        if self._made_folder is not None:
            shutil.rmtree(self._made_folder, ignore_errors=True)
        else:
            for item in list(self.out.iterdir()):
                shutil.rmtree(item, ignore_errors=True) if item.is_dir() else item.unlink(missing_ok=True)

    def _start(self, stack: ExitStack, stop: StopRequest) -> None:
        """Agents (they start meanwhile), SUMO, the network and the recorder, each closed by ``stack``;
        unwinding stops the agents first, then closes the traces, SUMO and the agents' transport."""
        s, run_cfg, p = self.scenario, self.scenario.run, self.scenario.automaton
        self.transport = _transport(s, self.out, stop)
        stack.callback(self.transport.close)
        self.transport.launch()
        self.sim = SumoSim(self.out / "sumo", s.road.kind, s.road.length_m,
                           VehicleType(p.length, p.min_gap, p.a_max, p.v_max),
                           [VehicleStart(v.id, v.x_m, v.v_mps) for v in s.vehicles],
                           run_cfg.step_s, seed=run_cfg.seed, gui=self.gui)
        stack.callback(self.sim.close)
        self.link = V2xLink(s.network, self.ids, s.road.kind, s.road.length_m, run_cfg.seed)
        self.recorder = Recorder(self.out, self.ids, self.link.trace, run_cfg.step_s)
        stack.callback(self._close_traces)
        stack.callback(self.transport.stop)  # (first: the agents exit while the files are closed)
        self.transport.start()
        stack.enter_context(setup_frozen())  # (three full passes of 15 ms each in the paper run)

    def _loop(self, stop: StopRequest) -> None:
        """The steps, until the duration, a failure, a collision (if it stops the run) or a signal."""
        run_cfg, ids, scenario = self.scenario.run, self.ids, self.scenario
        progress = Progress(self.n_steps, not self.quiet)
        clocks = [BeaconClock(scenario.beacon, run_cfg.seed, i) for i in range(len(ids))]
        app_serials = [0] * len(ids)  # application messages sent per vehicle
        oracle = Oracle(scenario)
        lags = [ActuatorLag(scenario.vehicle.actuator_lag_s, run_cfg.step_s) for _ in ids]
        newest: list[dict[str, float]] = [{} for _ in ids]  # per vehicle: source -> newest generation time held
        controllers = [v.controller for v in scenario.vehicles]
        arrivals: list[list[Arrival]] = [[] for _ in ids]
        colliding = set()
        truth = self.sim.truth()
        for k in range(self.n_steps):
            if stop.requested:
                raise Interrupted
            t = k * run_cfg.step_s
            ticks = [wire.VehicleTick(i, self._sensing(truth, i), [_delivery(a) for a in arrivals[i]])
                     for i in range(len(ids))]
            self.transport.send(k, t, ticks)
            self._record()  # while the controllers answer
            alpha_oracle = oracle.update(truth)
            replies = self.transport.receive()
            sends = _sends(truth, replies, clocks, app_serials, ids, scenario, t, run_cfg.step_s)
            next_arrivals = self.link.advance(t, run_cfg.step_s, truth.x_m, truth.v_mps, sends)
            step_collisions = self.sim.step(np.array([lags[r.vehicle].apply(r.u_mps2) for r in replies]))
            after = self.sim.truth()
            self._pending = ({"vehicles": _rows(ids, controllers, truth, after, replies, ticks, alpha_oracle),
                              "aoi": _aoi(ids, truth.t_s, arrivals, newest)}, _handed(arrivals, t))
            pairs = {(c.collider, c.victim) for c in step_collisions}
            self.collisions += [c for c in step_collisions if (c.collider, c.victim) not in colliding]
            colliding = pairs  # SUMO repeats a collision every step while the vehicles overlap
            arrivals, truth = next_arrivals, after
            progress.update(k + 1)
            if self.collisions and run_cfg.stop_on_collision:
                self.status, self.error = "failed", f"collision at t = {self.collisions[0].t_s:g} s"
                break

    def _sensing(self, truth, i: int) -> wire.Sensing:
        """Vehicle i's on-board sensing: its state, and the vehicle ahead within sensing range."""
        x, v, a = float(truth.x_m[i]), float(truth.v_mps[i]), float(truth.a_mps2[i])
        gap = float(truth.gap_m[i])
        if not np.isfinite(gap) or gap > self.scenario.sensing.range_m:
            return wire.Sensing(truth.t_s, x, v, None, None, a, None)
        return wire.Sensing(truth.t_s, x, v, gap, float(truth.rel_speed_mps[i]), a, truth.ahead[i])

    def _record(self) -> None:
        """Write the rows of the last step (they wait for the next step's ``send``)."""
        if self._pending is not None:
            rows, self._pending = self._pending, None
            self.recorder.step(*rows)
            self.done += 1

    def _close_traces(self) -> None:
        """The stop phase of the traces: the last step's rows, then each trace merged into one file."""
        try:
            self._record()
        finally:
            self.recorder.close()

    def _summarise(self, wall_s: float) -> dict:
        """summary.json: the status and the metrics of what was written; if they cannot be
        computed (a full disk, unreadable traces), the status still says ``failed`` with why."""
        result = {**self.base, "status": self.status, "error": self.error, "steps": self.done,
                  "wall_time_s": wall_s}
        try:
            busy = self.link.busy_ratio() if self.link is not None else None
            result.update(summary.summarize(self.out, self.scenario, self.collisions, wall_s, busy))
            result["transport"] = {"kind": self.scenario.transport.kind,
                                   **(self.transport.counters if self.transport is not None else {})}
            result["warnings"] = summary.warnings(result, self.scenario)
            result["provenance"] = self.provenance
            write_json(self.out / "summary.json", result)
        except Exception as err:  # noqa: BLE001 - the summary must end saying what happened
            result = {**result, "status": "failed",
                      "error": f"{self.error + '; ' if self.error else ''}summary: {type(err).__name__}: {err}"}
            _write_last_words(self.out / "summary.json", result)
        return result


def os_error(err: OSError) -> str:
    """One line on an error of the machine: what failed, on which path, and a hint."""
    hints = {errno.ENOSPC: "the disk is full", errno.EMFILE: "too many open files: raise `ulimit -n`, or host "
             "several vehicles per agent process (transport.agents_per_process)",
             errno.EAGAIN: "the process limit is reached: host several vehicles per agent process "
             "(transport.agents_per_process)", errno.EACCES: "no permission", errno.ENOENT: "it was removed"}
    where = f" ({err.filename})" if err.filename else ""
    hint = hints.get(err.errno)
    return f"{type(err).__name__}: {err.strerror or err}{where}" + (f"; {hint}" if hint else "")


def _write_last_words(path: Path, result: dict) -> None:
    """The summary's status and error, even on a full disk: the old file is truncated in place
    (which frees its blocks) and the few bytes written into it."""
    import json

    text = json.dumps({k: result.get(k) for k in ("scenario", "status", "error", "steps")}) + "\n"
    try:
        with open(path, "r+b") as f:
            f.truncate(0)
            f.write(text.encode())
    except OSError:
        pass  # nothing can be written: readers see a dead "running" run, i.e. crashed


def run(scenario: Scenario, out: Path, gui: bool = False, quiet: bool = False, overwrite: bool = False) -> dict:
    """Run ``scenario`` into the folder ``out`` (new, empty, or with ``overwrite`` one that holds
    results); returns the summary (also in summary.json)."""
    return Run(scenario, out, gui, quiet, overwrite).execute()


def _delivery(a: Arrival) -> wire.Delivery:
    """An arrival as the wire's Delivery to a vehicle on the same road as its sender (the report's
    position is where it lies along the receiver's route too)."""
    if isinstance(a.content, wire.StateReport):
        return wire.Delivery(a.t_rx_s, a.hops, a.content.x_m, a.content, None)
    return wire.Delivery(a.t_rx_s, a.hops, None, None, a.content)


def _sends(truth, replies: list[wire.VehicleReply], clocks: list[BeaconClock], app_serials: list[int],
           ids: list[str], scenario: Scenario, t_s: float, step_s: float) -> list[Send]:
    """The state beacons of the step (positions extrapolated with the own speed, the command just
    given) and the vehicles' application messages, vehicle by vehicle."""
    out = []
    size = scenario.beacon.size_bytes
    for r in replies:
        i = r.vehicle
        x, v, a, t0 = float(truth.x_m[i]), float(truth.v_mps[i]), float(truth.a_mps2[i]), truth.t_s
        first = clocks[i].serial
        for j, off in enumerate(clocks[i].offsets(t_s, step_s)):
            report = wire.StateReport(ids[i], first + j, t0 + off, x + v * off, v, a, r.u_mps2, None, None, None)
            out.append(Send(i, off, t0 + off, size, report))
        for m in r.messages:
            app = wire.AppMessage(ids[i], app_serials[i], t0 + m.offset_s, m.psid, m.msg_class, m.payload)
            app_serials[i] += 1
            out.append(Send(i, m.offset_s, t0 + m.offset_s, len(m.payload), app, m.psid, m.msg_class,
                            m.access_category, m.relay))
    return out


def _rows(ids, controllers, before, after, replies: list[wire.VehicleReply], ticks, alpha_oracle) -> dict[str, list]:
    """Vehicle rows of one step: state at t_k, the command over [t_k, t_{k+1}) and a as applied."""
    index = [r.vehicle for r in replies]
    return {
        "t_s": [before.t_s] * len(replies), "vehicle": [ids[i] for i in index],
        "x_m": before.x_m[index].tolist(), "v_mps": before.v_mps[index].tolist(),
        "a_mps2": after.a_mps2[index].tolist(), "u_mps2": [r.u_mps2 for r in replies],
        "gap_m": before.gap_m[index].tolist(), "rel_speed_mps": before.rel_speed_mps[index].tolist(),
        "mode": [r.mode for r in replies], "alpha_t": [r.alpha_t for r in replies],
        "alpha_t_oracle": [alpha_oracle[i] if r.mode is not None else None for i, r in zip(index, replies)],
        "v_n": [r.v_n for r in replies], "n_ahead": [r.n_ahead for r in replies],
        "knowledge_age_s": [r.knowledge_age_s for r in replies], "guarded": [r.guarded for r in replies],
        "deliveries": [len(t.deliveries) for t in ticks], "accepted": [r.accepted for r in replies],
        "controller": [controllers[i] for i in index], "degraded": [r.degraded for r in replies],
    }


def _aoi(ids: list[str], t_s: float, arrivals: list[list[Arrival]], newest: list[dict[str, float]]) -> dict[str, list]:
    """Age of information at t_s of every source each vehicle has heard, after this step's
    hand-over (``newest`` is updated: per vehicle, source -> the newest generation time held)."""
    out = {"t_s": [], "vehicle": [], "source": [], "aoi_s": []}
    for i, items in enumerate(arrivals):
        held = newest[i]
        for a in items:
            if isinstance(a.content, wire.StateReport) and a.content.t_gen_s > held.get(a.content.source, -math.inf):
                held[a.content.source] = a.content.t_gen_s
        for source, t_gen in held.items():
            out["t_s"].append(t_s)
            out["vehicle"].append(ids[i])
            out["source"].append(source)
            out["aoi_s"].append(t_s - t_gen)
    return out


def _handed(arrivals: list[list[Arrival]], t_s: float) -> dict[str, list]:
    """The arrivals handed to the controllers at t_s, as messages.parquet rows."""
    out = {"time_s": [], "node": [], "source": [], "serial": [], "delay_s": []}
    for node, items in enumerate(arrivals):
        for a in items:
            out["time_s"].append(t_s)
            out["node"].append(node)
            out["source"].append(a.source)
            out["serial"].append(a.serial)
            out["delay_s"].append(t_s - a.content.t_gen_s)
    return out
