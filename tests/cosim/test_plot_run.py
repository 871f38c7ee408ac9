"""The mode timeline's run-length segments."""
import numpy as np

from cosim.plots.run import _mode_runs


def test_mode_runs_tile_the_timeline_with_one_segment_per_run():
    t = np.arange(8) * 0.1
    mode = np.array([1, 1, 3, 3, 3, 1, 5, 5])
    runs = {m: (list(np.round(s, 9)), list(np.round(w, 9))) for m, s, w in _mode_runs(t, mode)}
    assert runs == {1: ([0.0, 0.5], [0.2, 0.1]), 3: ([0.2], [0.3]), 5: ([0.6], [0.2])}
