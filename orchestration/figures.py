"""The paper's figures 3-8 from the case-study results (matplotlib's Agg canvas, imported lazily)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

#: The files :func:`make_figures` writes.
FIGURES = ("fig3_nominal.png", "fig4_faulty.png", "fig5_residuals.png", "fig6_gamma.png",
           "fig7_estimation_error.png", "fig8_accommodation.png")

Y_LABELS = ("y1 = horizontal velocity (m/s)", "y2 = vertical velocity (m/s)", "y3 = pitch rate (rad/s)",
            "y4 = x2 + x3 + x4")


class _Figures:
    """``subplots`` on bare Agg figures: no pyplot state, no GUI backend, one draw per figure."""

    def __init__(self):
        from matplotlib.figure import Figure  # imported here: only ``ftcfmu run`` pays for matplotlib

        self._figure = Figure

    def subplots(self, nrows: int = 1, ncols: int = 1, figsize=(9, 4), sharex: bool = False):
        # fixed margins: tight_layout draws every figure once more and constrained layout
        # measures every text, together about half of the figures' time
        fig = self._figure(figsize=figsize)
        w, h = figsize  # margins in inches, for the tick labels, axis labels and the title
        fig.subplots_adjust(left=0.9 / w, right=1 - 0.2 / w, bottom=0.6 / h, top=1 - 0.5 / h,
                            wspace=0.25, hspace=0.2)
        axs = fig.subplots(nrows, ncols, sharex=sharex, squeeze=False)
        return fig, (axs[0, 0] if nrows == ncols == 1 else axs.squeeze())


def _outputs(ax_rows, runs, labels, styles):
    for i, ax in enumerate(ax_rows):
        for res, lab, st in zip(runs, labels, styles):
            ax.plot(res["time"], res[f"plant.y[{i + 1}]"], st, label=lab, lw=1.2)
        ax.set_ylabel(Y_LABELS[i], fontsize=8)
        ax.grid(alpha=0.3)
    ax_rows[0].legend(fontsize=8, loc="upper right")  # a fixed place: "best" searches every line


def make_figures(results: dict, sc, threshold: float, out: Path) -> list[Path]:
    """Write ``fig3_nominal.png`` ... ``fig8_accommodation.png`` into ``out``."""
    plt = _Figures()
    nom, dis, fau, acc = (results[k] for k in ("nominal", "disturbed", "faulty", "accommodated"))
    t = acc["time"]
    paths = []

    def save(fig, name):
        p = out / name
        fig.savefig(p, dpi=110)
        paths.append(p)

    # fig 3: nominal outputs and inputs
    fig, axs = plt.subplots(3, 2, figsize=(10, 7), sharex=True)
    _outputs(axs.ravel()[:4], [nom], ["nominal"], ["b-"])
    for j in range(2):
        axs.ravel()[4 + j].plot(nom["time"], nom[f"ctrl.u[{j + 1}]"], "k-", lw=1.2)
        axs.ravel()[4 + j].set_ylabel(f"u{j + 1}")
        axs.ravel()[4 + j].set_xlabel("t (s)")
    fig.suptitle("Fig. 3 - nominal mode (no fault, no disturbance)")
    save(fig, "fig3_nominal.png")

    # fig 4: faulty, unaccommodated
    fig, axs = plt.subplots(3, 2, figsize=(10, 7), sharex=True)
    _outputs(axs.ravel()[:4], [dis, fau], ["disturbed, fault-free", "disturbed + fault"], ["b--", "r-"])
    for j in range(2):
        ax = axs.ravel()[4 + j]
        ax.plot(dis["time"], dis[f"ctrl.u[{j + 1}]"], "b--", lw=1.2)
        ax.plot(fau["time"], fau[f"ctrl.u[{j + 1}]"], "r-", lw=1.2)
        ax.set_ylabel(f"u{j + 1}")
        ax.set_xlabel("t (s)")
    faults = ", ".join(f"actuator {a} from {t0:g} s" for a, t0 in zip(sc.actuators, sc.onsets))
    fig.suptitle(f"Fig. 4 - disturbance from {sc.disturbance_onset} s, fault on {faults}, no accommodation")
    save(fig, "fig4_faulty.png")

    # fig 5: residuals of UIO1 and UIO2 (faulty run)
    fig, axs = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for j, ax in enumerate(axs):
        r = np.abs(fau[f"uio.r_norm[{j + 1}]"])
        ax.semilogy(fau["time"], np.maximum(r, 1e-18), "k-", lw=1, label=f"||r{j + 1}||")
        thr = float(np.broadcast_to(np.asarray(threshold, float), (len(axs),))[j])  # one, or one per observer
        ax.axhline(thr, color="r", ls="--", label=f"threshold {thr:.3g}")
        for a, t0 in zip(sc.actuators, sc.onsets):
            ax.axvline(t0, color="g" if a == j + 1 else "0.6", ls=":", label=f"fault onset, actuator {a}")
        ax.set_ylabel(f"UIO{j + 1} residual norm")
        ax.legend(fontsize=8, loc="center right")
        ax.grid(alpha=0.3)
    axs[-1].set_xlabel("t (s)")
    fig.suptitle("Fig. 5 - residuals of the dedicated observers")
    save(fig, "fig5_residuals.png")

    # fig 6 and 7: gamma estimate and its error (accommodated run)
    fig, ax = plt.subplots(figsize=(9, 4))
    fig7, ax7 = plt.subplots(figsize=(9, 4))
    for a in sc.actuators:
        g, gh = acc[f"plant.gamma[{a}]"], acc[f"uio.gamma_hat[{a}]"]
        ax.plot(t, g, "b-", label=f"true gamma{a}")
        ax.plot(t, gh, "r--", label=f"estimated gamma{a}")
        ax7.plot(t, g - gh, "k-", label=f"gamma{a} - gamma_hat{a}")
    ax.set_xlabel("t (s)")
    ax.legend(loc="upper right")
    ax.grid(alpha=0.3)
    fig.suptitle("Fig. 6 - true and estimated loss of effectiveness")
    save(fig, "fig6_gamma.png")
    ax7.axhline(sc.delta_th, color="r", ls=":", label=f"delta_th = {sc.delta_th:g}")
    ax7.axhline(-sc.delta_th, color="r", ls=":")
    ax7.set_xlabel("t (s)")
    ax7.set_yscale("symlog", linthresh=1e-4)
    ax7.legend(loc="upper right")
    ax7.grid(alpha=0.3)
    fig7.suptitle("Fig. 7 - estimation error")
    save(fig7, "fig7_estimation_error.png")

    # fig 8: accommodated outputs against nominal and disturbed fault-free
    fig, axs = plt.subplots(2, 2, figsize=(10, 6), sharex=True)
    _outputs(axs.ravel(), [nom, dis, fau, acc], ["nominal", "disturbed, fault-free", "faulty, no FTC", "accommodated"],
             ["g:", "b--", "r-", "k-"])
    act = float(acc["ctrl.activation_time"][-1])
    for a in sc.actuators:  # each actuator's accommodation switches on at its own time
        ta = float(acc[f"ctrl.accommodation_time[{a}]"][-1]) if f"ctrl.accommodation_time[{a}]" in acc.dtype.names else act
        for ax in axs.ravel():
            if ta >= 0:
                ax.axvline(ta, color="m", ls=":", lw=1)
    fig.suptitle(f"Fig. 8 - accommodation (activation at {act:.3f} s)" if act >= 0 else "Fig. 8 - no activation")
    save(fig, "fig8_accommodation.png")
    return paths
