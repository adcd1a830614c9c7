"""Evaluation plots as PNG (matplotlib, Agg backend): the paper's Figs. 5, 6 and 7.

Each function takes the evaluation dict of :mod:`learn2dance.offline.evaluation.choreography` and writes
one PNG; :func:`write_all` writes the three into a directory and returns their paths.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from learn2dance.offline.evaluation.choreography import (
    CONTROLS,
    LEVEL_NAMES,
    SCENARIO_TITLES,
    SCENARIOS,
)

LEVEL_COLOURS = ("#2b8a3e", "#74b816", "#f59f00", "#c92a2a")


def _plt():  # noqa: ANN202 - matplotlib module
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def plot_figure_piece_counts(res: dict[str, Any], out: str | Path) -> Path:
    """Fig. 5: how often each figure is performed in each piece (rows pieces, columns
    figures; the number in a cell is the count of figure instances)."""
    plt = _plt()
    fpc = res["figure_piece_counts"]
    m = np.array(fpc["counts"], float)
    figs, pieces = fpc["figures"], fpc["pieces"]
    fig, ax = plt.subplots(figsize=(max(5, 0.45 * len(figs) + 2), max(4, 0.3 * len(pieces) + 1.5)))
    im = ax.imshow(np.where(m > 0, m, np.nan), cmap="viridis", aspect="auto")
    ax.set_xticks(range(len(figs)), figs, rotation=90, fontsize=7)
    ax.set_yticks(range(len(pieces)), pieces, fontsize=7)
    ax.set_xlabel("dance figure")
    ax.set_ylabel("piece")
    ax.set_title("Fig. 5: figure instances per piece")
    if m.size <= 900:
        for (i, j), v in np.ndenumerate(m):
            if v > 0:
                ax.text(j, i, int(v), ha="center", va="center", fontsize=6, color="w")
    fig.colorbar(im, ax=ax, label="instances")
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def plot_level_matrix(res: dict[str, Any], out: str | Path) -> Path:
    """Fig. 6: assessment level of every (reference, synthesized) bar-unit pair:
    L0 same unit, L1 in G (exchangeable), L2 performed in a common piece, L3 otherwise."""
    plt = _plt()
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    m = np.array(res["level_matrix"])
    labels = res["labels"]
    n = len(labels)
    fig, ax = plt.subplots(figsize=(max(5, 0.35 * n + 2.5), max(4.5, 0.35 * n + 1.5)))
    ax.imshow(m, cmap=ListedColormap(LEVEL_COLOURS), vmin=-0.5, vmax=3.5)
    ax.set_xticks(range(n), labels, rotation=90, fontsize=7)
    ax.set_yticks(range(n), labels, fontsize=7)
    ax.set_xlabel("synthesized figure r~_t")
    ax.set_ylabel("reference figure r_t")
    ax.set_title("Fig. 6: assessment levels of figure pairs")
    ax.legend(
        handles=[
            Patch(color=c, label=n_) for c, n_ in zip(LEVEL_COLOURS, LEVEL_NAMES, strict=False)
        ],
        loc="upper left",
        bbox_to_anchor=(1.01, 1.0),
        fontsize=7,
    )
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def plot_level_fractions(res: dict[str, Any], out: str | Path) -> Path:
    """Fig. 7: fraction of bars at each assessment level per scenario (and control)."""
    plt = _plt()
    names = [k for k in SCENARIOS if res["scenarios"][k]["aps"] is not None]
    names += [k for k in CONTROLS if res["controls"][k]["aps"] is not None]
    vals = np.array([(res["scenarios"].get(k) or res["controls"][k])["levels"] for k in names])
    fig, ax = plt.subplots(figsize=(8, 4.2))
    x = np.arange(len(names))
    bottom = np.zeros(len(names))
    for lv in range(4):
        ax.bar(x, 100 * vals[:, lv], bottom=bottom, color=LEVEL_COLOURS[lv], label=LEVEL_NAMES[lv])
        bottom += 100 * vals[:, lv]
    for i, k in enumerate(names):
        aps = (res["scenarios"].get(k) or res["controls"][k])["aps"]
        ax.text(i, 101, f"APS {aps:.2f}", ha="center", va="bottom", fontsize=7)
    ax.set_xticks(
        x,
        [SCENARIO_TITLES[k].replace("control: ", "ctrl: ") for k in names],
        rotation=20,
        ha="right",
        fontsize=8,
    )
    ax.set_ylabel("% of bars")
    ax.set_ylim(0, 110)
    ax.axvline(len([k for k in names if k in SCENARIOS]) - 0.5, color="k", lw=0.8, ls="--")
    ax.set_title("Fig. 7: assessment levels per synthesis scenario")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7)
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def write_all(res: dict[str, Any], out_dir: str | Path) -> list[Path]:
    """Write fig5_figure_piece_counts.png, fig6_level_matrix.png, fig7_level_fractions.png."""
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    return [
        plot_figure_piece_counts(res, d / "fig5_figure_piece_counts.png"),
        plot_level_matrix(res, d / "fig6_level_matrix.png"),
        plot_level_fractions(res, d / "fig7_level_fractions.png"),
    ]
