"""Figures: a recording's trajectory with inferred segments coloured and the fitted
constraints drawn by their geometry types (planes as patches, lines as segments, circles
as circles; :mod:`cinfer_jax.models.geometry_types`), and the paper's evaluation figures
(fit error versus samples, confusion matrices)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cinfer_jax.data.demonstration import find_gaps
from cinfer_jax.fitting import uncertainty as unc
from cinfer_jax.models.base import get_model


def draw_constraint(ax, model: str, geometry: dict, points: np.ndarray, color) -> None:
    """Draw one fitted constraint near the samples ``points`` (n, 3) it explains, entry by
    entry as the model types them (planes as patches, lines and axes as segments, circles,
    points as markers; body-frame entries are not drawn)."""

    centre = points.mean(axis=0)
    extent = max(float(np.ptp(points, axis=0).max()), 0.05)
    for key, kind in get_model(model).geometry_types.items():
        kind.draw(ax, key, geometry, centre, extent, color)


def _pyplot():
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    return plt


def _save(fig, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    fig.clf()
    return path


def display_time(time, gap_samples: float = 5.0) -> tuple[np.ndarray, list[tuple[float, float]]]:
    """Time for a figure's axis with every gap of the recording shown ``gap_samples``
    sample periods wide (a 1000 s pause would otherwise squeeze the data to a sliver),
    and ``(display position, real length in s)`` of each gap, to mark it."""

    time = np.asarray(time, dtype=float)
    gaps = find_gaps(time)
    if len(gaps) == 0:
        return time, []
    step = np.diff(time)
    shown = step.copy()
    shown[gaps - 1] = gap_samples * float(np.median(step))
    display = time[0] + np.concatenate([[0.0], np.cumsum(shown)])
    return display, [(0.5 * (display[g - 1] + display[g]), float(step[g - 1])) for g in gaps]


def _rejected_labels(rejected) -> list:
    """One legend entry per kind of rejection ("rejected (null hypothesis)"), not per piece."""
    seen, labels = set(), []
    for rej in rejected:
        labels.append(None if rej.kind in seen else f"rejected ({rej.kind.replace('_', ' ')})")
        seen.add(rej.kind)
    return labels


def plot_inference(demo, inference, path, title: str = "") -> Path:
    """Save a 3D trajectory figure with segments and fitted constraints to ``path``.

    Gaps in the recording are drawn collapsed on the time axis and marked with their
    length; the trajectory is not joined across them."""

    plt = _pyplot()

    fig = plt.figure(figsize=(10, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    pieces = np.split(np.arange(len(demo)), find_gaps(demo.time))
    for k, idx in enumerate(pieces):
        ax.plot(*demo.position[idx].T, color="0.7", lw=0.8, label="free / unexplained" if k == 0 else None)
    colors = plt.get_cmap("tab10")
    for i, seg in enumerate(inference.segments):
        pts = demo.position[seg.start_index:seg.end_index]
        ax.plot(*pts.T, color=colors(i), lw=2.0, label=f"{seg.model} {seg.start_time:.1f}-{seg.end_time:.1f} s")
        draw_constraint(ax, seg.model, seg.geometry, pts, colors(i))
    rejected_labels = _rejected_labels(inference.rejected)
    for rej, label in zip(inference.rejected, rejected_labels):
        ax.plot(*demo.position[rej.start_index:rej.end_index].T, color="k", lw=1.5, ls=":", label=label)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.legend(fontsize=7, loc="upper left")
    ax2 = fig.add_subplot(1, 2, 2)
    shown, gaps = display_time(demo.time)
    force = np.linalg.norm(demo.force, axis=1)
    for idx in pieces:
        ax2.plot(shown[idx], force[idx], color="0.3", lw=0.8)
    ax2.axhline(inference.force_threshold, color="r", lw=0.8, ls="--", label="force threshold")
    for i, seg in enumerate(inference.segments):
        ax2.axvspan(shown[seg.start_index], shown[seg.end_index - 1], color=colors(i), alpha=0.25, label=seg.model)
    for rej, label in zip(inference.rejected, rejected_labels):
        ax2.axvspan(shown[rej.start_index], shown[rej.end_index - 1], color="k", alpha=0.1, label=label)
    for k, b in enumerate(getattr(inference, "boundaries", [])):
        ax2.axvline(shown[b.index], color="b", lw=1.0, ls="-.", label="changepoint" if k == 0 else None)
        if getattr(b, "interval", None) is not None:  # its support interval (changepoint._refine)
            lo, hi = (int(np.searchsorted(demo.time, t)) for t in b.interval)
            ax2.axvspan(shown[min(lo, len(shown) - 1)], shown[min(hi, len(shown) - 1)], color="b", alpha=0.15,
                        label="changepoint interval" if k == 0 else None)
    for at, length in gaps:
        ax2.axvline(at, color="k", lw=0.8, ls=":")
        ax2.annotate(f"gap {length:.3g} s", (at, 1.0), xycoords=("data", "axes fraction"), rotation=90,
                     fontsize=6, ha="right", va="top")
    ax2.set_xlabel("time (s)" + (", gaps collapsed" if gaps else ""))
    ax2.set_ylabel("|F| (N)")
    ax2.legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    path = _save(fig, path)
    plt.close(fig)
    return path


# The paper's colours: kinematic + wrench green, kinematic only red.
METHOD_STYLE = {"wrench": ("tab:green", "kinematic + wrench"), "kinematic": ("tab:red", "kinematic")}


def plot_fit_vs_samples(summary, models, path, title: str = "", rate: float = 120.0) -> Path:
    """Paper Figs. 6/8: mean fit error (mm) versus contiguous samples, +-1 std shaded.

    ``summary``: rows of :func:`cinfer_jax.studies.sweep.summarize`.  One panel per model; a log
    error axis, because errors span from the noise floor (~0.3 mm) to decimetres (the
    lower edge of the band is clipped at the axis floor).
    """
    plt = _pyplot()
    models = [m for m in models if any(r["model"] == m for r in summary)]
    cols = min(2, max(1, len(models)))
    rows = -(-len(models) // cols) if models else 1
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 3.4 * rows), squeeze=False)
    for ax, model in zip(axes.flat, models):
        for method, (color, label) in METHOD_STYLE.items():
            cells = sorted((r for r in summary if r["model"] == model and r["method"] == method),
                           key=lambda r: r["n_samples"])
            if not cells:
                continue
            n = np.array([c["n_samples"] for c in cells])
            mean = 1e3 * np.array([c["mean_error_m"] for c in cells])
            std = 1e3 * np.array([c["std_error_m"] for c in cells])
            ax.plot(n, mean, color=color, lw=1.8, label=label)
            ax.fill_between(n, np.maximum(mean - std, 1e-2), mean + std, color=color, alpha=0.2, lw=0)
        ax.set_yscale("log")
        ax.set_title(model.replace("_", " "))
        ax.set_xlabel(f"contiguous samples ({rate:g} Hz)")
        ax.set_ylabel("fit error D_r (mm)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    for ax in list(axes.flat)[len(models):]:
        ax.set_visible(False)
    fig.suptitle(title)
    fig.tight_layout()
    path = _save(fig, path)
    plt.close(fig)
    return path


def _confusion_panel(ax, matrix, rows, columns, title):
    matrix = np.asarray(matrix)
    ax.imshow(matrix, cmap="Blues", vmin=0, vmax=max(1, matrix.max()))
    for (i, j), v in np.ndenumerate(matrix):
        if v:
            ax.text(j, i, str(v), ha="center", va="center", fontsize=8,
                    color="white" if v > 0.6 * matrix.max() else "black")
    short = [c.replace("_relaxed", " rel.").replace("_", " ") for c in columns]
    ax.set_xticks(range(len(columns)), short, rotation=60, ha="right", fontsize=8)
    ax.set_yticks(range(len(rows)), [r.replace("_relaxed", " rel.").replace("_", " ") for r in rows], fontsize=8)
    ax.set_xlabel("selected")
    ax.set_ylabel("demonstrated")
    ax.set_title(title, fontsize=10)


def plot_confusions(panels, path, title: str = "") -> Path:
    """Side-by-side confusion matrices; ``panels``: ``[(matrix, rows, columns, title)]``."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(panels), figsize=(max(6.0, 4.6 * len(panels)), 4.8), squeeze=False)
    for ax, (matrix, rows, columns, name) in zip(axes.flat, panels):
        _confusion_panel(ax, matrix, rows, columns, name)
    fig.suptitle(title)
    fig.tight_layout()
    path = _save(fig, path)
    plt.close(fig)
    return path


def plot_fit(demo, result, path, title: str = "", min_cone_deg: float = 3.0) -> Path:
    """Save a figure of one :class:`~cinfer_jax.fitting.api.FitResult`: the trajectory, the
    fitted constraint, and for each world direction (normal, axis, direction) its 95 %
    error cone (half-angle ``sqrt(chi2_2(0.95)) sigma``, ``sigma`` the per-axis standard
    error ``sqrt(trace / 2)`` of the tangent covariance), with the standard errors
    listed.  Cones narrower than ``min_cone_deg`` are drawn widened to it, and say so."""

    plt = _pyplot()
    model = get_model(result.model)
    fig = plt.figure(figsize=(10, 5.2))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    pts = np.asarray(demo.position, float)
    ax.plot(*pts.T, color="0.6", lw=0.8)
    draw_constraint(ax, model.name, result.geometry, pts, "tab:blue")
    centre, extent = pts.mean(axis=0), max(float(np.ptp(pts, axis=0).max()), 0.05)
    lines = []
    for key, kind in model.geometry_types.items():
        se = result.uncertainty.get(unc.key_name(key, kind))
        if se is None:
            continue
        name = unc.key_name(key, kind)
        flag = "  (unidentified)" if key in result.uncertainty.get("unidentified", []) else ""
        lines.append(f"{name}: {se:.3g}{flag}")
        caption = kind.draw_uncertainty(ax, key, result.geometry, se, centre, extent, "tab:red", min_cone_deg)
        if caption:
            lines.append(caption)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title(title or f"{model.name} fit, {result.num_samples} samples")
    tx = fig.add_subplot(1, 2, 2)
    tx.axis("off")
    text = ["geometry:"] + [f"  {k}: {np.round(np.asarray(v, float), 4).tolist()}" for k, v in result.geometry.items()]
    text += ["", "standard errors:"] + ["  " + s for s in lines]
    tx.text(0.0, 1.0, "\n".join(text), va="top", family="monospace", fontsize=8.5)
    fig.tight_layout()
    return _save(fig, path)


def plot_predicted_vs_actual(rows, path, title: str = "") -> Path:
    """Predicted standard error against actual error, one panel per unit (deg, mm),
    each fit's item a dot (the sweep or :mod:`experiments.calibration` rows:
    ``predicted``, ``actual``, ``unit``, ``model``), with the lines ``actual = predicted``
    and the 95 % bound of a 1-D error (``1.96 x``)."""
    plt = _pyplot()
    units = [u for u in ("deg", "mm") if any(r["unit"] == u for r in rows)]
    fig, axes = plt.subplots(1, max(len(units), 1), figsize=(5.2 * max(len(units), 1), 4.6), squeeze=False)
    models = sorted({r["model"] for r in rows})
    colors = {m: plt.cm.tab10(i % 10) for i, m in enumerate(models)}
    for ax, unit in zip(axes[0], units):
        sel = [r for r in rows if r["unit"] == unit and not r.get("unidentified") and r["predicted"] > 0
               and r["actual"] > 0]
        for m in models:
            pts = np.array([(r["predicted"], r["actual"]) for r in sel if r["model"] == m])
            if len(pts):
                ax.scatter(pts[:, 0], pts[:, 1], s=9, alpha=0.7, color=colors[m], label=m)
        if sel:
            lo = min(min(r["predicted"] for r in sel), min(r["actual"] for r in sel))
            hi = max(max(r["predicted"] for r in sel), max(r["actual"] for r in sel))
            xs = np.array([lo, hi])
            ax.plot(xs, xs, "k-", lw=1, label="actual = predicted")
            ax.plot(xs, 1.96 * xs, "k--", lw=1, label="1.96 x predicted")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(f"predicted standard error ({unit})")
        ax.set_ylabel(f"actual error ({unit})")
        ax.grid(True, which="both", alpha=0.3)
    for ax in axes[0]:
        ax.legend(fontsize=7)
    fig.suptitle(title or "predicted vs actual error")
    fig.tight_layout()
    return _save(fig, path)


def _as_float(x) -> float:
    """A number from a summary cell (``""`` or missing, as read back from CSV: NaN)."""
    try:
        return float(x)
    except (TypeError, ValueError):
        return float("nan")


def plot_uncertainty_vs_samples(summary, models, path, title: str = "", method: str = "wrench") -> Path:
    """Predicted vs actual error against the sample count (the sweep's
    :func:`cinfer_jax.studies.sweep.summarize` rows with ``pred_*`` / ``actual_*``): per model a
    panel, per item the RMS predicted standard error (dashed) and the RMS actual error
    (solid, where the truth is known); for a calibrated fit the pairs coincide."""
    plt = _pyplot()
    models = [m for m in models if any(r["model"] == m and r["method"] == method for r in summary)]
    fig, axes = plt.subplots(1, max(len(models), 1), figsize=(4.6 * max(len(models), 1), 4.0), squeeze=False)
    for ax, model in zip(axes[0], models):
        cells = sorted((r for r in summary if r["model"] == model and r["method"] == method),
                       key=lambda r: r["n_samples"])
        items = [k[5:] for k in cells[0] if k.startswith("pred_")] if cells else []
        for i, item in enumerate(items):
            color = plt.cm.tab10(i % 10)
            n = np.array([r["n_samples"] for r in cells], float)
            pred = np.array([_as_float(r.get(f"pred_{item}")) for r in cells], float)
            ax.plot(n, pred, ls="--", color=color, label=f"{item} predicted")
            if f"actual_{item}" in cells[0]:
                actual = np.array([_as_float(r.get(f"actual_{item}")) for r in cells], float)
                ax.plot(n, actual, ls="-", marker="o", ms=3, color=color, label=f"{item} actual")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("samples N")
        ax.set_ylabel("RMS error (deg or mm)")
        ax.set_title(f"{model} ({method})")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6)
    fig.suptitle(title or "predicted vs actual error")
    fig.tight_layout()
    return _save(fig, path)


def plot_coverage_grid(tables, path, title: str = "", band: tuple = (0.85, 0.99)) -> Path:
    """Coverage per item (rows) and window length (columns), one panel per source
    (``tables``: name -> :func:`cinfer_jax.studies.calibration.coverage_table`).  Each cell
    shows its share, ``n`` and Wilson interval; green within ``band``, amber outside it but
    consistent with it (its interval meets the band), red inconsistent."""
    plt = _pyplot()
    rows = max(len(t["per_item"]) for t in tables.values())
    fig, axes = plt.subplots(1, len(tables), figsize=(5.4 * len(tables), 0.5 * rows + 1.6), squeeze=False)
    for ax, (name, table) in zip(axes[0], tables.items()):
        items = list(table["per_item"])
        columns = sorted({w for by in table["per_item"].values() for w in by},
                         key=lambda w: (w == "whole", int(w) if w != "whole" else 0))
        ax.set_xlim(0, len(columns))
        ax.set_ylim(len(items), 0)
        for i, item in enumerate(items):
            for j, w in enumerate(columns):
                c = table["per_item"][item].get(w)
                if c is None:
                    continue
                color = "#8fd18f" if c["within"] else ("#f3cf7a" if c["consistent"] else "#ee8a8a")
                ax.add_patch(plt.Rectangle((j, i), 1, 1, color=color, ec="white"))
                lo, hi = c["interval"]
                ax.text(j + 0.5, i + 0.5, f"{c['coverage']:.2f} ({c['n']})\n{lo:.2f}-{hi:.2f}",
                        ha="center", va="center", fontsize=7)
        ax.set_xticks(np.arange(len(columns)) + 0.5, [f"{w}" if w == "whole" else f"{w} samples" for w in columns],
                      fontsize=8)
        ax.set_yticks(np.arange(len(items)) + 0.5, items, fontsize=8)
        ax.set_title(f"{name}: overall {table['overall']:.3f}, cells consistent {table['cells_consistent']:.2f}",
                     fontsize=9)
    fig.suptitle(title or f"share of nominal 95 % regions holding the truth (band {band[0]:.2f}-{band[1]:.2f})",
                 fontsize=10)
    fig.tight_layout()
    return _save(fig, path)
