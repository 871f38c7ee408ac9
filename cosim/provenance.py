"""Which code produced a result: the package version, its git commit (when run from a checkout),
the versions of SUMO, zenoh, numpy, simpy and Python, the platform and the command line."""
from __future__ import annotations

import functools
import platform
import shlex
import subprocess
import sys
from importlib import metadata
from pathlib import Path

PACKAGE = "v2x-cosim"
_DISTRIBUTIONS = {"sumo": "eclipse-sumo", "zenoh": "eclipse-zenoh", "numpy": "numpy", "simpy": "simpy"}


def _version(distribution: str) -> str | None:
    try:
        return metadata.version(distribution)
    except metadata.PackageNotFoundError:
        return None


def _git(*args: str) -> str | None:
    """Output of a git command in this package's source folder, None outside a checkout."""
    try:
        proc = subprocess.run(["git", *args], cwd=Path(__file__).resolve().parent, capture_output=True,
                              text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return proc.stdout.strip() if proc.returncode == 0 else None


@functools.cache
def _code() -> dict:
    commit = _git("rev-parse", "HEAD")
    dirty = None if commit is None else bool(_git("status", "--porcelain", "--untracked-files=no"))
    return {"version": _version(PACKAGE), "commit": commit, "dirty": dirty,
            **{name: _version(dist) for name, dist in _DISTRIBUTIONS.items()},
            "python": platform.python_version(), "platform": platform.platform()}


def provenance() -> dict:
    """version, commit, dirty, sumo, zenoh, numpy, simpy, python, platform, command."""
    return {**_code(), "command": shlex.join([Path(sys.argv[0]).name, *sys.argv[1:]])}


def version_line() -> str:
    """What ``cosim --version`` prints."""
    p = _code()
    commit = f", commit {p['commit'][:12]}{' (dirty)' if p['dirty'] else ''}" if p["commit"] else ""
    return (f"cosim {p['version']}{commit}; SUMO {p['sumo']}, zenoh {p['zenoh']}, numpy {p['numpy']}, "
            f"simpy {p['simpy']}, Python {p['python']}")


def toml_header(p: dict) -> str:
    """The provenance as TOML comment lines (the head of a run's config.toml)."""
    return "".join(f"# {k}: {v}\n" for k, v in p.items())
