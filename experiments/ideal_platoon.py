"""The paper's five-vehicle scenario (Section 5) under ideal information, without SUMO or a network.

Scenario (``docs/calibration.md``):

* one straight lane, five identical vehicles, positions of the front bumpers along the road;
* vehicles 1..4 form a platoon at 33 m/s; each follower starts in the middle of its equilibrium
  band X_e at alpha_T = 1: x2 = 0 and x1 = (Delta R + Delta S) / 2 with x3 = 33 m/s (x1 is
  front-to-front, so the bumper-to-bumper gap is x1 - L);
* vehicle 1, the leader, follows the schedule 33 m/s, 18 m/s from t = 30 s, 33 m/s from t = 90 s,
  driven as the automaton with v_des = the schedule (``Controller(target_speed=...)``);
* vehicle 5 starts 500 m (front to front, x1 = Delta_max) behind vehicle 4 at v_max;
* ideal V2X: at every sample each controller is handed the true state of every vehicle
  (``know_truth``); on-board sensing is exact;
* plant: exact kinematics (``vehicles.advance``, speed in [0, v_max]) with the command held over
  the sample step.

``python -m experiments.ideal_platoon [--start-values] [--gamma G] [--c-s C] ...`` prints VDT on
against VDT off (package defaults, which are the calibrated set, or PARAMETERS.md's start values
with ``--start-values``).
"""
from __future__ import annotations

import argparse
import math
from dataclasses import fields, replace

import numpy as np

from cosim.summary import reacceleration_s
from vehicles import (DELTA_MAX_M, AutomatonParams, Controller, Sensing, StateReport, VdtParams,
                      advance, thresholds)

N_VEHICLES = 5
PLATOON_SPEED = 33.0
SLOW_SPEED = 18.0
T_SLOW = 30.0
T_FAST = 90.0
BRAKE_THRESHOLD = 0.01  # m/s^2: |u| above this counts as braking / accelerating
OSC_DV = 0.1  # m/s: hysteresis of the speed-reversal count (smaller swings are ignored)
OSC_SMOOTH_S = 1.0  # s: speeds are averaged over this window first, so that command chatter
# (a sliding motion along a threshold, reported apart as ``chatter``) does not count as swings
BRAKE_EARLIER_S = 2.0  # s: claim (b) needs VDT to brake at least this much earlier

START_AUTOMATON = dict(c_s=0.1, c_r=0.1, t_d=4.0)
"""The start values of PARAMETERS.md where the calibrated package defaults differ from them."""
START_VDT = dict(gamma=2.0, alpha_t_max=2.0, alpha_t_0=0.2)
"""Likewise for VdtParams (docs/calibration.md)."""


def leader_schedule(t_s: float) -> float:
    """Target speed of vehicle 1, m/s."""
    if t_s < T_SLOW:
        return PLATOON_SPEED
    if t_s < T_FAST:
        return SLOW_SPEED
    return PLATOON_SPEED


def initial_state(params: AutomatonParams) -> tuple[np.ndarray, np.ndarray]:
    """Front-bumper positions (m, vehicle 5 at 0) and speeds (m/s) of vehicles 1..5."""
    th = thresholds(0.0, 0.0, PLATOON_SPEED, params, 1.0)
    x1_band = 0.5 * (th.R + th.S)  # middle of the equilibrium band at alpha_T = 1
    x = np.zeros(N_VEHICLES)
    x[3] = DELTA_MAX_M  # vehicle 4 is Delta_max ahead of vehicle 5
    for i in (2, 1, 0):
        x[i] = x[i + 1] + x1_band
    v = np.array([PLATOON_SPEED] * 4 + [params.v_max])
    return x, v


def simulate_paper(params: AutomatonParams, vdt: VdtParams, step_s: float = 0.1,
                   duration_s: float = 150.0, guard: bool = True) -> dict[str, np.ndarray]:
    """Run the scenario; arrays indexed [sample] or [sample, vehicle] (vehicle 0 = vehicle 1).

    Returns ``t`` (s), ``x`` (front bumper, m), ``v`` (m/s), ``u`` (command held over
    [t, t + step), m/s^2), ``mode`` (1..6), ``alpha_t``, ``guarded``; the last sample of ``u``,
    ``mode``, ``alpha_t`` is the command at the final time (not applied). Also ``s_n`` and
    ``step_s`` as 0-d arrays.
    """
    n_steps = int(round(duration_s / step_s))
    ids = [f"veh{i + 1}" for i in range(N_VEHICLES)]
    ctrls = [Controller(ids[0], params, vdt, step_s, target_speed=leader_schedule, guard=guard)]
    ctrls += [Controller(ids[i], params, vdt, step_s, guard=guard) for i in range(1, N_VEHICLES)]
    x, v = initial_state(params)
    shape = (n_steps + 1, N_VEHICLES)
    xs, vs, us = np.empty(shape), np.empty(shape), np.empty(shape)
    modes, alphas = np.empty(shape, dtype=np.int8), np.empty(shape)
    guarded = np.zeros(shape, dtype=bool)
    u = np.zeros(N_VEHICLES)
    for k in range(n_steps + 1):
        t = k * step_s
        reports = [StateReport(ids[i], k, t, float(x[i]), float(v[i])) for i in range(N_VEHICLES)]
        for i, ctrl in enumerate(ctrls):
            ctrl.know_truth(reports)
            if i == 0:
                sensing = Sensing(t, float(x[i]), float(v[i]))
            else:
                sensing = Sensing(t, float(x[i]), float(v[i]),
                                  gap_m=float(x[i - 1] - x[i] - params.length),
                                  rel_speed_mps=float(v[i - 1] - v[i]))
            cmd = ctrl.step(sensing)
            u[i] = cmd.u_mps2
            modes[k, i] = int(cmd.mode)
            alphas[k, i] = cmd.alpha_t
            guarded[k, i] = cmd.guarded
        xs[k], vs[k], us[k] = x, v, u
        if k < n_steps:
            dx, v = advance(v, u, step_s, params.v_max)
            x = x + dx
    return {"t": np.arange(n_steps + 1) * step_s, "x": xs, "v": vs, "u": us, "mode": modes,
            "alpha_t": alphas, "guarded": guarded, "s_n": np.asarray(params.s_n),
            "step_s": np.asarray(step_s)}


def speed_swings(v: np.ndarray, dv: float = OSC_DV) -> np.ndarray:
    """Amplitudes (m/s) of the speed swings of one vehicle, hysteresis ``dv``.

    A swing is a monotone run of the speed between two reversals; a reversal (a sign change of
    the acceleration) counts only once the speed has moved ``dv`` back from the last extreme, so
    that sampling noise and tiny wiggles are ignored. The last, unfinished run is included.
    """
    swings = []
    ext = v[0]  # last confirmed extreme
    run_ext = v[0]  # extreme of the current run
    direction = 0
    for s in v[1:]:
        if direction >= 0 and s > run_ext:
            run_ext = s
            direction = 1 if s - ext >= dv else direction
        elif direction <= 0 and s < run_ext:
            run_ext = s
            direction = -1 if ext - s >= dv else direction
        elif direction == 1 and run_ext - s >= dv:
            swings.append(run_ext - ext)
            ext, run_ext, direction = run_ext, s, -1
        elif direction == -1 and s - run_ext >= dv:
            swings.append(ext - run_ext)
            ext, run_ext, direction = run_ext, s, 1
    if direction != 0:
        swings.append(abs(run_ext - ext))
    return np.asarray(swings)


def oscillations(v: np.ndarray, step_s: float) -> tuple[int, float, float]:
    """Speed oscillations of one vehicle: (number of reversals of its speed averaged over
    OSC_SMOOTH_S, sum and largest amplitude (m/s) of its swings other than the two largest, which
    a slow-down and speed-up of the leader impose)."""
    win = max(int(round(OSC_SMOOTH_S / step_s)), 1)
    sw = speed_swings(np.convolve(v, np.ones(win) / win, mode="valid"))
    small = np.sort(sw)[:-2] if sw.size > 2 else np.zeros(0)
    return max(sw.size - 1, 0), float(small.sum()), float(small.max()) if small.size else 0.0


def _sign_changes(u: np.ndarray) -> int:
    sig = np.sign(u[np.abs(u) > BRAKE_THRESHOLD])
    return int(np.count_nonzero(sig[1:] != sig[:-1]))


def metrics(result: dict[str, np.ndarray]) -> dict[str, float]:
    """Scalar figures of one run (``docs/calibration.md`` defines them).

    * ``first_brake_s``: first sample at which vehicle 5 commands u < -0.01 m/s^2.
    * ``reaccel_s``: first sample t > max(30 s, first_brake_s) at which vehicle 5 commands
      u > +0.01 m/s^2 and from which its speed gains at least 1 m/s before its next braking
      command (u < -0.01): the start of its first real re-acceleration (command chatter, which
      gains a few tenths of m/s before braking again, does not count).
    * ``reaccel_final_s``: first sample after vehicle 5's last braking command at which it
      commands u > +0.01 m/s^2 (and t > 30 s): the start of the climb it never interrupts.
    * ``osc5``, ``osc_all``: number of speed reversals of vehicle 5 and summed over vehicles
      2..5: sign changes of the acceleration of the speed averaged over 1 s, counted once the
      averaged speed has swung at least 0.1 m/s back from its last extreme (hysteresis);
      ``osc5_amp``, ``osc_all_amp``: sum of the amplitudes (m/s) of the swings other than the two
      largest of each vehicle (its slow-down and its speed-up, which the schedule imposes);
      ``osc5_max``: the largest of those for vehicle 5.
    * ``chatter5``, ``chatter_all``: number of sign changes of the command (u < -0.01 to
      u > +0.01 or back, samples in between ignored) of vehicle 5 and of vehicles 2..5: mode
      chatter on a threshold, which the averaged speed does not show.
    * ``min_margin_m``: min over pairs and samples of x1 - s_n (negative = collision).
    * ``collision``: 1.0 if min_margin_m < 0.
    * ``mode5_qi_s``: time vehicle 5 spent in mode qi; ``guarded5_s``: time the sampling guard
      overrode it.
    * ``v5_min``: lowest speed of vehicle 5.
    """
    t, u, v, x = result["t"], result["u"], result["v"], result["x"]
    step_s = float(result["step_s"])
    u5, v5 = u[:, 4], v[:, 4]
    brake = np.flatnonzero(u5 < -BRAKE_THRESHOLD)
    first_brake = float(t[brake[0]]) if brake.size else math.nan
    reaccel = reacceleration_s(t, u5, v5, max(T_SLOW, first_brake)) if brake.size else math.nan
    after = (t > (t[brake[-1]] if brake.size else -1.0)) & (t > max(T_SLOW, first_brake))
    climb = np.flatnonzero(after & (u5 > BRAKE_THRESHOLD))
    out = {"first_brake_s": first_brake, "reaccel_s": reaccel,
           "reaccel_final_s": float(t[climb[0]]) if brake.size and climb.size else math.nan}
    osc_n, osc_amp = 0, 0.0
    for i in range(1, N_VEHICLES):
        n, amp, biggest = oscillations(v[:, i], step_s)
        osc_n += n
        osc_amp += amp
        if i == 4:
            out["osc5"], out["osc5_amp"], out["osc5_max"] = float(n), amp, biggest
    out["osc_all"] = float(osc_n)
    ch = [_sign_changes(u[:-1, i]) for i in range(1, N_VEHICLES)]
    out["chatter5"], out["chatter_all"] = float(ch[-1]), float(sum(ch))
    out["osc_all_amp"] = osc_amp
    margin = float(((x[:, :-1] - x[:, 1:]) - result["s_n"]).min())
    out["min_margin_m"] = margin
    out["collision"] = float(margin < 0)
    for q in range(1, 7):
        out[f"mode5_q{q}_s"] = float((result["mode"][:-1, 4] == q).sum() * step_s)
    out["guarded5_s"] = float(result["guarded"][:-1, 4].sum() * step_s)
    out["v5_min"] = float(v5.min())
    return out


def compare(params: AutomatonParams, vdt: VdtParams, step_s: float = 0.1,
            duration_s: float = 150.0) -> dict[str, dict[str, float]]:
    """Metrics with VDT on and off (same parameters otherwise)."""
    return {name: metrics(simulate_paper(params, replace(vdt, enabled=on), step_s, duration_s))
            for name, on in (("vdt_on", True), ("vdt_off", False))}


def paper_holds(on: dict[str, float], off: dict[str, float]) -> dict[str, bool]:
    """The paper's qualitative claims (a)-(d) for one pair of runs."""
    def lt(a, b):
        return bool(math.isfinite(a) and (not math.isfinite(b) or a < b))
    return {
        "a_no_collision": not on["collision"] and not off["collision"],
        "b_brakes_earlier": lt(on["first_brake_s"] + BRAKE_EARLIER_S, off["first_brake_s"]),
        "c_reaccel_100": bool(on["reaccel_s"] < 100.0
                              and (off["reaccel_s"] > 100.0 or math.isnan(off["reaccel_s"]))),
        "d_fewer_smaller_osc": bool(on["osc_all"] <= off["osc_all"]
                                    and on["osc_all_amp"] <= off["osc_all_amp"]),
    }


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m experiments.ideal_platoon", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--start-values", action="store_true",
                   help="start from PARAMETERS.md's start values instead of the calibrated "
                        "package defaults; options given explicitly still override them")
    for f in fields(AutomatonParams):
        opt = "--" + f.name.replace("_", "-")
        if f.name == "emergency":
            p.add_argument(opt, choices=("paper", "stopping"), default=None)
        else:
            p.add_argument(opt, type=float, default=None, help=f"default {f.default}")
    for f in fields(VdtParams):
        if f.name == "enabled":
            continue
        opt = "--" + f.name.replace("_", "-")
        if f.name == "include_self":
            p.add_argument(opt, choices=("false", "true"), default=None,
                           help="count own speed in V_n (default false)")
        else:
            p.add_argument(opt, type=float, default=None, help=f"default {f.default}")
    p.add_argument("--step", type=float, default=0.1, help="sample step, s (default 0.1)")
    p.add_argument("--duration", type=float, default=150.0, help="simulated time, s")
    return p


def main(argv: list[str] | None = None) -> None:
    args = _parser().parse_args(argv)
    a_kw = dict(START_AUTOMATON) if args.start_values else {}
    v_kw = dict(START_VDT) if args.start_values else {}
    for f in fields(AutomatonParams):
        if getattr(args, f.name) is not None:
            a_kw[f.name] = getattr(args, f.name)
    for f in fields(VdtParams):
        value = getattr(args, f.name, None)
        if f.name != "enabled" and value is not None:
            v_kw[f.name] = (value == "true") if f.name == "include_self" else value
    params, vdt = AutomatonParams(**a_kw), VdtParams(**v_kw)
    res = compare(params, vdt, args.step, args.duration)
    print(f"{params}\n{replace(vdt, enabled=True)}\nstep {args.step:g} s\n")
    print(f"{'metric':<16}{'VDT on':>10}{'VDT off':>10}")
    for k in res["vdt_on"]:
        print(f"{k:<16}{res['vdt_on'][k]:>10.2f}{res['vdt_off'][k]:>10.2f}")
    for claim, ok in paper_holds(res["vdt_on"], res["vdt_off"]).items():
        print(f"{claim:<22}{'yes' if ok else 'NO'}")


if __name__ == "__main__":
    main()
