"""Campaign plan figures."""
from __future__ import annotations

import numpy as np


def plot_coverage(plan, path, n_phase: int = 72):
    """Rotational-phase coverage of a plan, per block (PNG)."""
    from workers.plots import _pyplot

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 3.5), dpi=110)
    for b in plan.blocks:
        ph = np.degrees(b.fold_phase % (2 * np.pi))
        ax.plot(ph, np.full(ph.size, b.index), ".", ms=1.5)
    ax.set_xlabel("rotation phase [deg]")
    ax.set_ylabel("block")
    cov = plan.coverage(n_phase)
    ax.set_title(f"{plan.spec.name}: {np.count_nonzero(cov) / cov.size:.0%} of phase covered")
    ax.set_xlim(0, 360)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
