"""Build the ns-3 reference harness against the PyPI wheel and time experiment C's load runs."""
from __future__ import annotations

import argparse
import csv
import subprocess
import sys
import tempfile
import venv
from pathlib import Path

HERE = Path(__file__).resolve().parent
VENV = HERE / ".venv"
BINARY = HERE / "ns3_80211p_ref"
WHEEL = "ns3==3.44.post0"


def ensure_built() -> Path:
    """Install the ns3 wheel into bench/ns3/.venv and compile the harness, if not done yet."""
    python = VENV / "bin" / "python"
    if not python.exists():
        venv.create(VENV, with_pip=True)
        subprocess.run([python, "-m", "pip", "install", "--quiet", WHEEL], check=True)
    if not BINARY.exists():
        subprocess.run(["bash", HERE / "build.sh", python], check=True, cwd=HERE)
    return BINARY


def time_load_run(n: int, spacing_m: float = 10.0, topology: str = "lanes4", loss: str = "logdistance",
                  phy: str = "default", error_model: str = "nist") -> dict:
    """Run one experiment-C load run with N nodes (``loss``, ``phy``, ``error_model``: the harness's
    ``--loss``, ``--phy`` and ``--errorModel``; NIST, as netmodel, not the harness's default table
    model, which decides receptions where preamble detection does not); return the harness's
    perf_runs.csv row."""
    binary = ensure_built()
    with tempfile.TemporaryDirectory() as out:
        subprocess.run([binary, "--mode=load", f"--topology={topology}", f"--spacing={spacing_m:g}",
                        f"--n={n}", f"--loss={loss}", f"--phy={phy}", f"--errorModel={error_model}", "--lite=1",
                        "--runs=1", "--tag=bench", f"--outDir={out}"],
                       check=True, stdout=subprocess.DEVNULL)
        with open(Path(out) / "perf_runs.csv", newline="") as f:
            return next(csv.DictReader(f))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, nargs="+", default=[100, 300])
    args = ap.parse_args(argv)
    print("| N | ns-3 wall s | sim s / wall s |\n|---|---|---|")
    for n in args.n:
        row = time_load_run(n)
        print(f"| {n} | {float(row['wall_s']):.2f} | {float(row['sim_s_per_wall_s']):.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
