"""Self-contained HTML reports: ``report.html`` of a run (status, key figures, warnings, per-vehicle
table, network figures, provenance and the PNG figures embedded as base64), ``report.html`` of a
study (its Markdown report with the figures embedded) and ``index.html`` of a sweep (one row per
run, linking each run's report). The pages load nothing: no scripts, no styles or images from
elsewhere, so they open in any browser without a network."""
from __future__ import annotations

import base64
import html
import json
import re
from pathlib import Path

import pyarrow.parquet as pq

from cosim import results

STYLE = """
body { font: 14px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; margin: 2em auto;
       max-width: 1150px; padding: 0 1em; color: #1b1b1b; }
h1 { font-size: 1.6em; margin-bottom: .2em; } h2 { margin-top: 1.6em; border-bottom: 1px solid #ddd; }
table { border-collapse: collapse; margin: .6em 0; font-size: 13px; }
th, td { border: 1px solid #d4d4d4; padding: 3px 8px; text-align: left; vertical-align: top; }
th { background: #f3f3f3; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
.meta { color: #555; } .status { display: inline-block; padding: .25em .7em; border-radius: 4px;
        font-weight: bold; color: white; } .ok { background: #1a7f37; }
.failed, .crashed { background: #c62828; } .interrupted, .running { background: #b26a00; }
.error { border-left: 4px solid #c62828; background: #fdecea; padding: .5em .8em; }
.warnings li { color: #8a4b00; } figure { margin: 1.2em 0; } figure img { max-width: 100%; }
figcaption { color: #444; font-size: 13px; } code, pre { background: #f6f6f6; font-size: 12.5px; }
pre { padding: .6em; overflow-x: auto; } .small { font-size: 12px; color: #555; }
"""

CAPTIONS = {
    "gaps": "Bumper-to-bumper gap of each vehicle to the one ahead (x1 − L). Dashed red: the collision "
            "distance s_n = L + L0 (gap L0); crosses: SUMO's collisions (summary.json collision_events).",
    "speeds": "Speed of each vehicle.",
    "accelerations": "Per vehicle: the command u as the controller gave it (grey steps), the acceleration "
                     "SUMO applied (thin) and its 1 s moving mean (bold).",
    "modes": "Automaton mode of each vehicle over time; vehicles with another controller show it, and the "
             "time a CACC ran degraded on its ACC fallback.",
    "alpha_t": "alpha_T computed from V2X knowledge (solid) and from the true speeds (dashed, the oracle); "
               "below, their difference.",
    "phase": "Phase portraits in the automaton's state (x2 = v_ahead − v, x1 = gap + L) with s_n.",
    "network": "Delivery ratio per link (WSMs of the source delivered at the receiver over those it "
               "generated), the distribution of the delivery delay, the age of information of the "
               "leader's reports at each vehicle (aoi table) and the channel busy ratio per second "
               "(channel table).",
}
VEHICLE_COLUMNS = {  # summary key -> (heading, digits)
    "first_brake_s": ("first brake [s]", 1), "reaccel_s": ("re-acceleration [s]", 1),
    "min_gap_m": ("least gap [m]", 2), "min_ttc_s": ("least TTC [s]", 2),
    "max_decel_mps2": ("peak deceleration [m/s²]", 2), "max_abs_accel_mps2": ("peak |a| [m/s²]", 2),
    "max_jerk_mps3": ("peak jerk [m/s³]", 1), "alpha_t_rmse_vs_oracle": ("alpha_T RMSE vs oracle", 4),
    "alpha_t_max_error_vs_oracle": ("alpha_T max error", 4),
    "knowledge_age_mean_s": ("knowledge age mean [s]", 3), "knowledge_age_max_s": ("knowledge age max [s]", 3),
    "time_degraded_s": ("time degraded [s]", 1), "arrived_s": ("arrived [s]", 1), "teleported": ("teleported", 0),
}
PROVENANCE_KEYS = ("version", "commit", "dirty", "sumo", "zenoh", "numpy", "simpy", "python", "platform", "command")
INDEX_METRICS = {"collisions": 0, "min_gap_m": 2, "network.pdr": 3, "vehicles.v5.first_brake_s": 1}
"""Metric columns of a sweep's index.html (when runs.parquet has them) -> digits."""


def _e(value) -> str:
    return html.escape(str(value))


def num(value, digits: int = 3) -> str:
    """A number for a table: ``digits`` decimals (integers as they are), ``–`` for None/NaN."""
    if value is None or isinstance(value, float) and value != value:
        return "–"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return str(value)
    return str(value) if isinstance(value, int) else f"{value:.{digits}f}"


def _table(header: list[str] | None, rows: list[list], numeric: bool = True) -> str:
    """An HTML table (no header row for None); cells are pre-escaped HTML, right-aligned after the
    first column if ``numeric``."""
    head = "" if header is None else "<thead><tr>" + "".join(f"<th>{h}</th>" for h in header) + "</tr></thead>"
    body = "".join("<tr>" + "".join(
        f'<td class="num">{c}</td>' if numeric and j else f"<td>{c}</td>" for j, c in enumerate(r)) + "</tr>"
        for r in rows)
    return f"<table>{head}<tbody>{body}</tbody></table>"


def _key(name: str) -> str:
    """A dotted key as code that may wrap after its dots."""
    return "<code>" + "<wbr>.".join(_e(part) for part in name.split(".")) + "</code>"


def _value(value) -> str:
    """A parameter value as short as it reads (0.05, 5, true)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    return f"{value:g}" if isinstance(value, float) else num(value)


def embedded_image(path: Path, alt: str) -> str:
    """``<img>`` holding the PNG at ``path`` as a data URL."""
    data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
    return f'<img src="data:image/png;base64,{data}" alt="{_e(alt)}">'


def page(title: str, body: str) -> str:
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            f'<meta name="viewport" content="width=device-width, initial-scale=1">'
            f"<title>{_e(title)}</title><style>{STYLE}</style></head>\n<body>\n{body}\n</body></html>\n")


def _write(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file (a reader never sees half a page)."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)
    return path


# --- run ------------------------------------------------------------------------------------

def budget_drop_share(network: dict) -> float | None:
    """Share of the deliveries the delay budget dropped: budget drops / (deliveries + budget drops)."""
    dropped, delivered = network.get("budget_violations"), network.get("delivered")
    if not isinstance(dropped, int) or not isinstance(delivered, int) or dropped + delivered == 0:
        return None
    return dropped / (dropped + delivered)


def _status(folder: Path, summary: dict) -> tuple[str, str | None]:
    """(status word, error); ``crashed`` for a running summary whose process is gone."""
    if not summary:
        return "unknown", "no readable summary.json in this folder"
    try:
        word = results.status(folder).status
    except results.ResultsError as err:
        return "unknown", str(err)
    return word, summary.get("error")


def _key_figures(summary: dict) -> str:
    net = summary.get("network") or {}
    events = summary.get("collision_events") or []
    collided = ", ".join(f"{_e(e.get('collider'))}→{_e(e.get('victim'))} at {num(e.get('t_s'), 1)} s"
                         for e in events[:10] if isinstance(e, dict))
    share = budget_drop_share(net)
    vehicles = summary.get("vehicles") or {}
    rows = [
        ["collisions", _e(num(summary.get("collisions"), 0)) + (f" ({collided})" if collided else "")],
        ["least gap", f"{num(summary.get('min_gap_m'), 2)} m"],
        ["PDR (all vehicle pairs)", num(net.get("pdr"), 3)],
        ["dropped by the delay budget", "–" if share is None else
         f"{100 * share:.1f} % of deliveries ({net.get('budget_violations')})"],
        ["first brake", ", ".join(f"{_e(v)} {num(x.get('first_brake_s'), 1)} s" for v, x in vehicles.items()) or "–"],
        ["simulated", f"{num(summary.get('simulated_s'), 1)} s in {summary.get('steps', '–')} steps, "
                      f"{num(summary.get('wall_time_s'), 1)} s wall time"],
    ]
    return _table(None, rows, numeric=False)


def _vehicle_table(summary: dict) -> str:
    vehicles = summary.get("vehicles") or {}
    if not vehicles:
        return "<p>No per-vehicle figures in summary.json.</p>"
    keys = [k for k in VEHICLE_COLUMNS if any(k in x for x in vehicles.values())]
    rows = []
    for vid, x in vehicles.items():
        modes = x.get("time_in_mode_s") or {}
        in_modes = ", ".join(f"{q} {t:.1f}" for q, t in modes.items() if isinstance(t, (int, float)) and t > 0)
        rows.append([_e(vid)] + [_e(num(x.get(k), VEHICLE_COLUMNS[k][1])) for k in keys] + [_e(in_modes or "–")])
    return _table(["vehicle"] + [VEHICLE_COLUMNS[k][0] for k in keys] + ["time in mode [s]"], rows)


def _flat(prefix: str, value, out: list) -> None:
    if isinstance(value, dict):
        for k, v in value.items():
            _flat(f"{prefix}.{k}" if prefix else k, v, out)
    else:
        out.append((prefix, value))


def _network_table(summary: dict) -> str:
    rows: list = []
    _flat("", summary.get("network") or {}, rows)
    if not rows:
        return "<p>No network figures in summary.json.</p>"
    return _table(["network", "value"], [[_key(k), _e(num(v, 4))] for k, v in rows])


def _provenance(summary: dict) -> str:
    prov = summary.get("provenance")
    if not isinstance(prov, dict) or not prov:
        return "<p>summary.json holds no provenance.</p>"
    keys = [k for k in PROVENANCE_KEYS if k in prov] + [k for k in prov if k not in PROVENANCE_KEYS]
    value = lambda v: " ".join(map(str, v)) if isinstance(v, list) else v  # noqa: E731
    return _table(None, [[_e(k), f"<code>{_e(value(prov[k]))}</code>"] for k in keys], numeric=False)


def _warnings(sentences) -> str:
    if not sentences:
        return "<p>None.</p>"
    return '<ul class="warnings">' + "".join(f"<li>{_e(s)}</li>" for s in sentences) + "</ul>"


def _in_sweep(folder: Path) -> bool:
    """Whether run ``folder`` is a sweep's ``SWEEP/runs/<run_id>``."""
    runs = folder.resolve().parent
    return runs.name == "runs" and is_sweep(runs.parent)


def write_run_report(folder: Path, figures: list[Path] | None = None) -> Path:
    """Write ``folder/report.html``; ``figures`` are the PNGs to embed, by default drawn now with
    ``cosim.plots.run.plot_run`` (none if the folder has no vehicle rows, which the page says)."""
    from cosim.plots.run import plot_run

    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"report: {folder} is not a folder")
    summary = results.read_summary(folder) if (folder / "summary.json").is_file() else {}
    why_none = None
    if figures is None:
        try:
            figures = plot_run(folder)
        except ValueError as err:
            figures, why_none = [], str(err)
    word, error = _status(folder, summary)
    name = summary.get("scenario") or folder.name
    parts = [f"<h1>Run {_e(name)}</h1>",
             f'<p class="meta">{_e(folder.resolve())} · seed {_e(summary.get("seed", "–"))} · transport '
             f'{_e(summary.get("transport", "–"))}' + (f' · started {_e(summary["started_at"])}'
                                                       if summary.get("started_at") else "") + "</p>",
             f'<p><span class="status {_e(word)}">{_e(word)}</span></p>']
    if _in_sweep(folder):
        parts.append('<p><a href="../../index.html">all runs of this sweep</a></p>')
    if error:
        parts.append(f'<p class="error">Error: {_e(error)}</p>')
    parts += ["<h2>Key figures</h2>", _key_figures(summary), _vehicle_table(summary),
              "<h2>Warnings</h2>", _warnings(summary.get("warnings")),
              "<h2>Provenance</h2>", _provenance(summary),
              "<h2>Figures</h2>"]
    if not figures:
        parts.append(f"<p>No figures: {_e(why_none or 'none drawn')}.</p>")
    for path in figures:
        caption = CAPTIONS.get(Path(path).stem, "")
        parts.append(f"<figure>{embedded_image(path, Path(path).stem)}<figcaption>{_e(caption)}</figcaption></figure>")
    parts += ["<h2>Network figures of summary.json</h2>", _network_table(summary)]
    config = folder / "config.toml"
    if config.is_file():
        parts.append(f"<details><summary>config.toml (the resolved scenario)</summary><pre>"
                     f"{_e(config.read_text(errors='replace'))}</pre></details>")
    return _write(folder / "report.html", page(f"{name}: {word}", "\n".join(parts)))


# --- sweep ----------------------------------------------------------------------------------

def is_sweep(folder: Path) -> bool:
    return (Path(folder) / "runs.parquet").is_file()


def _rows(folder: Path) -> list[dict]:
    path = Path(folder) / "runs.parquet"
    if not path.is_file():
        raise ValueError(f"{folder}: no runs.parquet; not a sweep folder")
    return pq.read_table(path).to_pylist()


def sweep_run(folder: Path, index: int) -> Path:
    """The folder of the run whose ``index`` column in ``folder/runs.parquet`` is ``index``."""
    rows = _rows(folder)
    if rows and "index" not in rows[0]:
        raise ValueError(f"{folder}/runs.parquet has no index column; name the run's folder "
                         f"{folder}/runs/<run_id> instead")
    for r in rows:
        if r.get("index") == index:
            return Path(folder) / "runs" / r["run_id"]
    known = sorted(r["index"] for r in rows if r.get("index") is not None)
    span = f"{known[0]}..{known[-1]}" if known else "none"
    raise ValueError(f"--run {index}: no run with that index in {folder}/runs.parquet (indices: {span})")


def parameters(rows: list[dict]) -> list[str]:
    """The parameter columns (between ``seed`` and ``error`` in runs.parquet) whose value differs
    between runs."""
    if not rows:
        return []
    names = list(rows[0])
    if "seed" not in names or "error" not in names:
        return []
    span = names[names.index("seed") + 1:names.index("error")]
    return [k for k in span if k != "index" and len({json.dumps(r.get(k)) for r in rows}) > 1]


def _run_warnings(row: dict, folder: Path) -> list[str]:
    """A run's warnings: the runs.parquet column (JSON text of a list), else its summary.json."""
    value = row.get("warnings")
    if isinstance(value, str):
        try:
            value = json.loads(value)
        except ValueError:
            value = [value]
    if value is None:
        try:
            value = results.read_summary(folder).get("warnings")
        except results.ResultsError:
            value = None
    return [str(v) for v in value] if isinstance(value, list) else []


def write_sweep_index(folder: Path) -> Path:
    """Write ``folder/index.html``: one row per run of ``folder/runs.parquet`` with its index, varied
    parameters, status, key metrics and warnings, linking the run's report.html (where it is not
    written yet, the command that writes it)."""
    folder = Path(folder)
    rows = _rows(folder)
    varied = parameters(rows)
    metrics = [m for m in INDEX_METRICS if rows and m in rows[0]]
    has_index = bool(rows) and "index" in rows[0]
    body = []
    for r in rows:
        run = folder / "runs" / str(r["run_id"])
        if (run / "report.html").is_file():
            link = f'<a href="runs/{_e(r["run_id"])}/report.html">report</a>'
        else:
            which = f"--run {r['index']}" if has_index and r.get("index") is not None else ""
            target = folder if which else run
            link = f'<code class="small">cosim report {_e(target)} {_e(which)}</code>'
        warns = _run_warnings(r, run)
        body.append(([_e(num(r.get("index"), 0))] if has_index else []) +
                    [f"<code>{_e(r['run_id'])}</code>", _e(r.get("sweep", "")),
                     f'<span class="status {_e(r["status"])}">{_e(r["status"])}</span>', _e(num(r.get("seed"), 0))] +
                    [_e(_value(r.get(k))) for k in varied] + [_e(num(r.get(m), INDEX_METRICS[m])) for m in metrics] +
                    [_e("; ".join(warns)) if warns else "", _e(r.get("error") or ""), link])
    header = (["index"] if has_index else []) + ["run_id", "sweep", "status", "seed"] + \
        [_key(k) for k in varied] + [_key(m) for m in metrics] + \
        ["warnings", "error", "report"]
    failed = sum(1 for r in rows if r["status"] != "ok")
    parts = [f"<h1>Runs of {_e(folder.resolve().name)}</h1>",
             f'<p class="meta">{len(rows)} runs, {failed} not ok; table <code>runs.parquet</code>, '
             f"each run in <code>runs/&lt;run_id&gt;/</code>.</p>"]
    if (folder / "report.html").is_file():
        parts.append('<p><a href="report.html">the study report</a></p>')
    parts.append(_table(header, body, numeric=False))
    return _write(folder / "index.html", page(f"{folder.resolve().name}: runs", "\n".join(parts)))


# --- study (Markdown) -----------------------------------------------------------------------

_IMAGE = re.compile(r"^!\[([^\]]*)\]\(([^)]+)\)$")


def _inline(text: str) -> str:
    """Escape, then ``**bold**`` and ```code```."""
    out = _e(text)
    out = re.sub(r"`([^`]+)`", r"<code>\1</code>", out)
    return re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", out)


def markdown_html(text: str, folder: Path) -> str:
    """The Markdown of the studies' reports as HTML: headings, paragraphs, ``- `` lists, pipe tables,
    ``**bold**``, ```code``` and image lines ``![alt](file.png)``, embedded from ``folder``."""
    blocks, para, items, table = [], [], [], []

    def flush():
        if para:
            blocks.append(f"<p>{_inline(' '.join(para))}</p>")
        if items:
            blocks.append("<ul>" + "".join(f"<li>{_inline(i)}</li>" for i in items) + "</ul>")
        if table:
            cells = [[c.strip() for c in line.strip().strip("|").split("|")] for line in table]
            body = [r for r in cells[1:] if not all(set(c) <= set("-: ") for c in r)]
            blocks.append(_table([_inline(c) for c in cells[0]], [[_inline(c) for c in r] for r in body]))
        para.clear(), items.clear(), table.clear()

    for line in text.splitlines():
        stripped = line.strip()
        image = _IMAGE.match(stripped)
        if not stripped:
            flush()
        elif stripped.startswith("#"):
            flush()
            level = min(len(stripped) - len(stripped.lstrip("#")), 4)
            blocks.append(f"<h{level}>{_inline(stripped[level:].strip())}</h{level}>")
        elif image:
            flush()
            path = folder / image.group(2)
            blocks.append(f"<figure>{embedded_image(path, image.group(1))}</figure>" if path.is_file()
                          else f'<p class="error">missing figure {_e(image.group(2))}</p>')
        elif stripped.startswith("|"):
            if para or items:
                flush()
            table.append(stripped)
        elif stripped.startswith("- "):
            if para or table:
                flush()
            items.append(stripped[2:])
        else:
            if table:
                flush()
            para.append(stripped)
    flush()
    return "\n".join(blocks)


def _study_header(folder: Path, rows: list[dict]) -> str:
    """Runs by status, the code versions that made them and the warnings they gave."""
    by_status: dict[str, int] = {}
    for r in rows:
        by_status[r["status"]] = by_status.get(r["status"], 0) + 1
    parts = ["<p>" + ", ".join(f'<span class="status {_e(s)}">{n} {_e(s)}</span>' for s, n in by_status.items())
             + ' · <a href="index.html">every run</a></p>']
    prov = [k for k in (rows[0] if rows else {}) if k.startswith("provenance.")]
    if prov:
        parts.append(_table(["provenance", "values over the runs"],
                            [[_key(k), _e(", ".join(sorted({str(r.get(k)) for r in rows})))]
                             for k in prov], numeric=False))
    counts: dict[str, int] = {}
    for r in rows:
        for w in _run_warnings(r, folder / "runs" / str(r["run_id"])):
            counts[w] = counts.get(w, 0) + 1
    parts += ["<h2>Warnings of the runs</h2>",
              '<ul class="warnings">' + "".join(f"<li>{_e(w)} ({n} runs)</li>" for w, n in counts.items()) + "</ul>"
              if counts else "<p>None.</p>"]
    return "\n".join(parts)


def write_study_report(folder: Path) -> Path:
    """Write ``folder/report.html`` from the study's ``folder/report.md`` and ``runs.parquet``
    (figures embedded), and the sweep's ``index.html``."""
    folder = Path(folder)
    source = folder / "report.md"
    if not source.is_file():
        raise ValueError(f"{folder}: no report.md; run the study (cosim study NAME --out {folder})")
    text = source.read_text(encoding="utf-8")
    title = next((line[2:].strip() for line in text.splitlines() if line.startswith("# ")), folder.name)
    rows = _rows(folder) if is_sweep(folder) else []
    lines = text.splitlines()
    first = next((i for i, line in enumerate(lines) if line.startswith("# ")), -1)
    body = _study_header(folder, rows) + "\n" + markdown_html("\n".join(lines[first + 1:]), folder)
    path = _write(folder / "report.html", page(title, f"<h1>{_e(title)}</h1>\n{body}"))
    if rows:
        write_sweep_index(folder)
    return path
