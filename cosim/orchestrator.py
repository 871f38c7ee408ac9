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
from cosim.host import ControllerError
from cosim.progress import Progress
from cosim.replies import ReplyError
from cosim.provenance import provenance, toml_header
from cosim.recorder import HANDED_COLUMNS, Recorder, write_json
from cosim.scenario import Scenario, ScenarioError, to_toml
from cosim.signals import StopRequest
from cosim.transport import AgentLost, InprocTransport, ZenohTransport, group_vehicles
from cosim.v2x import Arrival
from cosim.world import World
from netmodel.longrun import setup_frozen
from netmodel.wsmp import MESSAGE_CLASSES, PSID_BSM
from vehicles import ActuatorLag, Vdt


CLASS_CODE = {name: i for i, name in enumerate(MESSAGE_CLASSES)}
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
    """alpha_T of each automaton vehicle from the true speeds of the equipped vehicles ahead on its
    route (an instrument of the run, compared with the controller's alpha_T from V2X; never sent
    to a controller)."""

    def __init__(self, scenario: Scenario) -> None:
        self._vdt = {i: Vdt(scenario.vdt) for i, v in enumerate(scenario.vehicles) if v.controller == "automaton"}

    def update(self, world: World, truth) -> dict[int, float]:
        """alpha_T of every automaton vehicle on the road at ``truth.t_s``."""
        return {i: vdt.update(truth.t_s, float(truth.v_mps[i]), world.ahead_speeds(truth, i)).alpha_t
                for i, vdt in self._vdt.items() if truth.present[i]}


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
        self.world = self.transport = self.recorder = self._pending = None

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
        s, run_cfg = self.scenario, self.scenario.run
        self.transport = _transport(s, self.out, stop)
        stack.callback(self.transport.close)
        self.transport.launch()
        self.world = World(s, self.out, gui=self.gui)
        stack.callback(self.world.close)
        self.recorder = Recorder(self.out, self.world.nodes.names, self.world.link.trace, run_cfg.step_s,
                                 self.world.link.report_fields)
        stack.callback(self._close_traces)
        stack.callback(self.transport.stop)  # (first: the agents exit while the files are closed)
        self.transport.start()
        stack.enter_context(setup_frozen())  # (three full passes of 15 ms each in the paper run)

    def _loop(self, stop: StopRequest) -> None:
        """The steps, until the duration, a failure, a collision (if it stops the run) or a signal."""
        run_cfg, ids, scenario, world = self.scenario.run, self.ids, self.scenario, self.world
        progress = Progress(self.n_steps, not self.quiet)
        oracle = Oracle(scenario)
        lags = [ActuatorLag(scenario.vehicle.actuator_lag_s, run_cfg.step_s) for _ in ids]
        newest: list[dict[str, float]] = [{} for _ in ids]  # per vehicle: source -> newest generation time held
        controllers = [v.controller for v in scenario.vehicles]
        per_second = max(1, int(1.0 / run_cfg.step_s + 1e-9))
        traffic_every = max(1, int(scenario.traffic.record_every_s / run_cfg.step_s + 1e-9))
        record_traffic = scenario.traffic.active or scenario.road.kind == "sumo"
        net = scenario.network
        keep_reports_s = 2.0 + net.relay.dedup_window_s + max(net.budget.budgets_s.values()) + net.impairment.delay_s * (
            1 if net.impairment.delay_model in ("none", "constant") else 20)
        truth = world.sim.truth()
        for k in range(self.n_steps):
            if stop.requested:
                raise Interrupted
            t = k * run_cfg.step_s
            ticks = world.ticks(truth)
            self.transport.send(k, t, ticks)
            self._record()  # while the controllers answer
            alpha_oracle = oracle.update(world, truth)
            extra = {}
            if record_traffic and k % traffic_every == 0:
                extra["traffic"] = _traffic(world.sim.snapshot(), world.nodes.of_background)
            if k and k % per_second == 0:
                extra["channel"] = _channel(world, t - 1.0, t)
            replies = self.transport.receive()
            accel = np.zeros(len(ids))
            for r in replies:
                accel[r.vehicle] = lags[r.vehicle].apply(r.u_mps2)
            handed = world.handed(truth)
            if self.gui:
                world.sim.show(_modes(replies, len(ids)), [ids[i] for i, a in zip(*handed) if a])
            events = world.advance(truth, t, world.sends(truth, replies, t), accel)
            after = world.sim.truth()
            self._pending = ({"vehicles": _rows(ids, controllers, truth, after, replies, ticks, alpha_oracle),
                              "aoi": _aoi(ids, truth.t_s, handed, newest), **extra},
                             _handed(world, handed, t) if scenario.trace.level != "summary" else {})
            self.collisions += events.collisions
            truth = after
            if k % per_second == 0:  # (a report's rows all come within its budget or the dedup window)
                world.link.forget_reports(t - keep_reports_s)
            progress.update(k + 1)
            if self.collisions and run_cfg.stop_on_collision:
                self.status, self.error = "failed", f"collision at t = {self.collisions[0].t_s:g} s"
                break
            if not truth.present.any() and world.arrived_s and len(world.arrived_s) == len(ids):
                break  # every controlled vehicle has arrived: nothing more to control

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

    def _network_facts(self) -> summary.NetworkFacts | None:
        w = self.world
        if w is None:
            return None
        nodes = w.nodes.node_of
        return summary.NetworkFacts(w.link.trace, len(w.nodes.names), nodes.get(0), nodes.get(len(self.ids) - 1),
                                    w.link.busy_ratio())

    def _summarise(self, wall_s: float) -> dict:
        """summary.json: the status and the metrics of what was written; if they cannot be
        computed (a full disk, unreadable traces), the status still says ``failed`` with why."""
        result = {**self.base, "status": self.status, "error": self.error, "steps": self.done,
                  "wall_time_s": wall_s}
        try:
            result.update(summary.summarize(self.out, self.scenario, self.collisions, wall_s, self._network_facts()))
            for i, vid in enumerate(self.ids):
                if vid in result["vehicles"]:
                    result["vehicles"][vid]["arrived_s"] = self.world.arrived_s.get(i) if self.world else None
                    result["vehicles"][vid]["teleported"] = self.world.teleported.get(i, 0) if self.world else 0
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


def _modes(replies: list[wire.VehicleReply], n: int) -> list[int | None]:
    out: list[int | None] = [None] * n
    for r in replies:
        out[r.vehicle] = r.mode
    return out


def _rows(ids, controllers, before, after, replies: list[wire.VehicleReply], ticks, alpha_oracle) -> dict[str, list]:
    """Vehicle rows of one step (the vehicles on the road): state at t_k, the command over
    [t_k, t_{k+1}) and a as applied."""
    index = [r.vehicle for r in replies]
    return {
        "t_s": [before.t_s] * len(replies), "vehicle": [ids[i] for i in index],
        "x_m": before.x_m[index].tolist(), "v_mps": before.v_mps[index].tolist(),
        "a_mps2": after.a_mps2[index].tolist(), "u_mps2": [r.u_mps2 for r in replies],
        "gap_m": before.gap_m[index].tolist(), "rel_speed_mps": before.rel_speed_mps[index].tolist(),
        "mode": [r.mode for r in replies], "alpha_t": [r.alpha_t for r in replies],
        "alpha_t_oracle": [alpha_oracle.get(i) for i in index],
        "v_n": [r.v_n for r in replies], "n_ahead": [r.n_ahead for r in replies],
        "knowledge_age_s": [r.knowledge_age_s for r in replies], "guarded": [r.guarded for r in replies],
        "deliveries": [len(t.deliveries) for t in ticks], "accepted": [r.accepted for r in replies],
        "controller": [controllers[i] for i in index], "degraded": [r.degraded for r in replies],
        "lane": before.lane[index].tolist(), "edge": [before.edge[i] for i in index],
        "pos_x_m": before.pos_x_m[index].tolist(), "pos_y_m": before.pos_y_m[index].tolist(),
        "heading_deg": before.heading_deg[index].tolist(), "leader": [before.leader[i] for i in index],
    }


def _report(content):
    """The StateReport a network message carries, None for an application message."""
    return getattr(content, "report", None)


def _aoi(ids: list[str], t_s: float, handed, newest: list[dict[str, float]]) -> dict[str, list]:
    """Age of information at t_s of every source each vehicle has heard, after this step's
    hand-over (``newest`` is updated: per vehicle, source -> the newest generation time held)."""
    out = {"t_s": [], "vehicle": [], "source": [], "aoi_s": []}
    for i, items in zip(*handed):
        held = newest[i]
        for a in items:
            r = _report(a.content)
            if r is not None and r.t_gen_s > held.get(r.source, -math.inf):
                held[r.source] = r.t_gen_s
        for source, t_gen in held.items():
            out["t_s"].append(t_s)
            out["vehicle"].append(ids[i])
            out["source"].append(source)
            out["aoi_s"].append(t_s - t_gen)
    return out


def _handed(world: World, handed, t_s: float) -> dict[str, list]:
    """The arrivals handed to the controllers at t_s, as messages.parquet rows."""
    out = {c: [] for c in HANDED_COLUMNS}
    for i, items in zip(*handed):
        node = world.nodes.of_vehicle[i] if i in world.nodes.of_vehicle else -1
        for a in items:
            r = _report(a.content)
            out["time_s"].append(t_s)
            out["node"].append(node)
            out["source"].append(a.source)
            out["serial"].append(a.serial)
            out["delay_s"].append(t_s - (r.t_gen_s if r is not None else a.content.t_gen_s))
            out["psid"].append(PSID_BSM if r is not None else a.content.psid)
            out["msg_class"].append(CLASS_CODE["road_safety" if r is not None else a.content.msg_class])
    return out


def _traffic(snap, equipped: dict[str, int]) -> dict[str, list]:
    """The background vehicles' rows of traffic.parquet at one instant."""
    n = len(snap.vehicle)
    return {"t_s": [snap.t_s] * n, "vehicle": snap.vehicle, "vtype": snap.vtype, "edge": snap.edge,
            "lane": snap.lane.tolist(), "x_m": snap.x_m.tolist(), "pos_x_m": snap.pos_x_m.tolist(),
            "pos_y_m": snap.pos_y_m.tolist(), "v_mps": snap.v_mps.tolist(), "a_mps2": snap.a_mps2.tolist(),
            "equipped": [v in equipped for v in snap.vehicle]}


def _channel(world: World, t0_s: float, t1_s: float) -> dict[str, list]:
    """Each present node's channel busy ratio over [t0_s, t1_s) (channel.parquet rows)."""
    busy = world.link.busy_between(t0_s, t1_s)
    nodes = np.flatnonzero(np.isfinite(busy))
    return {"t_s": [t0_s] * nodes.size, "node": nodes.tolist(), "vehicle": [world.nodes.names[j] for j in nodes.tolist()],
            "busy_ratio": busy[nodes].tolist()}
