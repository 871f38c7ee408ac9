"""report.html of a run, a study and a sweep's index.html: self-contained (every image embedded,
no external URL), with status, key figures, warnings and provenance; and in headless Chromium
(Debian's package) every figure decodes and the console stays free of errors."""
import base64
import fcntl
import json
import os
import re
import select
import shutil
import subprocess
import time
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from cosim import scenario as sc
from cosim.cli import main
from cosim.orchestrator import run
from cosim.plots.run import FIGURES
from cosim.report import markdown_html, sweep_run, write_run_report, write_study_report, write_sweep_index
from tests.cosim.test_plot_run import IDS, beacons, platoon_rows, write_run

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory) -> Path:
    """A real 10 s run of the paper scenario (SUMO, the network model, in-process controllers)
    and its report."""
    folder = tmp_path_factory.mktemp("paper")
    summary = run(sc.load("paper", ["run.duration_s=10", "transport.kind=inproc"]), folder, quiet=True)
    assert summary["status"] == "ok"
    write_run_report(folder)
    return folder


def images(page: str) -> list[bytes]:
    """The decoded data of every <img> of ``page``; AssertionError for one that is not embedded."""
    found = []
    for src in re.findall(r"<img\b[^>]*\bsrc=\"([^\"]*)\"", page):
        assert src.startswith("data:image/png;base64,"), src[:80]
        found.append(base64.b64decode(src.split(",", 1)[1], validate=True))
    return found


def assert_self_contained(page: str) -> None:
    assert not re.search(r"https?://|//[a-z0-9.-]+\.[a-z]{2,}/", page, re.I), "an external URL"
    assert not re.search(r"<(script|link|iframe|object|embed)\b", page, re.I)
    assert not re.search(r"url\(", page), "a CSS url()"
    for tag in re.findall(r"<[^>]+\b(?:src|href)=\"([^\"]*)\"", page):
        assert tag.startswith("data:") or not re.match(r"[a-z]+:", tag), tag[:80]


def test_run_report_embeds_every_figure_and_the_key_figures(paper_run):
    page = (paper_run / "report.html").read_text()
    assert_self_contained(page)
    pngs = images(page)
    assert len(pngs) == len(FIGURES) and all(p.startswith(PNG_MAGIC) and len(p) > 10_000 for p in pngs)
    summary = json.loads((paper_run / "summary.json").read_text())
    assert '<span class="status ok">ok</span>' in page
    assert f"{summary['min_gap_m']:.2f} m" in page and f"{summary['network']['pdr']:.3f}" in page
    for vid, x in summary["vehicles"].items():
        first = "–" if x["first_brake_s"] is None else f"{x['first_brake_s']:.1f}"
        assert f"{vid} {first} s" in page
    assert "<h2>Warnings</h2>" in page and "<h2>Provenance</h2>" in page


def test_failed_run_report_says_failed_with_the_error_and_shows_warnings_and_provenance(tmp_path):
    summary = {"status": "failed", "error": "agent v3 <lost> after 0.2 s", "collisions": 1,
               "collision_events": [{"t_s": 0.1, "collider": "v3", "victim": "v2", "kind": "collision"}],
               "warnings": ["budget dropped 97 % of messages (29263): network.budget.road_safety_s = 0.1 s is "
                            "below the configured delay"],
               "network": {"delivered": 10, "budget_violations": 30, "pdr": 0.25},
               "vehicles": {v: {"first_brake_s": None} for v in IDS},
               "provenance": {"version": "0.1.0", "commit": "abc1234", "dirty": True, "python": "3.11.2",
                              "command": ["cosim", "run", "paper"]}}
    folder = write_run(tmp_path / "run", platoon_rows(5, 3), beacons(IDS, 3), summary, parts=True)
    page = write_run_report(folder).read_text()
    assert_self_contained(page)
    assert '<span class="status failed">failed</span>' in page
    assert "Error: agent v3 &lt;lost&gt; after 0.2 s" in page
    assert "budget dropped 97 % of messages (29263)" in page
    assert "75.0 % of deliveries (30)" in page  # 30 of 10 + 30
    assert "<code>abc1234</code>" in page and "<code>cosim run paper</code>" in page
    assert "v3→v2 at 0.1 s" in page
    assert len(images(page)) == len(FIGURES)


def test_report_of_a_run_without_traces_still_tells_its_status(tmp_path):
    folder = write_run(tmp_path / "run", None, summary={"status": "failed", "error": "SUMO did not start"})
    page = write_run_report(folder).read_text()
    assert "status failed" in page and "SUMO did not start" in page
    assert "No figures: run folder" in page and not images(page)


def _sweep(tmp_path: Path) -> Path:
    sweep = tmp_path / "sweep"
    for run_id in ("r0", "r1"):
        write_run(sweep / "runs" / run_id, platoon_rows(2, 10), None,
                  {"warnings": ["no V2X delivery to v2, which has VDT on"]} if run_id == "r1" else {})
    pq.write_table(pa.table({"run_id": ["r0", "r1"], "sweep": ["s", "s"], "status": ["ok", "failed"],
                             "seed": [1, 1], "index": [0, 1], "network.impairment.delay_s": [0.0, 0.2],
                             "run.duration_s": [1.0, 1.0], "error": [None, "exit status 1"],
                             "collisions": [0, 2], "min_gap_m": [30.0, -1.5]}), sweep / "runs.parquet")
    return sweep


def test_sweep_index_links_each_written_report_and_names_the_command_for_the_others(tmp_path):
    sweep = _sweep(tmp_path)
    assert sweep_run(sweep, 1) == sweep / "runs" / "r1"
    with pytest.raises(ValueError, match=r"--run 5: no run with that index .*indices: 0\.\.1"):
        sweep_run(sweep, 5)
    assert main(["report", str(sweep), "--run", "1"]) == 0
    assert (sweep / "runs" / "r1" / "report.html").is_file() and not (sweep / "runs" / "r0" / "report.html").exists()
    page = (sweep / "index.html").read_text()
    assert_self_contained(page)
    assert '<a href="runs/r1/report.html">report</a>' in page
    assert f"cosim report {sweep} --run 0" in page
    assert "network<wbr>.impairment<wbr>.delay_s" in page and "duration_s" not in page  # only what varies
    assert "no V2X delivery to v2, which has VDT on" in page and "exit status 1" in page
    assert '<a href="../../index.html">' in (sweep / "runs" / "r1" / "report.html").read_text()


def test_sweep_without_an_index_column_is_a_clear_error(tmp_path):
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    pq.write_table(pa.table({"run_id": ["r0"], "status": ["ok"]}), sweep / "runs.parquet")
    with pytest.raises(ValueError, match="runs.parquet has no index column"):
        sweep_run(sweep, 0)


def test_study_report_renders_its_markdown_with_the_figures_embedded(tmp_path):
    sweep = _sweep(tmp_path)
    (sweep / "fig.png").write_bytes(PNG_MAGIC + b"made-up bytes")
    (sweep / "report.md").write_text("# My study\n\n2 runs, table `runs.parquet`.\n\n## Results\n\n"
                                     "- the printed Delta E: collisions in **3 of 3** runs\n- the corrected one: none\n\n"
                                     "| delay [ms] | loss |\n|---|---|\n| 0 | 0.5 |\n\n![fig.png](fig.png)\n"
                                     "![gone.png](gone.png)\n")
    page = write_study_report(sweep).read_text()
    assert_self_contained(page)
    assert "<h1>My study</h1>" in page and "<h2>Results</h2>" in page
    assert "<li>the printed Delta E: collisions in <strong>3 of 3</strong> runs</li>" in page
    assert "<th>delay [ms]</th>" in page and '<td class="num">0.5</td>' in page and "---" not in page
    assert images(page) == [PNG_MAGIC + b"made-up bytes"]
    assert "missing figure gone.png" in page
    assert "no V2X delivery to v2, which has VDT on (1 runs)" in page
    assert (sweep / "index.html").is_file() and 'href="report.html"' in (sweep / "index.html").read_text()


def test_markdown_escapes_html():
    assert markdown_html("a <b> & `x<y>`", Path(".")) == "<p>a &lt;b&gt; &amp; <code>x&lt;y&gt;</code></p>"


class Chromium:
    """Headless Chromium driven over the DevTools protocol on a pipe (--remote-debugging-pipe: the
    browser reads NUL-terminated JSON commands on fd 3 and writes replies and events on fd 4)."""

    def __init__(self, profile: Path, timeout_s: float = 120.0):
        to_browser, self._out = os.pipe()
        self._in, from_browser = os.pipe()
        # the child's ends above 4, so that moving one to fd 3 or 4 cannot overwrite the other
        to_browser, from_browser = (self._above_4(fd) for fd in (to_browser, from_browser))
        self.timeout_s = timeout_s
        args = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync",
                f"--user-data-dir={profile}", "--remote-debugging-pipe", "about:blank"]
        self.log = open(profile.parent / "chromium.log", "wb")
        # bash moves the pipe ends to fds 3 and 4 (dash takes one-digit fds only)
        self.proc = subprocess.Popen(["bash", "-c", f'exec "$@" 3<&{to_browser} 4>&{from_browser}', "bash", *args],
                                     pass_fds=(to_browser, from_browser), stdout=self.log, stderr=subprocess.STDOUT)
        os.close(to_browser)
        os.close(from_browser)
        self._buffer, self._next, self._replies, self.events = b"", 0, {}, []

    @staticmethod
    def _above_4(fd: int) -> int:
        moved = fcntl.fcntl(fd, fcntl.F_DUPFD_CLOEXEC, 5)
        os.close(fd)
        return moved

    def _read(self, deadline: float) -> None:
        left = deadline - time.monotonic()
        if left <= 0:
            raise TimeoutError(f"chromium gave no answer in {self.timeout_s} s (see chromium.log)")
        if select.select([self._in], [], [], left)[0]:
            chunk = os.read(self._in, 1 << 20)
            if not chunk:
                raise RuntimeError("chromium closed its DevTools pipe (see chromium.log)")
            *messages, self._buffer = (self._buffer + chunk).split(b"\0")
            for raw in messages:
                m = json.loads(raw)
                if "id" in m:
                    self._replies[m["id"]] = m
                else:
                    self.events.append(m)

    def send(self, method: str, params: dict | None = None, session: str | None = None) -> dict:
        self._next += 1
        message = {"id": self._next, "method": method, "params": params or {}}
        if session:
            message["sessionId"] = session
        os.write(self._out, json.dumps(message).encode() + b"\0")
        deadline = time.monotonic() + self.timeout_s
        while self._next not in self._replies:
            self._read(deadline)
        reply = self._replies.pop(self._next)
        assert "error" not in reply, f"{method}: {reply['error']}"
        return reply["result"]

    def until(self, method: str, session: str) -> None:
        deadline = time.monotonic() + self.timeout_s
        while not any(e["method"] == method and e.get("sessionId") == session for e in self.events):
            self._read(deadline)

    def open(self, url: str) -> tuple[list, list, list]:
        """Load ``url`` in a new tab; (images as [alt, natural width, natural height] after decoding,
        console and page errors, URLs requested other than file: and data:)."""
        target = self.send("Target.createTarget", {"url": "about:blank"})["targetId"]
        session = self.send("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        for domain in ("Page", "Runtime", "Log", "Network"):
            self.send(f"{domain}.enable", session=session)
        self.events.clear()
        self.send("Page.navigate", {"url": url}, session)
        self.until("Page.loadEventFired", session)
        decoded = self.send("Runtime.evaluate", {"expression": (
            "Promise.all([...document.images].map(i => i.decode().then("
            "() => [i.alt, i.naturalWidth, i.naturalHeight], () => [i.alt, 0, 0])))"),
            "awaitPromise": True, "returnByValue": True}, session)["result"]["value"]
        mine = [e for e in self.events if e.get("sessionId") == session]
        errors = [e["params"] for e in mine if e["method"] == "Runtime.exceptionThrown"
                  or (e["method"] == "Runtime.consoleAPICalled" and e["params"]["type"] in ("error", "assert"))
                  or (e["method"] == "Log.entryAdded" and e["params"]["entry"]["level"] == "error")]
        requested = [e["params"]["request"]["url"] for e in mine if e["method"] == "Network.requestWillBeSent"]
        self.send("Target.closeTarget", {"targetId": target})
        return decoded, errors, [u for u in requested if not u.startswith(("file:", "data:"))]

    def close(self) -> None:
        try:
            self.send("Browser.close")
            self.proc.wait(timeout=self.timeout_s)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()
            os.close(self._in)
            os.close(self._out)
            self.log.close()


@pytest.mark.skipif(not os.access(CHROMIUM, os.X_OK), reason="Chromium is not installed (apt-get install chromium)")
def test_run_and_sweep_pages_render_every_figure_in_headless_chromium_without_console_errors(paper_run, tmp_path):
    broken = tmp_path / "broken.html"  # the check must see a broken image and a console error
    broken.write_text('<!DOCTYPE html><img alt="bad" src="data:image/png;base64,iVBORw0KGgo=">'
                      '<script>console.error("boom")</script>')
    write_sweep_index(_sweep(tmp_path))
    profile = tmp_path / "profile"
    profile.mkdir()
    browser = Chromium(profile)
    try:
        decoded, errors, external = browser.open((paper_run / "report.html").as_uri())
        assert [alt for alt, _, _ in decoded] == list(FIGURES)
        assert all(width > 600 and height > 250 for _, width, height in decoded), decoded
        assert errors == [] and external == []
        decoded, errors, external = browser.open((tmp_path / "sweep" / "index.html").as_uri())
        assert decoded == [] and errors == [] and external == []
        decoded, errors, _ = browser.open(broken.as_uri())
        assert decoded == [["bad", 0, 0]] and errors, "the check did not notice a broken page"
    finally:
        browser.close()
