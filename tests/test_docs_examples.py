"""The analysis example of docs/traces.md runs on a real results folder."""
import contextlib
import io
import re
from pathlib import Path

import pytest

from cosim import scenario as sc
from cosim.orchestrator import run

DOC = Path(__file__).resolve().parents[1] / "docs" / "traces.md"


def test_trace_example_computes_link_delivery_and_age_of_information(tmp_path):
    pytest.importorskip("pandas")
    run(sc.load("paper", ["run.duration_s=5", "transport.kind=inproc"]), tmp_path, quiet=True)
    code = re.search(r"```python\n(.*?)```", DOC.read_text(), re.S).group(1)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(code.replace('"runs/paper"', repr(str(tmp_path))), {})
    text = out.getvalue()
    assert "delivery_ratio" in text and "aoi_mean_s" in text
    assert len([line for line in text.splitlines() if line.startswith(("v1 ", "v2 ", "v3 ", "v4 ", "v5 "))]) == 5
