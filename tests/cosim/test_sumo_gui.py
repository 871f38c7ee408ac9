"""sumo-gui: the display is checked before anything starts; under Xvfb the controlled vehicles
show their automaton mode and V2X receivers flash a ring, in a real screenshot.

``python tests/cosim/test_sumo_gui.py docs/sumo-gui.png`` makes the picture of docs/scenarios.md
(the same scene, under an Xvfb it starts itself)."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from cosim.plots.domains import MODE_COLOURS  # noqa: E402
from cosim.sumo import Road, Simulation, Traffic, VehicleStart, VehicleType  # noqa: E402

VT = VehicleType(length_m=4.5, min_gap_m=2.0, a_max_mps2=5.0, v_max_mps=36.0)
PNG = b"\x89PNG\r\n\x1a\n"


@contextmanager
def xvfb():
    """An Xvfb server on a free display number (Xvfb picks it and says which: no race, no sleep)."""
    read, write = os.pipe()
    server = subprocess.Popen(["Xvfb", "-displayfd", str(write), "-screen", "0", "1280x720x24", "-nolisten", "tcp"],
                              pass_fds=(write,), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.close(write)
    number = b""
    try:
        while not number.endswith(b"\n"):
            chunk = os.read(read, 16)
            if not chunk:
                raise RuntimeError("Xvfb exited before it named its display")
            number += chunk
        yield f":{int(number)}"
    finally:
        os.close(read)
        server.terminate()
        server.wait(timeout=30)


def scene(out: Path, run_dir: Path) -> None:
    """The highway's on-ramp with a platoon in all six modes and two receivers flashing; the
    screenshot is written to ``out`` (sumo-gui writes it during the next step)."""
    platoon = [VehicleStart(f"v{i + 1}", 1960.0 - 22.0 * i, 25.0) for i in range(6)]
    traffic = Traffic(flow_vph=3000.0, ramp_flow_vph=900.0, fill_veh_per_km=40.0, until_s=30.0)
    with Simulation(run_dir, Road("highway", 6000.0, lanes=3), VT, platoon, 0.1, seed=1, gui=True,
                    traffic=traffic) as sim:
        view = sim._api.gui
        view.setOffset("View #0", 1950.0, -8.0)
        view.setZoom("View #0", 3000.0)
        for k in range(30):
            sim.show([1 + i for i in range(6)], receivers=["v2", "v5"] if k == 29 else [])
            sim.step(np.zeros(6))
        out.unlink(missing_ok=True)
        sim.screenshot(out)
        deadline = time.monotonic() + 60.0
        while not (out.is_file() and out.read_bytes().endswith(b"IEND\xaeB`\x82")):
            assert time.monotonic() < deadline, "sumo-gui wrote no screenshot within 60 s"
            sim.step(np.zeros(6))


def _pixels_near(image: np.ndarray, colour: str, tolerance: float = 40.0) -> int:
    rgb = np.array([int(colour[k:k + 2], 16) for k in (1, 3, 5)], dtype=float)
    return int((np.linalg.norm(image[..., :3].astype(float) - rgb, axis=-1) < tolerance).sum())


def test_gui_without_a_usable_display_is_one_line_before_anything_starts(tmp_path, monkeypatch):
    monkeypatch.setenv("DISPLAY", ":9731")  # no server there
    with pytest.raises(ValueError) as err:
        Simulation(tmp_path / "run", Road("straight", 500.0), VT, [VehicleStart("v1", 100.0, 5.0)], 0.1, gui=True)
    assert str(err.value) == ("gui=True (--gui): the display DISPLAY=':9731' does not accept a connection; "
                              "start an X server (e.g. Xvfb) or run without --gui")
    assert not (tmp_path / "run").exists()  # nothing was written or started


@pytest.mark.skipif(shutil.which("Xvfb") is None, reason="Xvfb is not installed (Debian: apt-get install xvfb)")
def test_the_gui_colours_vehicles_by_mode_and_flashes_receivers(tmp_path, monkeypatch):
    from PIL import Image
    with xvfb() as display:
        monkeypatch.setenv("DISPLAY", display)
        scene(tmp_path / "shot.png", tmp_path / "run")
    data = (tmp_path / "shot.png").read_bytes()
    assert data.startswith(PNG)
    image = np.asarray(Image.open(tmp_path / "shot.png").convert("RGB"))
    assert image.shape[1] >= 1000 and image.shape[0] >= 500
    for mode, colour in enumerate(MODE_COLOURS, start=1):
        assert _pixels_near(image, colour) >= 5, f"no vehicle in the colour of mode {mode} ({colour})"
    assert _pixels_near(image, "#ff00ff", 60.0) >= 20, "no receiver ring"


if __name__ == "__main__":
    target = Path(sys.argv[1]).resolve()
    import tempfile
    with tempfile.TemporaryDirectory() as tmp, xvfb() as display:
        os.environ["DISPLAY"] = display
        scene(target, Path(tmp) / "run")
    print(target)
