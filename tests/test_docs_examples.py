"""The analysis examples of docs/traces.md run on a real results folder (pandas and DuckDB)."""
import contextlib
import io
import re
from pathlib import Path

import pytest

from cosim import scenario as sc
from cosim.orchestrator import run

DOC = Path(__file__).resolve().parents[1] / "docs" / "traces.md"


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    assert run(sc.load("paper", ["run.duration_s=5", "transport.kind=inproc"]), out, quiet=True)["status"] == "ok"
    return out


def test_trace_example_computes_link_delivery_and_age_of_information(paper):
    pytest.importorskip("pandas")
    code = re.search(r"```python\n(.*?)```", DOC.read_text(), re.S).group(1)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(code.replace('"runs/paper"', repr(str(paper))), {})
    text = out.getvalue()
    assert "delivery_ratio" in text and "aoi_mean_s" in text
    assert len([line for line in text.splitlines() if line.startswith(("v1 ", "v2 ", "v3 ", "v4 ", "v5 "))]) == 5


def test_the_duckdb_queries_run(paper):
    duckdb = pytest.importorskip("duckdb")
    sql = re.search(r"```sql\n(.*?)```", DOC.read_text(), re.S).group(1)
    for query in [q for q in sql.replace("runs/paper", str(paper)).split(";") if q.strip()]:
        rows = duckdb.sql(query).fetchall()
        assert len(rows) >= 5
