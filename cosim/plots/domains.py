"""The paper's Figure 2: the domains q1..q6 in the (x2, x1) plane at a fixed leader speed."""
from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import ListedColormap
from matplotlib.patches import Patch

from vehicles import AutomatonParams, classify, thresholds

# colours of the paper's caption: q1 blue, q2 green, q3 yellow, q4 cyan, q5 red, q6 grey
MODE_COLOURS = ["#1f5fd6", "#2ca02c", "#f2d024", "#17d4d4", "#d62728", "#9a9a9a"]
MODE_NAMES = ["q1 free driving", "q2 following I", "q3 following II", "q4 closing in",
              "q5 danger", "q6 unsafe"]


def plot_domains(out: Path, params: AutomatonParams, v_lead_mps: float = 18.0,
                 alpha_t: float = 1.0, x1_max_m: float = 320.0, resolution: int = 800) -> Path:
    """Draw the domains at leader speed ``v_lead_mps`` (x2 from v_lead - v_max to v_lead)."""
    if not 0.0 <= v_lead_mps <= params.v_max:
        raise ValueError(f"v_lead = {v_lead_mps!r} violates 0 <= v_lead <= v_max = {params.v_max:g}")
    if not alpha_t > 0.0:
        raise ValueError(f"alpha_t = {alpha_t!r} violates alpha_t > 0")
    if not x1_max_m > params.s_n:
        raise ValueError(f"x1_max = {x1_max_m!r} violates x1_max > s_n = {params.s_n:g}")
    x2 = np.linspace(v_lead_mps - params.v_max, v_lead_mps, resolution)
    x1 = np.linspace(0.0, x1_max_m, resolution)
    grid_x2, grid_x1 = np.meshgrid(x2, x1)
    modes = classify(grid_x1, grid_x2, v_lead_mps, params, alpha_t)
    fig, ax = plt.subplots(figsize=(8, 6), dpi=120)
    ax.imshow(modes, origin="lower", aspect="auto", interpolation="nearest",
              extent=(x2[0], x2[-1], x1[0], x1[-1]), cmap=ListedColormap(MODE_COLOURS),
              vmin=0.5, vmax=6.5)
    t = thresholds(np.zeros_like(x2), x2, v_lead_mps, params, alpha_t)
    for name, curve, style in [("ΔE", t.E, "-"), ("ΔR", t.R, "--"), ("ΔS", t.S, "-."),
                               ("ΔD", t.D, ":"), ("ΔC", t.C, (0, (5, 1, 1, 1)))]:
        ax.plot(x2, np.minimum(curve, x1_max_m), color="black", lw=1.0, ls=style, label=name)
    handles = [Patch(color=c, label=n) for c, n in zip(MODE_COLOURS, MODE_NAMES)]
    lines = ax.get_legend_handles_labels()[0]
    ax.legend(handles=handles + lines, loc="upper right", fontsize=8, framealpha=0.9)
    ax.set_xlabel("x2 = v_n − v_{n+1}  [m/s]")
    ax.set_ylabel("x1 = p_n − p_{n+1}  [m]")
    ax.set_title(f"Domains of q1..q6 at v_n = {v_lead_mps:g} m/s "
                 f"(alpha_T = {alpha_t:g}, Delta E: {params.emergency})")
    ax.set_ylim(0, x1_max_m)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
