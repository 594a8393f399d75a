"""Figures of ``edla-jax tune`` (matplotlib, Agg canvas).

* ``tuning_miss_distribution.png``: on the fresh validation samples, the default and the
  tuned law's miss distance: the exceedance function P(miss > x) (log scale) and the
  histograms, each law's 99th percentile marked (km);
* ``tuning_convergence.png``: the training objective (the smoothed percentile of the
  training samples' miss, m) and the worst scaled violation per SQP iteration;
* ``tuning_parameters.png``: each tuned parameter per iteration (in its ``[guidance]``
  key's unit: degrees for an angle), its bounds in the title.

The result drawn is a :class:`edla_jax.jobs.TuningResult`.
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib.ticker import MaxNLocator

from .style import LABELS, label_miss_distribution, new_figure, save_figure

__all__ = ["plot_tuning", "plot_tuning_convergence", "plot_tuning_miss", "plot_tuning_parameters"]

_COLOURS = {"default": "tab:orange", "tuned": "tab:blue"}


def plot_tuning_miss(result, path) -> None:
    """The miss distributions of the default and the tuned law on the validation samples."""
    v = result.summary["validation"]
    fig = new_figure(11.0, 4.5)
    ax1, ax2 = fig.subplots(1, 2)
    for name in ("default", "tuned"):
        ok = np.asarray(result.arrays[f"{name}_success"], dtype=bool)
        x = np.sort(np.asarray(result.arrays[f"{name}_miss_m"], dtype=float)[ok]) / 1e3
        if x.size == 0:
            continue
        n = x.size
        p99 = v[name]["miss_p99_m"] / 1e3
        ax1.semilogy(x, 1.0 - np.arange(n) / n, drawstyle="steps-post", color=_COLOURS[name],
                     label=f"{name}: p99 {p99:.2f} km, median {v[name]['miss_median_m'] / 1e3:.2f} km")
        ax1.axvline(p99, color=_COLOURS[name], ls="--", lw=1.0)
        ax2.hist(x, bins=max(10, min(60, n // 5)), alpha=0.5, color=_COLOURS[name], label=name)
        ax2.axvline(p99, color=_COLOURS[name], ls="--", lw=1.0, label=f"{name} p99")
    ax1.axhline(0.01, color="0.5", ls=":", lw=1.0)
    label_miss_distribution(ax1, ax2)
    fig.suptitle(f"Miss distance on {v['samples']} fresh samples (0 ... {v['samples'] - 1}, seed {v['seed']}): "
                 "default vs tuned guidance")
    save_figure(fig, path)


def plot_tuning_convergence(result, path) -> None:
    """The training objective (m) and the worst scaled violation per iteration."""
    header, rows = result.history_header, np.asarray(result.history, dtype=float).reshape(len(result.history), -1)
    it = rows[:, header.index("iteration")]
    t = result.summary["tuning"]
    fig = new_figure(11.0, 4.0)
    ax1, ax2 = fig.subplots(1, 2)
    ax1.plot(it, rows[:, header.index("objective_m")], "o-")
    for ax in (ax1, ax2):
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax1.set_xlabel(LABELS["sqp_iteration"])
    ax1.set_ylabel(f"smoothed q{t['percentile']:g} of the miss (m)")
    ax1.set_title(f"training objective ({t['train_samples']} samples)")
    ax1.grid(True, alpha=0.3)
    violation = rows[:, header.index("worst_violation")]
    if np.any(violation > 0.0):
        ax2.semilogy(it, np.maximum(violation, 1e-16), "o-", color="tab:red")
    else:
        ax2.plot(it, violation, "o-", color="tab:red")
        ax2.text(0.5, 0.6, "every iterate feasible", transform=ax2.transAxes, ha="center")
    ax2.set_xlabel(LABELS["sqp_iteration"])
    ax2.set_ylabel("worst scaled violation")
    limit = t["max_load_factor_g"]
    ax2.set_title(f"q{t['load_percentile']:g} peak load <= {limit:g} g" if limit is not None else "no load constraint")
    ax2.grid(True, which="both", alpha=0.3)
    save_figure(fig, path)


def plot_tuning_parameters(result, path) -> None:
    """Each tuned parameter per iteration in its [guidance] key's unit, with its bounds."""
    params = result.summary["parameters"]
    names = list(result.names)
    k = len(names)
    cols = min(k, 2)
    fig = new_figure(5.5 * cols, 3.5 * math.ceil(k / cols))
    axes = np.atleast_1d(fig.subplots(math.ceil(k / cols), cols, squeeze=False)).ravel()
    iterates = np.asarray(result.iterates, dtype=float).reshape(-1, k)
    it = np.arange(iterates.shape[0])
    for j, (ax, name) in enumerate(zip(axes, names)):
        p = params[name]
        to_key = math.degrees if p["config_unit"] == "deg" and p["unit"] != "deg" else (lambda x: x)
        ax.plot(it, [to_key(x) for x in iterates[:, j]], "o-", label="iterate")
        ax.axhline(p["config_after"], color="tab:green", lw=1.0, label=f"tuned {p['config_after']:.4g} {p['config_unit']}")
        # The bounds are usually far from the iterates: named in the title, not drawn.
        lo, hi = (("-inf" if p["lower"] is None else f"{to_key(p['lower']):.4g}"),
                  ("inf" if p["upper"] is None else f"{to_key(p['upper']):.4g}"))
        ax.set_title(f"{p['guidance_key']} ({p['config_unit']}), bounds [{lo}, {hi}]", fontsize=9)
        ax.set_xlabel(LABELS["sqp_iteration"])
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    for ax in axes[k:]:
        ax.set_visible(False)
    save_figure(fig, path)


def plot_tuning(result, path_of) -> None:
    """Write every tuning figure; ``path_of(name)`` gives each file's path (the miss
    distribution only for a run with validation samples)."""
    if result.summary.get("validation"):
        plot_tuning_miss(result, path_of("tuning_miss_distribution.png"))
    plot_tuning_convergence(result, path_of("tuning_convergence.png"))
    plot_tuning_parameters(result, path_of("tuning_parameters.png"))
