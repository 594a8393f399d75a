"""Figures of a batched ``edla-jax optimise`` (PNG, Agg canvas, no pyplot).

* ``corridor_map.png``: the mapped quantity (final latitude, downrange or objective) and
  the final time over the varied keys;
* ``member_controls.png``: every member's optimal control nodes;
* ``convergence.png``: iterations per member, worst violation per member, members running.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .style import LABELS, new_figure, save_figure

if TYPE_CHECKING:
    from ..jobs import BatchResult

__all__ = ["plot_batch", "plot_batch_convergence", "plot_batch_map", "plot_member_controls"]

_LATITUDE_KINDS = ("max_final_latitude", "min_final_latitude")


def _mapped_quantity(result: BatchResult) -> tuple[np.ndarray, str]:
    """What the map shows: the final latitude (crossrange) for latitude objectives, the
    downrange for downrange ones, else the objective."""
    kinds = [t.get("kind") for t in (result.summary["config"].get("objective") or {}).get("terms") or []]
    kinds.append((result.summary["config"].get("objective") or {}).get("kind"))
    pm = result.per_member
    if any(k in _LATITUDE_KINDS for k in kinds):
        return pm["final_latitude_deg"], "final latitude (deg)"
    if any(k in ("max_downrange", "target_downrange") for k in kinds):
        return pm["downrange_m"] / 1e3, "downrange (km)"
    return pm["objective"], "objective"


def plot_batch_map(result: BatchResult, path) -> None:
    """``corridor_map.png``: the mapped quantity (see :func:`_mapped_quantity`) and the
    final time over the varied keys; members that did not converge are marked x."""
    spec, pm = result.spec, result.per_member
    q, label = _mapped_quantity(result)
    bad = pm["status"] != "converged"
    fig = new_figure(11.0, 4.8)
    panels = ((q, label), (pm["t_final_s"], "final time (s)"))
    for k, (data, name) in enumerate(panels):
        ax = fig.add_subplot(1, 2, k + 1)
        if len(spec.keys) == 1:
            x = spec.values[:, 0]
            order = np.argsort(x)
            ax.plot(x[order], data[order], "o-", ms=4)
            ax.plot(x[bad], data[bad], "x", color="red", ms=8, label="not converged")
            ax.set_xlabel(spec.keys[0])
            ax.set_ylabel(name)
            ax.grid(True, alpha=0.3)
        elif spec.mode == "grid" and len(spec.keys) == 2:
            nx, ny = len(spec.axes[0]), len(spec.axes[1])
            grid = np.where(bad, np.nan, data).reshape(nx, ny)  # first key slowest: rows
            if nx >= 2 and ny >= 2:
                m = ax.pcolormesh(spec.axes[1], spec.axes[0], grid, shading="nearest", cmap="viridis")
                finite = np.isfinite(grid)
                if finite.sum() >= 4 and np.nanmax(grid) > np.nanmin(grid):
                    cs = ax.contour(spec.axes[1], spec.axes[0], grid, levels=8, colors="white", linewidths=0.6)
                    ax.clabel(cs, fontsize=7, fmt="%.4g")
            else:
                m = ax.scatter(spec.values[:, 1], spec.values[:, 0], c=data, cmap="viridis")
            fig.colorbar(m, ax=ax, label=name)
            if bad.any():
                ax.plot(spec.values[bad, 1], spec.values[bad, 0], "x", color="red", ms=8, label="not converged")
            k1 = spec.single_member
            ax.plot(spec.values[k1, 1], spec.values[k1, 0], "*", color="white", mec="black", ms=11,
                    label="single_member (solved alone too)")
            ax.legend(loc="best", fontsize=8)
            ax.set_xlabel(spec.keys[1])
            ax.set_ylabel(spec.keys[0])
        else:  # zip or more keys: the first two keys, coloured
            x, y = spec.values[:, -1], spec.values[:, 0]
            m = ax.scatter(x, y, c=data, cmap="viridis", s=30)
            fig.colorbar(m, ax=ax, label=name)
            ax.plot(x[bad], y[bad], "x", color="red", ms=8, label="not converged")
            ax.set_xlabel(spec.keys[-1])
            ax.set_ylabel(spec.keys[0])
        if bad.any():
            ax.legend(loc="best", fontsize=8)
        ax.set_title(name)
    counts = result.summary["batch"]["status_counts"]
    fig.suptitle(f"{spec.members} members: {counts['converged']} converged")
    save_figure(fig, path)


def plot_member_controls(result: BatchResult, path) -> None:
    """``member_controls.png``: every member's optimal alpha and bank nodes against time,
    coloured by the first varied key (grey dashed: not converged)."""
    import matplotlib as mpl

    c, spec = result.controls, result.spec
    colour_by = spec.values[:, 0]
    lo, hi = float(colour_by.min()), float(colour_by.max())
    norm = mpl.colors.Normalize(lo, hi if hi > lo else lo + 1.0)
    cmap = mpl.colormaps["viridis"]
    fig = new_figure(9.0, 6.5)
    for k, (name, key) in enumerate((("angle of attack", "alpha"), ("bank angle", "bank"))):
        ax = fig.add_subplot(2, 1, k + 1)
        nodes, span = c[f"{key}_nodes_deg"], c[f"{key}_span_s"]
        for i in range(spec.members):
            t = np.linspace(span[i, 0], span[i, 1], nodes.shape[1])
            if result.per_member["status"][i] == "converged":
                ax.plot(t, nodes[i], "-", lw=0.8, color=cmap(norm(colour_by[i])), alpha=0.8)
            else:  # in the background: a failed member's nodes are not an answer
                ax.plot(t, nodes[i], "--", lw=0.6, color="grey", alpha=0.35)
        ax.set_ylabel(LABELS["angle_of_attack" if key == "alpha" else "bank_angle"])
        ax.set_title(name, fontsize=9)
        ax.grid(True, alpha=0.3)
    ax.set_xlabel("time (s) (node positions; independent variable as in the config)")
    fig.colorbar(mpl.cm.ScalarMappable(norm=norm, cmap=cmap), ax=fig.axes, label=spec.keys[0])
    fig.suptitle(f"optimal control nodes of {spec.members} members")
    save_figure(fig, path)


def plot_batch_convergence(result: BatchResult, path) -> None:
    """``convergence.png``: iterations per member by status, worst scaled violation per
    member, and (``steps`` driver) the members still running per iteration."""
    pm = result.per_member
    fig = new_figure(11.0, 4.0)
    ax = fig.add_subplot(1, 3, 1)
    members = np.arange(len(pm["iterations"]))
    for s, colour in (("converged", "tab:green"), ("max_iterations", "tab:orange"), ("non_finite", "tab:red")):
        sel = pm["status"] == s
        if sel.any():
            ax.bar(members[sel], pm["iterations"][sel], color=colour, label=f"{s} ({int(sel.sum())})")
    ax.set_xlabel("member")
    ax.set_ylabel("iterations")
    ax.legend(fontsize=8)
    ax = fig.add_subplot(1, 3, 2)
    ax.semilogy(members, np.maximum(pm["worst_violation"], 1e-16), "o", ms=3)
    ax.axhline(result.summary["batch"]["constraint_tolerance"], ls="--", color="grey", label="tolerance")
    ax.set_xlabel("member")
    ax.set_ylabel("worst scaled violation")
    ax = fig.add_subplot(1, 3, 3)
    h = np.asarray(result.history, dtype=float)
    if h.shape[0] > 1:
        ax.plot(h[:, 0], h[:, 1], label="running")
        ax.plot(h[:, 0], h[:, 2], label="converged")
        ax.set_xlabel(LABELS["iteration"])
        ax.set_ylabel("members")
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "one-call solve: no per-iteration history", ha="center", va="center", transform=ax.transAxes)
        ax.set_axis_off()
    for a in fig.axes:
        a.grid(True, alpha=0.3)
    save_figure(fig, path)


def plot_batch(result: BatchResult, path_of) -> None:
    """Every batch figure; ``path_of(name)`` gives where to write each (ResultWriter.path)."""
    plot_batch_map(result, path_of("corridor_map.png"))
    plot_member_controls(result, path_of("member_controls.png"))
    plot_batch_convergence(result, path_of("convergence.png"))
