"""The figures of a run folder: every figure draws on the edge cases (one vehicle, no messages, a
failed run with few rows in the parts layout, all-null columns, trace level "summary", many
vehicles), the network panel draws the aoi and channel tables when they are there, and the
helpers (segments, moving mean, link delivery) compute what they say."""
import json

import matplotlib.image as mpimg
import matplotlib.pyplot as plt
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from cosim.cli import main
from cosim.plots.data import load_run
from cosim.plots.network import draw_aoi, draw_busy, draw_delay, draw_link_delivery, link_delivery
from cosim.plots.run import FIGURES, draw_gaps, moving_mean, plot_run, segments
from cosim.plots.style import vehicle_colours

VEHICLE_TYPES = {"t_s": pa.float64(), "vehicle": pa.string(), "x_m": pa.float64(), "v_mps": pa.float64(),
                 "a_mps2": pa.float64(), "u_mps2": pa.float64(), "gap_m": pa.float64(),
                 "rel_speed_mps": pa.float64(), "mode": pa.int8(), "alpha_t": pa.float64(),
                 "alpha_t_oracle": pa.float64(), "v_n": pa.float64(), "n_ahead": pa.int32(),
                 "knowledge_age_s": pa.float64(), "guarded": pa.bool_(), "deliveries": pa.int32(),
                 "accepted": pa.int32(), "controller": pa.string(), "degraded": pa.bool_()}
MESSAGE_TYPES = {"kind": pa.string(), "time_s": pa.float64(), "node": pa.int64(), "vehicle": pa.string(),
                 "source": pa.int64(), "source_vehicle": pa.string(), "delay_s": pa.float64()}
CONFIG = '[automaton]\nlength = 5.0\nmin_gap = 2.5\n[trace]\nlevel = "events"\n'


def platoon_rows(n: int, steps: int, step_s: float = 0.1, **columns) -> dict:
    """Vehicle rows of an n-vehicle platoon: 30 m gaps, a speed wave, the automaton in q3; any
    column given in ``columns`` replaces the made-up one (a list per row, or one value)."""
    t = np.repeat(np.arange(steps) * step_s, n)
    place = np.tile(np.arange(n), steps)
    v = 20.0 + np.sin(0.3 * t - place)
    rows = {"t_s": t, "vehicle": [f"v{k + 1}" for k in place], "x_m": 1000.0 - 35.0 * place + 20.0 * t,
            "v_mps": v, "a_mps2": 0.3 * np.cos(0.3 * t - place), "u_mps2": np.where(place % 2, 3.0, -0.5),
            "gap_m": np.where(place == 0, None, 30.0 - t), "rel_speed_mps": np.where(place == 0, None, -0.5),
            "mode": np.where(place == 0, 1, 3), "alpha_t": 1.0 + 0.1 * np.sin(t), "alpha_t_oracle": 1.0 + 0.1 * np.sin(t + 0.1),
            "v_n": np.zeros(t.size), "n_ahead": place, "knowledge_age_s": np.full(t.size, 0.05),
            "guarded": np.zeros(t.size, bool), "deliveries": np.ones(t.size, int), "accepted": np.ones(t.size, int),
            "controller": ["automaton"] * t.size, "degraded": [None] * t.size}
    for name, value in columns.items():
        rows[name] = value if isinstance(value, (list, np.ndarray)) else [value] * t.size
    return rows


def beacons(ids: list[str], steps: int, step_s: float = 0.1, lost: tuple = ()) -> dict:
    """Message rows: every vehicle generates one WSM a step, every other vehicle gets it 1-9 ms
    later, except the (source, receiver) links in ``lost``, which get none."""
    rows = {k: [] for k in MESSAGE_TYPES}
    for k in range(steps):
        for i, src in enumerate(ids):
            events = [("generated", i, src, None)] + [("delivered", j, rcv, 0.001 * (1 + (k + j) % 9))
                                                      for j, rcv in enumerate(ids) if rcv != src and (src, rcv) not in lost]
            for kind, node, vehicle, delay in events:
                for name, value in zip(MESSAGE_TYPES, (kind, k * step_s, node, vehicle, i, src, delay)):
                    rows[name].append(value)
    return rows


def _table(rows: dict, types: dict) -> pa.Table:
    return pa.table({k: pa.array(list(v), types.get(k)) for k, v in rows.items()})


def write_run(folder, vehicles: dict | None, messages: dict | None = None, summary: dict | None = None,
              aoi: pa.Table | None = None, channel: pa.Table | None = None, parts: bool = False,
              config: str = CONFIG):
    """A results folder as the recorder leaves it: config.toml, summary.json, and the traces as
    NAME.parquet or (``parts``) NAME.parts/part-000000.parquet."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "config.toml").write_text(config)
    (folder / "summary.json").write_text(json.dumps({"status": "ok", "scenario": "synthetic", **(summary or {})}))
    tables = {"vehicles": None if vehicles is None else _table(vehicles, VEHICLE_TYPES),
              "messages": None if messages is None else _table(messages, MESSAGE_TYPES), "aoi": aoi, "channel": channel}
    for name, table in tables.items():
        if table is None:
            continue
        if parts:
            (folder / f"{name}.parts").mkdir()
            pq.write_table(table, folder / f"{name}.parts" / "part-000000.parquet")
        else:
            pq.write_table(table, folder / f"{name}.parquet")
    return folder


def aoi_table(ids: list[str], steps: int, step_s: float = 0.1) -> pa.Table:
    """AoI of every source at every other vehicle: a 0.1 s saw tooth, none before t = 0.2 s."""
    rows = [(k * step_s, v, s, None if k < 2 else 0.01 + (k % 3) * 0.04)
            for k in range(steps) for v in ids for s in ids if v != s]
    t, vehicle, source, age = zip(*rows)
    return pa.table({"t_s": pa.array(t, pa.float64()), "vehicle": pa.array(vehicle), "source": pa.array(source),
                     "aoi_s": pa.array(age, pa.float64())})


def channel_table(ids: list[str], seconds: int) -> pa.Table:
    rows = [(float(s), n, v, 0.1 + 0.01 * n + 0.001 * s) for s in range(seconds) for n, v in enumerate(ids)]
    t, node, vehicle, busy = zip(*rows)
    return pa.table({"t_s": pa.array(t, pa.float64()), "node": pa.array(node, pa.int64()),
                     "vehicle": pa.array(vehicle), "busy_ratio": pa.array(busy, pa.float64())})


IDS = ["v1", "v2", "v3", "v4", "v5"]


def _cases():
    """name -> (vehicle rows, message rows, summary, extra write_run arguments)."""
    null = [None] * (5 * 40)
    return {
        "platoon with aoi and channel": (platoon_rows(5, 40), beacons(IDS, 40, lost=(("v5", "v1"),)),
                                         {"collision_events": [{"t_s": 2.0, "collider": "v3", "victim": "v2",
                                                                "kind": "collision"}]},
                                         {"aoi": aoi_table(IDS, 40), "channel": channel_table(IDS, 4)}),
        "one vehicle": (platoon_rows(1, 30), beacons(["v1"], 30), {}, {}),
        "no messages": (platoon_rows(5, 30), None, {}, {}),
        "failed run, two rows each, parts layout": (platoon_rows(5, 2), beacons(IDS, 2),
                                                     {"status": "failed", "error": "agent v3 lost"}, {"parts": True}),
        "all-null columns (ACC and CACC rows)": (
            platoon_rows(5, 40, gap_m=null, rel_speed_mps=null, mode=null, alpha_t=null, alpha_t_oracle=null,
                         v_n=null, n_ahead=null, knowledge_age_s=null, guarded=null,
                         controller=(["acc", "cacc", "cacc", "cacc", "cacc"] * 40),
                         degraded=[None, False, True, False, None] * 40),
            beacons(IDS, 40), {}, {}),
        "trace level summary: no message rows": (platoon_rows(5, 30), {k: [] for k in MESSAGE_TYPES},
                                                 {"network": {"pdr": 0.97}},
                                                 {"config": CONFIG.replace('"events"', '"summary"')}),
        "12 vehicles": (platoon_rows(12, 20), beacons([f"v{k + 1}" for k in range(12)], 3), {},
                        {"channel": channel_table([f"v{k + 1}" for k in range(12)], 2)}),
    }


@pytest.mark.parametrize("case", list(_cases()))
def test_every_figure_draws_on_the_edge_cases(tmp_path, case):
    vehicles, messages, summary, extra = _cases()[case]
    folder = write_run(tmp_path / "run", vehicles, messages, summary, **extra)
    paths = plot_run(folder)
    assert [p.name for p in paths] == [f"{name}.png" for name in FIGURES]
    for path in paths:
        image = mpimg.imread(path)
        assert image.shape[0] > 250 and image.shape[1] > 600, path
        assert image[..., :3].std() > 0.05, f"{path.name} is blank"


def test_a_folder_without_vehicle_rows_is_a_clear_error(tmp_path):
    folder = write_run(tmp_path / "run", None)
    with pytest.raises(ValueError, match="no vehicle rows"):
        plot_run(folder)


def test_segments_tile_the_timeline_with_one_run_per_value_and_skip_nulls():
    t = np.arange(9) * 0.1
    mode = np.array([1, 1, 3, 3, 3, 1, np.nan, 5, 5])
    runs = {m: (list(np.round(s, 9)), list(np.round(w, 9))) for m, s, w in segments(t, mode)}
    assert runs == {1.0: ([0.0, 0.5], [0.2, 0.1]), 3.0: ([0.2], [0.3]), 5.0: ([0.7], [0.2])}
    names = np.array(["acc", "acc", None, "cacc"], dtype=object)
    assert [(v, list(np.round(w, 9))) for v, _, w in segments(t[:4], names)] == [("acc", [0.2]), ("cacc", [0.1])]


def test_moving_mean_is_the_plain_window_mean_and_skips_nan():
    x = np.array([0.0, 3.0, 0.0, 3.0, np.nan, 3.0, 0.0])
    m = moving_mean(x, 3)
    assert m[1] == pytest.approx(1.0) and m[2] == pytest.approx(2.0)
    assert m[4] == pytest.approx(3.0)  # its window holds 3.0, NaN, 3.0
    assert np.isnan(moving_mean(np.array([np.nan, np.nan]), 3)).all()


def test_link_delivery_is_delivered_over_generated_per_source(tmp_path):
    ids = ["v1", "v2", "v3"]
    folder = write_run(tmp_path / "run", platoon_rows(3, 10), beacons(ids, 10, lost=(("v1", "v3"),)))
    sources, receivers, ratio = link_delivery(load_run(folder))
    assert sources == ids and receivers == ids
    assert ratio[0, 1] == 1.0 and ratio[0, 2] == 0.0 and ratio[2, 0] == 1.0
    assert np.isnan(np.diag(ratio)).all()


def test_network_panels_draw_the_aoi_and_channel_tables_and_say_when_they_are_absent(tmp_path):
    folder = write_run(tmp_path / "run", platoon_rows(5, 20), beacons(IDS, 20),
                       aoi=aoi_table(IDS, 20), channel=channel_table(IDS, 2))
    run = load_run(folder)
    colours = vehicle_colours(run.ids)
    fig, axes = plt.subplots(2, 2)
    draw_aoi(axes[0, 0], run, colours)
    draw_busy(axes[0, 1], run, colours)
    draw_link_delivery(axes[1, 0], run)
    draw_delay(axes[1, 1], run)
    aoi_lines = axes[0, 0].lines
    assert len(aoi_lines) == 4 and "v1" in axes[0, 0].get_title()  # the leader's reports at v2..v5
    assert np.isnan(aoi_lines[0].get_ydata()[:2]).all()  # null: no report yet
    assert len(axes[0, 1].lines) == 5
    assert [t.get_text() for t in axes[1, 0].texts].count("1.00") == 20  # every link, both ways
    plt.close(fig)

    bare = load_run(write_run(tmp_path / "bare", platoon_rows(5, 20), None))
    fig, axes = plt.subplots(1, 3)
    draw_aoi(axes[0], bare, colours)
    draw_busy(axes[1], bare, colours)
    draw_delay(axes[2], bare)
    assert [ax.texts[0].get_text() for ax in axes] == ["no aoi table in this run", "no channel table in this run",
                                                      "no messages in this run"]
    assert not any(ax.lines for ax in axes)
    plt.close(fig)


def test_collisions_are_marked_on_the_colliders_gap(tmp_path):
    event = {"t_s": 1.0, "collider": "v3", "victim": "v2", "kind": "collision"}
    run = load_run(write_run(tmp_path / "run", platoon_rows(5, 20), None, {"collision_events": [event]}))
    fig, ax = plt.subplots()
    draw_gaps(ax, run, vehicle_colours(run.ids))
    marks = [line for line in ax.lines if line.get_marker() == "X"]
    assert len(marks) == 1 and marks[0].get_xydata().tolist() == [[1.0, 29.0]]
    assert any(t.get_text() == "v3→v2" for t in ax.texts)
    plt.close(fig)


def test_cosim_plot_resolves_a_sweep_run_by_index_and_refuses_a_bare_sweep(tmp_path, capsys):
    sweep = tmp_path / "sweep"
    for run_id in ("aaaa", "bbbb"):
        write_run(sweep / "runs" / run_id, platoon_rows(2, 10), None)
    pq.write_table(pa.table({"run_id": ["aaaa", "bbbb"], "index": [0, 1], "status": ["ok", "ok"]}),
                   sweep / "runs.parquet")
    assert main(["plot", str(sweep), "--run", "1"]) == 0
    assert (sweep / "runs" / "bbbb" / "plots" / "gaps.png").is_file()
    assert not (sweep / "runs" / "aaaa" / "plots").exists()
    assert main(["plot", str(sweep)]) == 2
    assert "sweep folder: choose a run with --run INDEX" in capsys.readouterr().err
    assert main(["plot", str(sweep), "--run", "7"]) == 2
    assert "--run 7: no run with that index" in capsys.readouterr().err
