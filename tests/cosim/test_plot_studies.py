"""The studies' figures draw on thin and partly failed grids (one point, one variant, missing
metrics), from rows as runs.parquet holds them."""
import matplotlib.image as mpimg

from experiments.studies import delay_sweep, load, paper, relay_topology
from tests.cosim.test_plot_run import platoon_rows, write_run

DELAY, LOSS = delay_sweep.DELAY, delay_sweep.LOSS


def _drawn(path) -> None:
    image = mpimg.imread(path)
    assert image.shape[1] > 600 and image[..., :3].std() > 0.05, path


def _row(run_id, sweep, **values):
    return {"run_id": run_id, "sweep": sweep, "status": "ok", "seed": 1, **values}


def test_delay_sweep_figures_on_a_one_point_grid_with_a_failed_run_and_one_variant(tmp_path):
    rows = [_row("a", "fixed", **{DELAY: 0.2, LOSS: 0.5, "vehicles.v5.alpha_t_rmse_vs_oracle": 0.01,
                                 "vehicles.v5.first_brake_s": 52.6, "min_gap_m": 39.2, "min_ttc_s": None}),
            {**_row("b", "fixed", **{DELAY: 0.2, LOSS: 0.9}), "status": "failed"},
            _row("c", "emergency", **{DELAY: 0.0, LOSS: 0.0, "automaton.emergency": "stopping",
                                     "min_gap_m": 2.5, "collisions": 0, "min_ttc_s": 1.3})]
    write_run(tmp_path / "runs" / "c", None)
    for name in (delay_sweep._heatmaps(tmp_path, rows, "fixed"), delay_sweep._lines(tmp_path, rows)):
        _drawn(tmp_path / name)
    assert delay_sweep._heatmaps(tmp_path, rows, "random") is None
    name, lines, table = delay_sweep._emergency(tmp_path, rows)
    _drawn(tmp_path / name)
    assert lines == ["- paper: no successful runs",
                     '- `automaton.emergency = "stopping"`: collisions in **0 of 1** runs; least gap 2.50 m']
    assert "| stopping | 0 | 0 | 1 | 0.0 | 2.50 | 1.30 |" in table


def test_paper_study_figures_from_two_runs_and_one_gamma(tmp_path):
    for run_id in ("on", "off"):
        write_run(tmp_path / "runs" / run_id, platoon_rows(5, 30), None)
    names = paper._portrait_figures(tmp_path, tmp_path / "runs" / "on", tmp_path / "runs" / "off")
    assert names == ["separations.png", "speeds.png", "phase.png"]
    names.append(paper._gamma_figure(tmp_path, [_row("g", "gamma", **{"vdt.gamma": 4.0,
                                                                      "vehicles.v5.first_brake_s": 52.6,
                                                                      "vehicles.v5.reaccel_s": None})]))
    for name in names:
        _drawn(tmp_path / name)


def test_relay_and_load_figures_on_one_point(tmp_path):
    tail = relay_topology.TAIL
    relay = [_row("r", "disk", **{relay_topology.SPACING: 500.0, relay_topology.RANGE: 750.0,
                                  relay_topology.MODEL: "disk", relay_topology.POLICY: "distance",
                                  relay_topology.N: 5, f"{tail}.delivered_ratio": 1.0, f"{tail}.hops_max": 4,
                                  f"{tail}.delay_ms.p95": None})]
    _drawn(tmp_path / relay_topology._figure(tmp_path, relay))
    rows = [_row("l", "load", **{load.N: 10, load.RATE: 10.0, load.SIZE: 300, "network.busy_ratio_mean": 0.05,
                                 "network.pdr": None, "alpha_rmse_mean": 0.003})]
    _drawn(tmp_path / load._figure(tmp_path, rows))
