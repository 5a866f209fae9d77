"""Fit pictures of an output-error estimate (matplotlib, Agg backend, PNG): measured vs model
and residuals per output, one panel each."""
from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np

from ffad_opt.errors import InputError

__all__ = ["write_fit_plots"]


def write_fit_plots(result, t, units: Mapping, title: str, directory, writer=None) -> list[str]:
    """Write ``identify_fit.png`` (measured vs model) and ``identify_residuals.png`` for the
    :class:`~.results.EstimationResult` ``result`` at sample times ``t`` into ``directory``
    (``units``: output -> (display factor, display unit, internal unit)); returns the paths.
    ``writer``: stage the files through an ffad_opt.output_files stage (no overwrite without
    --force, atomic) instead of writing them directly."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    r = result
    t = np.asarray(t, float)
    t = t - t[0]
    out = Path(directory)
    try:
        if writer is None:
            out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--plot: cannot create directory {out} ({exc.strerror or exc})") from None
    ny = len(r.outputs)
    Y = np.asarray(r.y_model)
    E = np.asarray(r.residuals)
    Z = Y + E
    paths = []
    for kind in ("fit", "residuals"):
        fig, axes = plt.subplots(ny, 1, figsize=(8, 1.8 * ny + 0.8), sharex=True, squeeze=False)
        for i, o in enumerate(r.outputs):
            f, du, iu = units.get(o, (1.0, "", ""))
            ax = axes[i, 0]
            if kind == "fit":
                ax.plot(t, Z[:, i] * f, lw=0.8, color="0.5", label="measured")
                ax.plot(t, Y[:, i] * f, lw=1.2, color="C0", label="model")
            else:
                ax.plot(t, E[:, i] * f, lw=0.8, color="C3")
                ax.axhline(0.0, color="k", lw=0.5)
            ax.set_ylabel(f"{o}\n[{du}]" if du else o, fontsize=8)
            ax.grid(True, alpha=0.3)
        axes[0, 0].set_title(("measured vs model: " if kind == "fit" else "residuals (measured - model): ")
                             + title, fontsize=9)
        if kind == "fit":
            axes[0, 0].legend(fontsize=7, loc="best")
        axes[-1, 0].set_xlabel("time [s]")
        fig.tight_layout()
        pth = out / f"identify_{kind}.png"
        try:
            if writer is None:
                fig.savefig(pth, dpi=110)
            else:
                writer.add(pth, lambda tmp, fig=fig: fig.savefig(tmp, dpi=110, format="png"), "--plot", make_dirs=True)
        except OSError as exc:
            raise InputError(f"--plot: cannot write {pth} ({exc.strerror or exc})") from None
        finally:
            plt.close(fig)
        paths.append(str(pth))
    return paths
