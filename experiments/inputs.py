"""Input files of runs on Dask workers, which may not see the files of the machine that submits.

The sweep reads every input file a run names (``grid.INPUT_FILE_KEYS``, plus the net, route and
additional files a SUMO configuration names) once, scatters its bytes to the cluster, and the
worker's ``materialise`` writes them under the run's task folder, in the same layout relative to
each other (so a ``.sumocfg`` finds its files), and points the run's config at the copies.
"""
from __future__ import annotations

import os
import tempfile
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

from cosim import scenario as sc
from experiments.grid import INPUT_FILE_KEYS

SUMO_CONFIG_INPUTS = ("net-file", "route-files", "additional-files")
"""The ``<input>`` entries of a SUMO configuration that name files (comma-separated lists)."""
FILES_DIR = "files"


def sumo_config_files(path: str) -> list[str]:
    """The files a SUMO configuration's ``<input>`` names, as absolute paths (relative ones are
    relative to the configuration); ValueError naming the file if it cannot be read, or names an
    absolute path (its copy on a worker would still point there)."""
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as err:
        raise ValueError(f"road.config_file = {path!r}: cannot be read as a SUMO configuration: {err}") from None
    found = []
    for entry in SUMO_CONFIG_INPUTS:
        for node in root.iter(entry):
            for name in filter(None, (n.strip() for n in node.get("value", "").split(","))):
                if os.path.isabs(name):
                    raise ValueError(f"road.config_file = {path!r}: {entry} {name!r} is an absolute path; "
                                     "runs on Dask need paths relative to the configuration")
                found.append(os.path.normpath(os.path.join(os.path.dirname(path), name)))
    return found


def run_files(inputs: tuple[str, ...], config_files: dict[str, list[str]]) -> list[str]:
    """A run's input files (``RunTask.inputs``) with those its SUMO configurations name;
    ``config_files`` caches ``sumo_config_files`` by path."""
    out = list(inputs)
    for path in inputs:
        if path.endswith(".sumocfg"):
            if path not in config_files:
                config_files[path] = sumo_config_files(path)
            out += config_files[path]
    return list(dict.fromkeys(out))


def read_file(path: str) -> bytes:
    """The bytes of an input file; ValueError naming it if it cannot be read."""
    try:
        return Path(path).read_bytes()
    except OSError as err:
        raise ValueError(f"input file {path!r}: cannot be read: {err.strerror}") from None


def _write_atomic(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.replace(tmp, path)


def materialise(config: str, files: dict[str, bytes], folder: Path) -> str:
    """Write ``files`` ({original absolute path: bytes}) under ``folder/files/`` (their layout
    relative to their common folder kept) and return ``config`` (TOML) with every input-file key
    pointing at the copies."""
    folder = Path(folder) / FILES_DIR
    root = os.path.commonpath([os.path.dirname(p) for p in files])
    copies = {p: folder / os.path.relpath(p, root) for p in files}
    for path, data in files.items():
        _write_atomic(copies[path], data)
    table = tomllib.loads(config)

    def moved(value):
        if isinstance(value, list):
            return [moved(v) for v in value]
        return str(copies[value]) if value in copies else value

    for dotted in INPUT_FILE_KEYS:
        section, key = dotted.split(".")
        if key in table.get(section, {}):
            table[section][key] = moved(table[section][key])
    return sc.to_toml(table)
