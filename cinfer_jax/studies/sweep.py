"""Fit accuracy versus the number of contiguous samples (paper Section VIII-B, Figs. 6, 8).

For one model and method: random contiguous windows of ``N`` samples are cut from a set
of recordings, each window is fitted (all windows x restarts in batched jitted calls,
:func:`cinfer_jax.fitting.api.run_many`), and the fit is scored by the paper's position
metric ``D_r`` (closest pose on the fitted constraint, :mod:`cinfer_jax.inference.metrics`)
averaged over a *reference* recording: the whole recording the window came from, or, for
models whose fit needs much of a 10 s demonstration (point-on-plane, point-on-line), an
independent recording of the same constraint, as in the paper.

Reproducibility: the windows and the random restarts for a sample count ``N`` depend only
on ``(seed, N)``, and every ``N`` is padded by the same rule (:func:`sweep_padding`), so a run over all ``N`` and a Hydra multirun
with one ``N`` per job give the same numbers.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from cinfer_jax.core import progress as progress_lines
from cinfer_jax.core.geometry import safe_norm
from cinfer_jax.data.batch import bucket_size, stack_batches
from cinfer_jax.data.demonstration import Demonstration
from cinfer_jax.fitting import uncertainty
from cinfer_jax.fitting.api import run_many
from cinfer_jax.fitting.config import FitConfig
from cinfer_jax.fitting.objectives import check_method
from cinfer_jax.fitting.results import best_restarts, chosen_restarts, chosen_summaries
from cinfer_jax.inference import evaluation
from cinfer_jax.inference.metrics import MetricConfig, closest_poses
from cinfer_jax.jit import programs
from cinfer_jax.models.base import ConstraintModel, get_model


def independent_reference(model: str | ConstraintModel) -> bool:
    """Whether the model's sweep fits are scored on an independent recording (the model
    says so, ``independent_reference=True``; paper: "since the fitting requires a
    significant amount of the original 10 second demonstration")."""
    return get_model(model).independent_reference


class Recording(NamedTuple):
    """A demonstration to cut windows from, and the recording that scores fits on it
    (the same demonstration, or an independent one of the same constraint); ``truth``:
    the true geometry where known (synthetic data), to score the predicted uncertainty."""

    demo: Demonstration
    reference: Demonstration
    truth: dict | None = None


@dataclass(frozen=True)
class SweepConfig:
    """sample_counts: the N swept.  windows: random windows per N (across all recordings).
    methods: fitting methods compared.  fit: restarts, IRLS (``method`` is overridden).
    reference_stride: score every k-th reference sample (the metric solves a small
    least squares per sample; 1 scores all).  seed: windows and restarts."""

    sample_counts: tuple[int, ...] = (5, 10, 20, 40, 60, 90, 120, 180, 240, 360, 480, 600)
    windows: int = 16
    methods: tuple[str, ...] = ("kinematic", "wrench")
    fit: FitConfig = field(default_factory=FitConfig)
    reference_stride: int = 4
    metric: MetricConfig = field(default_factory=MetricConfig)
    seed: int = 0

    def __post_init__(self):
        for method in self.methods:
            check_method(method)
        if not self.sample_counts or min(self.sample_counts) < 1:
            raise ValueError(f"sample_counts must be positive, got {self.sample_counts}")
        if self.windows < 1 or self.reference_stride < 1:
            raise ValueError("windows and reference_stride must be at least 1")


def sweep_padding(n: int) -> int:
    """Padded length of an N-sample window in a sweep: the next power of two (at least 16).

    Coarser than :func:`cinfer_jax.fitting.api.bucket_size` on purpose: a paper-size sweep
    compiles one program per (model, method, padding), and compilation outweighs the
    extra padded arithmetic (figures: benchmarks/README.md, cinfer_jax.studies.sweep).
    """
    return max(16, 1 << (int(n) - 1).bit_length())


def draw_windows(lengths: Sequence[int], n: int, count: int, seed: int) -> list[tuple[int, int]]:
    """``count`` windows ``(recording, start)`` of ``n`` samples, uniformly over recordings
    long enough and over start positions; depends only on ``(seed, n)``."""
    usable = [i for i, length in enumerate(lengths) if length >= n]
    if not usable:
        raise ValueError(f"no recording has {n} samples (longest: {max(lengths)})")
    rng = np.random.default_rng([seed, n])
    which = rng.choice(usable, size=count)
    return [(int(i), int(rng.integers(0, lengths[i] - n + 1))) for i in which]


def mean_position_errors(model: ConstraintModel, metric: MetricConfig, alpha, references) -> jnp.ndarray:
    """``(W,)`` masked mean ``D_r`` (m) of fits ``alpha (W, ...)`` over references ``(W, M, ...)``."""
    lanes = lambda f: jax.vmap(jax.vmap(f, in_axes=(0, 0, 0, None)), in_axes=(0, 0, 0, 0))  # noqa: E731
    r_star, _ = closest_poses(model, metric, alpha, references.position, references.quat, lanes)
    d_r = safe_norm(r_star - references.position)
    mask = references.mask
    return jnp.sum(d_r * mask, axis=-1) / jnp.maximum(jnp.sum(mask, axis=-1), 1.0)


def _subsample(demo: Demonstration, stride: int) -> Demonstration:
    return demo[::stride] if stride > 1 else demo


def fit_vs_samples(model: str | ConstraintModel, recordings: Sequence[Recording], config: SweepConfig | None = None,
                   progress: Callable[[str], None] | None = None) -> list[dict]:
    """Tidy rows ``{model, method, n_samples, window, recording, start, error_m, ...}``.

    ``error_m`` is the mean ``D_r`` of the window's best-restart fit over its reference.
    Each row also has the fit's predicted standard errors ``se_<item>_<unit>`` (the keys
    of ``FitResult.uncertainty``, :mod:`cinfer_jax.fitting.uncertainty`), ``unidentified`` (the
    flagged items, comma-separated), and where the recording's ``truth`` is known the
    actual errors ``err_<item>_<unit>`` in the same units (a pitch: absolute, m/rad).
    Sample counts below the model's minimum are skipped (reported through ``progress``).
    """
    model = get_model(model)
    config = config or SweepConfig()
    progress = progress or progress_lines.step  # windows of a sweep take seconds: say so on stderr
    lengths = [len(r.demo) for r in recordings]
    references = [_subsample(r.reference, config.reference_stride) for r in recordings]
    ref_size = bucket_size(max(len(r) for r in references))
    rows: list[dict] = []
    for method in config.methods:
        fit_config = dataclasses.replace(config.fit, method=method)
        for n in config.sample_counts:
            if n < model.min_samples:
                if progress:
                    progress(f"{model.name} {method}: N={n} skipped (needs at least {model.min_samples} samples)")
                continue
            windows = draw_windows(lengths, n, config.windows, config.seed)
            demos = [recordings[i].demo[s:s + n] for i, s in windows]
            keys = jax.random.split(jax.random.fold_in(jax.random.PRNGKey(config.seed), n), len(demos))
            batch = stack_batches(demos, pad_to=sweep_padding(n))
            out = run_many(model, fit_config, keys, batch)
            best = best_restarts(out)
            chosen = chosen_restarts(out, best)
            alpha = chosen.params
            summary = chosen_summaries(model, fit_config, batch, chosen) if fit_config.uncertainty else None
            refs = stack_batches([references[i] for i, _ in windows], pad_to=ref_size)
            errors = np.asarray(programs.get(mean_position_errors, model, config.metric)(alpha, refs))
            for w, ((rec, start), err) in enumerate(zip(windows, errors)):
                rows.append({"model": model.name, "method": method, "n_samples": n, "window": w, "recording": rec,
                             "start": start, "error_m": float(err),
                             "objective": float(out.objective[w, best[w]]), "status": int(out.status[w, best[w]]),
                             **_uncertainty_columns(model, summary, w, recordings[rec].truth)})
            if progress:
                progress(f"{model.name} {method}: N={n} mean error {1e3 * float(np.mean(errors)):.2f} mm "
                         f"over {len(demos)} windows")
    return rows


def _uncertainty_columns(model: ConstraintModel, summary, w: int, truth: dict | None) -> dict:
    """``se_*`` (predicted standard errors), ``unidentified`` and, with a truth, ``err_*``
    of window ``w``'s chosen fit (``summary``: :func:`cinfer_jax.fitting.api.chosen_summaries`
    of the windows, or ``None`` without uncertainty)."""

    if summary is None or summary[4] is None:
        return {}
    _, _, geometry, _, cov = summary[:5]
    geometry = {k: np.asarray(v)[w] for k, v in geometry.items()}
    cov = jax.tree_util.tree_map(lambda x: np.asarray(x)[w], cov)
    se = uncertainty.standard_errors(model, geometry, cov["geometry"], cov["weak"])
    cols = {f"se_{k}": v for k, v in se.items() if k != "unidentified"}
    cols["unidentified"] = ",".join(se["unidentified"])
    if truth is not None:
        errors = evaluation.geometry_errors(truth, geometry, model)
        for key, kind in model.geometry_types.items():
            name, unit = uncertainty.key_name(key, kind), kind.report_unit
            err = errors[key] * (1e3 if unit == "mm" else 1.0)
            if kind.unit == "ratio":
                err = abs(float(geometry[key]) - float(truth[key]))
            cols[f"err_{name}"] = float(err)
    return cols


def summarize(rows: Sequence[dict]) -> list[dict]:
    """Mean and standard deviation of the error per (model, method, n_samples), and per
    uncertainty item the RMS predicted standard error ``pred_<item>`` and, where the
    truth is known, the RMS actual error ``actual_<item>`` (the predicted-vs-actual curve:
    for a calibrated fit they agree, as ``E|err|^2 = trace Cov``); windows whose item is
    flagged unidentified are left out of both."""
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        groups.setdefault((row["model"], row["method"], row["n_samples"]), []).append(row)
    out = []
    for (m, k, n), group in sorted(groups.items()):
        v = [r["error_m"] for r in group]
        entry = {"model": m, "method": k, "n_samples": n, "mean_error_m": float(np.mean(v)),
                 "std_error_m": float(np.std(v)), "windows": len(v)}
        for col in (c for c in group[0] if c.startswith("se_")):
            name = col[3:]
            item = name.rsplit("_", 1)[0] if name.endswith(("_deg", "_mm")) else name
            ok = [r for r in group if item not in str(r.get("unidentified", "")).split(",")]
            entry[f"pred_{name}"] = float(np.sqrt(np.mean([r[col] ** 2 for r in ok]))) if ok else float("nan")
            if f"err_{name}" in group[0]:
                entry[f"actual_{name}"] = float(np.sqrt(np.mean([r[f"err_{name}"] ** 2 for r in ok]))) if ok \
                    else float("nan")
        out.append(entry)
    return out
