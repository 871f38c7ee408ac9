"""Rerun the calibration sweep of the paper scenario under ideal information and print its tables.

``python -m experiments.calibrate [--jobs 2] [--quick]`` prints, as Markdown:

1. a factorial core: emergency x include_self x c_s x gamma, the rest at the recommended values;
2. one parameter at a time around the recommended values (both emergency variants, the printed
   sum include_self = false);
3. the recommended set at sample steps 0.1 s and 0.01 s (``--quick`` skips 0.01 s).

Each row runs the scenario with VDT on and off (``experiments.ideal_platoon.compare``) and gives
vehicle 5's first braking and re-acceleration times (on/off), the speed oscillations and command
chatter of vehicles 2..5 (on/off), the smallest gap margin x1 - s_n (on/off) and which of the
paper's claims (a)-(d) hold. ``docs/calibration.md`` explains the method and the choices.
About 1.5 minutes on 2 cores.
"""
from __future__ import annotations

import argparse
import math
from dataclasses import replace
from multiprocessing import Pool

from experiments.ideal_platoon import START_AUTOMATON, START_VDT, compare, paper_holds
from vehicles import AutomatonParams, VdtParams


EMERGENCY = ("paper", "stopping")
START = {**START_AUTOMATON, **START_VDT}
"""The start values of PARAMETERS.md where they differ from the recommended set (the defaults)."""


def recommended(emergency: str = "paper", **changes) -> tuple[AutomatonParams, VdtParams]:
    """The recommended parameter pair, with ``changes`` applied (fields of either dataclass)."""
    a_fields = set(AutomatonParams.__dataclass_fields__)
    a = {"emergency": emergency, **{k: v for k, v in changes.items() if k in a_fields}}
    v = {k: x for k, x in changes.items() if k not in a_fields}
    return AutomatonParams(**a), VdtParams(**v)


def _run(job):
    label, emergency, changes, step_s = job
    try:
        params, vdt = recommended(emergency, **changes)
        params.check_g(vdt.alpha_t_max)
    except ValueError as exc:
        return job, None, str(exc)
    res = compare(params, vdt, step_s)
    return job, res, paper_holds(res["vdt_on"], res["vdt_off"])


def _fmt(x: float, nd: int = 1) -> str:
    return "–" if isinstance(x, float) and math.isnan(x) else f"{x:.{nd}f}"


HEADER = ("| set | emergency | step s | first brake on/off s | reaccel on/off s "
          "| final climb on/off s | osc on/off (n, m/s) | chatter on/off | min margin on/off m "
          "| claims |\n|---|---|---|---|---|---|---|---|---|---|")


def _row(job, res, holds) -> str:
    label, emergency, _, step_s = job
    if res is None:
        return f"| {label} | {emergency} | {step_s:g} | invalid: {holds} |||||||"
    on, off = res["vdt_on"], res["vdt_off"]
    claims = "".join(c if ok else "-" for c, ok in zip("abcd", holds.values()))
    return (f"| {label} | {emergency} | {step_s:g} "
            f"| {_fmt(on['first_brake_s'])} / {_fmt(off['first_brake_s'])} "
            f"| {_fmt(on['reaccel_s'])} / {_fmt(off['reaccel_s'])} "
            f"| {_fmt(on['reaccel_final_s'])} / {_fmt(off['reaccel_final_s'])} "
            f"| {on['osc_all']:.0f}, {on['osc_all_amp']:.2f} / {off['osc_all']:.0f}, "
            f"{off['osc_all_amp']:.2f} "
            f"| {on['chatter_all']:.0f} / {off['chatter_all']:.0f} "
            f"| {_fmt(on['min_margin_m'])} / {_fmt(off['min_margin_m'])} | {claims} |")


def _label(changes: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in changes.items()) or "recommended"


def _keep_cr(changes: dict) -> dict:
    """Lower c_r to c_s where a change of c_s would break c_s >= c_r."""
    c_s = changes.get("c_s", AutomatonParams.c_s)
    if "c_r" not in changes and c_s < AutomatonParams.c_r:
        return {**changes, "c_r": c_s}
    return changes


def _core(include_self: bool, c_s: float, gamma: float) -> dict:
    return _keep_cr(dict(include_self=include_self, c_s=c_s, gamma=gamma))


def jobs(quick: bool = False) -> list[tuple[str, list]]:
    """The tables as (title, [job, ...]); a job is (label, emergency, changes, step_s)."""
    core = [(_label(ch), em, ch, 0.1)
            for em in EMERGENCY for inc in (False, True) for c_s in (0.1, 0.2, 0.3)
            for gamma in (1.0, 2.0, 3.0, 4.0)
            for ch in [_core(inc, c_s, gamma)]]
    one = [dict(c_s=v) for v in (0.1, 0.2, 0.25, 0.3, 0.35)]
    one += [dict(c_r=v) for v in (0.1, 0.2, 0.275)] + [dict(t_d=v) for v in (4.0, 6.0)]
    one += [dict(alpha1=v) for v in (0.2, 0.5)] + [dict(gamma=v) for v in (1.0, 2.0, 3.0, 3.5)]
    one += [dict(alpha_t_max=1.25), dict(alpha_t_max=2.0), dict(alpha_t_max=2.0, g=600.0)]
    one += [dict(alpha_t_0=v) for v in (0.2, 0.5, 0.8)] + [dict(include_self=True)]
    one = [_keep_cr(ch) for ch in one]
    oat = [(_label(ch), em, ch, 0.1) for ch in [START, {}] + one for em in EMERGENCY]
    steps = (0.1,) if quick else (0.1, 0.01)
    final = [(_label(ch), em, ch, step) for step in steps for em in EMERGENCY
             for ch in ({}, {"include_self": True})]
    return [("Factorial core (other fields recommended), step 0.1 s", core),
            ("One at a time around the recommended set, step 0.1 s", oat),
            ("Recommended set at both sample steps", final)]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m experiments.calibrate", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--quick", action="store_true", help="skip the 0.01 s runs")
    args = ap.parse_args(argv)
    print(f"Recommended (the package defaults): {AutomatonParams()}, {VdtParams()}")
    print("claims: a no collision, b VDT brakes >= 2 s earlier, c reaccel < 100 s with VDT and"
          " > 100 s without, d VDT oscillations fewer-or-equal and smaller-or-equal.\n")
    tables = jobs(args.quick)
    flat = [j for _, js in tables for j in js]
    # the slow 0.01 s runs first so that both workers stay busy to the end
    order = sorted(range(len(flat)), key=lambda i: flat[i][3])
    with Pool(args.jobs) as pool:
        done = dict(zip(order, pool.map(_run, [flat[i] for i in order], chunksize=1)))
    k = 0
    for title, js in tables:
        print(f"### {title}\n\n{HEADER}")
        for _ in js:
            print(_row(*done[k]))
            k += 1
        print()


if __name__ == "__main__":
    main()
