import matplotlib.image as mpimg
import numpy as np

from cosim.cli import main
from cosim.plots.domains import MODE_COLOURS


def _rgb(hex_colour):
    return np.array([int(hex_colour[i:i + 2], 16) for i in (1, 3, 5)]) / 255


def test_cosim_plot_domains_writes_all_six_domains(tmp_path, capsys):
    out = tmp_path / "fig" / "domains.png"
    assert main(["plot", "domains", "--out", str(out)]) == 0
    img = mpimg.imread(out)[..., :3]
    for colour in MODE_COLOURS:
        share = np.mean(np.all(np.abs(img - _rgb(colour)) < 0.02, axis=-1))
        assert share > 0.005, f"domain colour {colour} covers only {share:.4f} of the figure"


def test_bad_argument_is_a_clear_error(tmp_path, capsys):
    assert main(["plot", "domains", "--v-lead", "50", "--out", str(tmp_path / "x.png")]) == 2
    assert "v_lead = 50.0 violates 0 <= v_lead <= v_max = 36" in capsys.readouterr().err
