"""Heatmap cells on numeric axes with contrasting text, and plain-number log axes."""
import matplotlib.pyplot as plt
import numpy as np

from cosim.plots.cells import edges, heatmap, text_colour
from cosim.plots.style import plain_log_axis


def test_text_is_black_on_light_cells_and_white_on_dark_ones():
    viridis = plt.get_cmap("viridis")
    assert text_colour(viridis(1.0)) == "black"  # yellow
    assert text_colour(viridis(0.0)) == "white"  # dark purple
    assert text_colour("#ffffff") == "black" and text_colour("#000000") == "white"


def test_cell_edges_are_midpoints_with_the_outer_cells_mirrored():
    assert edges([0.0, 50.0, 200.0]).tolist() == [-25.0, 25.0, 125.0, 275.0]
    assert edges([3.0]).tolist() == [2.5, 3.5]


def test_heatmap_puts_cells_on_the_swept_values_of_a_square_root_delay_axis():
    delays_ms, losses = [0.0, 50.0, 200.0, 1000.0], [0.0, 0.5, 0.9]
    values = np.arange(12, dtype=float).reshape(4, 3)
    values[1, 1] = np.nan
    fig, ax = plt.subplots()
    mesh = heatmap(ax, losses, delays_ms, values, spec=".0f", sqrt_y=True, cmap="viridis")
    fig.canvas.draw()
    assert ax.get_yscale() == "function"
    assert [t.get_text() for t in ax.get_yticklabels()] == ["0", "50", "200", "1000"]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["0", "0.5", "0.9"]
    cells = {(t.get_position(), t.get_text()): t.get_color() for t in ax.texts}
    assert cells[((0.9, 1000.0), "11")] == "black" and cells[((0.0, 0.0), "0")] == "white"
    assert cells[((0.5, 50.0), "–")] == "black"  # a cell without a value
    assert mesh.get_array().mask.sum() == 1
    plt.close(fig)


def test_log_axes_are_labelled_with_plain_numbers():
    fig, ax = plt.subplots()
    ax.plot([1.0, 2.0, 8.0, 16.0], [1.0, 2.0, 3.0, 4.0])
    ax.set_xscale("log")
    plain_log_axis(ax.xaxis, [1.0, 2.0, 8.0, 16.0])
    fig.canvas.draw()
    assert [t.get_text() for t in ax.get_xticklabels()] == ["1", "2", "8", "16"]
    plt.close(fig)
