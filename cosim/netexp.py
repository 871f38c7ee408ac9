"""``cosim netexp``: network-only experiments on the netmodel radio (no SUMO, no controllers).

* ``cosim netexp pdr``: one sender, one receiver per distance; writes distance_m, sent, received, pdr.
* ``cosim netexp load``: N periodic beaconing nodes on a line or 4 lanes; writes pdr_bins.csv,
  delay.csv, cbr.csv (the column names of the ns-3 3.44 reference files load_pdr_bins.csv,
  load_delay.csv, load_cbr.csv) and perf.csv (wall time) to the output folder.
* ``cosim netexp relay``: N nodes on a line, the first broadcasts, relays carry it along;
  writes relay.csv (one row per receiver) and messages.parquet (the trace) to the output folder.

The network comes from the ``[network]`` table of the ``--config`` TOML file (an empty file gives
the standard defaults).
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import numpy as np

from cosim.scenario import read_toml
from netmodel.config import NetworkConfig
from netmodel.scenarios import TOPOLOGIES, run_load, run_pdr, run_relay, summarize_load


def load_network_config(path: Path) -> NetworkConfig:
    """The ``[network]`` table of a TOML file as a validated NetworkConfig."""
    data = read_toml(path, "config file")
    unknown = sorted(set(data) - {"network"})
    if unknown:
        raise ValueError(f"{path}: unknown table [{unknown[0]}]; a network experiment reads only [network]")
    return NetworkConfig.from_dict(data.get("network", {}))


def parse_range(text: str) -> np.ndarray:
    """``start:stop:step`` (stop included) or a comma-separated list of finite distances >= 0, in m."""
    try:
        if ":" in text:
            start, stop, step = (float(x) for x in text.split(":"))
            if not all(np.isfinite((start, stop, step))) or step <= 0 or stop < start or start < 0:
                raise ValueError
            return np.arange(start, stop + step / 2, step)
        out = np.array([float(x) for x in text.split(",")])
        if not np.all(np.isfinite(out)) or np.any(out < 0):
            raise ValueError
        return out
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected start:stop:step or a list of finite distances >= 0 in m, "
                                         f"not {text!r}") from None


def _write_csv(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def _phy_label(cfg: NetworkConfig) -> str:
    return "default" if cfg.radio.preamble_detection else "nopd"


def cmd_pdr(args: argparse.Namespace) -> int:
    cfg = load_network_config(args.config)
    received = run_pdr(cfg, args.distances, args.packets, args.payload, args.seed)
    rows = [{"distance_m": float(d), "sent": args.packets, "received": int(r), "pdr": r / args.packets}
            for d, r in zip(args.distances, received)]
    _write_csv(args.out, rows)
    print(f"wrote {args.out}")
    return 0


def cmd_load(args: argparse.Namespace) -> int:
    cfg = load_network_config(args.config)
    args.out.mkdir(parents=True, exist_ok=True)
    runs, perf = [], []
    for k in range(args.runs):
        t0 = time.perf_counter()
        run = run_load(cfg, args.n, args.spacing, args.duration, args.rate, args.payload,
                       seed=args.seed + k, topology=args.topology)
        runs.append(run)
        perf.append({"phy": _phy_label(cfg), "topology": args.topology, "n": args.n, "spacing_m": args.spacing,
                     "run": k + 1, "seed": args.seed + k, "sim_s": run.sim_s, "wall_s": run.wall_s,
                     "sim_s_per_wall_s": run.sim_s / run.wall_s, "setup_and_stats_s": time.perf_counter() - t0 - run.wall_s,
                     "generated": int(run.sent.sum()), "phy_tx": run.transmitted,
                     "mac_rx": int(run.received.sum())})
    key = {"phy": _phy_label(cfg), "topology": args.topology, "n": args.n, "spacing_m": args.spacing}
    summary = summarize_load(runs, key, window_s=f"{1 / args.rate:g}-{args.duration:g}")
    _write_csv(args.out / "pdr_bins.csv", summary.pdr_bins)
    _write_csv(args.out / "delay.csv", summary.delay)
    _write_csv(args.out / "cbr.csv", summary.cbr)
    _write_csv(args.out / "perf.csv", perf)
    print(f"wrote {args.out}/pdr_bins.csv, delay.csv, cbr.csv, perf.csv")
    return 0


def _at_least(lo: float, kind=int):
    def parse(text: str):
        value = kind(text)
        if not value >= lo:
            raise argparse.ArgumentTypeError(f"{value!r}: must be >= {lo:g}")
        return value
    return parse


def cmd_relay(args: argparse.Namespace) -> int:
    cfg = load_network_config(args.config)
    args.out.mkdir(parents=True, exist_ok=True)
    rows, trace = run_relay(cfg, args.n, args.spacing, args.messages, args.payload, args.interval, args.seed)
    _write_csv(args.out / "relay.csv", rows)
    trace.write_parquet(args.out / "messages.parquet")
    print(f"wrote {args.out}/relay.csv, messages.parquet")
    return 0


def register(subparsers) -> None:
    """Add the ``netexp`` command (sub-commands ``pdr`` and ``load``) to a ``cosim`` subparsers object."""
    netexp = subparsers.add_parser("netexp", help="network-only experiments (PDR vs distance, load)")
    sub = netexp.add_subparsers(dest="experiment", required=True)

    pdr = sub.add_parser("pdr", help="one sender, receivers at the given distances, no interference")
    pdr.add_argument("--config", type=Path, required=True, help="TOML file with a [network] table")
    pdr.add_argument("--distances", type=parse_range, default=parse_range("50:1500:50"),
                     help="receiver distances in m: start:stop:step or a comma list (default 50:1500:50)")
    pdr.add_argument("--packets", type=int, default=1000, help="frames sent (one every 100 ms)")
    pdr.add_argument("--payload", type=int, default=300, help="WSM payload, octets")
    pdr.add_argument("--seed", type=int, default=1)
    pdr.add_argument("--out", type=Path, default=Path("pdr.csv"), help="CSV file to write")
    pdr.set_defaults(func=cmd_pdr)

    load = sub.add_parser("load", help="N beaconing nodes: PDR per 50 m bin, delays, busy ratio")
    load.add_argument("--config", type=Path, required=True, help="TOML file with a [network] table")
    load.add_argument("--n", type=int, default=50, help="number of nodes")
    load.add_argument("--spacing", type=float, default=25.0, help="along-road spacing, m")
    load.add_argument("--duration", type=float, default=10.0, help="beaconing time, s (0.2 s drain follows)")
    load.add_argument("--rate", type=float, default=10.0, help="beacons per node per s")
    load.add_argument("--payload", type=int, default=300, help="WSM payload, octets")
    load.add_argument("--topology", choices=TOPOLOGIES, default="line",
                      help="line: x = i*spacing; lanes4: lane i mod 4, lanes 4 m apart")
    load.add_argument("--runs", type=int, default=1, help="independent runs (seeds seed, seed+1, ...)")
    load.add_argument("--seed", type=int, default=1)
    load.add_argument("--out", type=Path, default=Path("netexp-load"), help="folder to write")
    load.set_defaults(func=cmd_load)

    relay = sub.add_parser("relay", help="a line of nodes: the first broadcasts, relays carry it along")
    relay.add_argument("--config", type=Path, required=True, help="TOML file with a [network] table")
    relay.add_argument("--n", type=_at_least(2), default=5, help="number of nodes (>= 2)")
    relay.add_argument("--spacing", type=_at_least(1e-3, float), default=500.0, help="spacing, m")
    relay.add_argument("--messages", type=_at_least(1), default=100, help="messages from the first node")
    relay.add_argument("--interval", type=_at_least(1e-6, float), default=0.1, help="between messages, s")
    relay.add_argument("--payload", type=_at_least(0), default=300, help="WSM payload, octets")
    relay.add_argument("--seed", type=int, default=1)
    relay.add_argument("--out", type=Path, default=Path("netexp-relay"), help="folder to write")
    relay.set_defaults(func=cmd_relay)
