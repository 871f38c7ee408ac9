"""The progress bar on a real terminal (a pty): no ``nan`` ETA, nothing before its delay."""
import os
import subprocess
import sys
import time

DRAW = """
import time
from cosim.progress import Progress
p = Progress(4, True, start=1)
p.update(1, "resumed ")       # nothing done since the start: no rate yet
time.sleep(0.3)               # past the 0.2 s redraw interval
p.update(2, "running ")
q = Progress(3, True, delay_s=60.0)
q.update(1, "hidden ")        # within its delay: not drawn
q.update(3, "hidden ")
"""


def _on_a_terminal(code: str) -> str:
    """What ``code`` writes to stderr when stderr is a pseudo-terminal."""
    main, child = os.openpty()
    proc = subprocess.Popen([sys.executable, "-c", code], stderr=child, env={**os.environ})
    os.close(child)
    chunks = []
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            data = os.read(main, 4096)
        except OSError:  # the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    os.close(main)
    assert proc.wait(timeout=60) == 0
    return b"".join(chunks).decode()


def test_the_eta_is_dashes_until_an_item_is_done_and_never_nan():
    text = _on_a_terminal(DRAW)
    first, second = [d for d in text.split("\r") if d.strip()][:2]
    assert "ETA --" in first and "resumed" in first, first
    assert "ETA" in second and "s running" in second and "--" not in second, second
    assert "nan" not in text and "hidden" not in text
