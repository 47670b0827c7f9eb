"""The paper's selectors (Section VI): tallies of the samples whose metrics pass the
thresholds, ``CE = sum_n [(D_r > r_SE) + (D_q > q_SE) + (E_F > f_SE) + (E_N > n_SE)] + 1``,
likelihoods ``L_m = CE_m^-1 / sum_m CE_m^-1``, the penalised choice
``argmin_m beta DOF(m) + gamma chi(m) - ln L_kin(m)``, and the tie-break."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Mapping

import numpy as np

from cinfer_jax.data.noise import NoiseModel, derived
from cinfer_jax.inference.metrics import SampleMetrics
from cinfer_jax.models.base import get_model

TIE_BREAKS = ("parsimony", "order")  # towards fewer DOF then parameters, or the order listed
PARAM_COUNTS = ("effective", "paper")  # chi: free scalars after the parameter constraints, or the paper's


@dataclass(frozen=True)
class Thresholds:
    """Tally thresholds (paper Table: 2 mm, 2 deg, and 0.06 for E_F and E_N).

    The paper's table calls 0.06 "sin 2 deg", but sin 2 deg is 0.035 (0.06 is sin 3.4
    deg); we keep the 0.06 the paper's results were obtained with.  ``adaptive``: the
    position and orientation thresholds become ``max(constant, 5 x`` the recording's
    estimated noise ``)`` (:meth:`for_noise`); E_F and E_N are ratios and already
    floored by the noise in the metrics.
    """

    position: float = 2e-3  # m
    orientation_deg: float = 2.0
    force: float = 0.06
    moment: float = 0.06
    adaptive: bool = True

    def for_noise(self, noise: "NoiseModel | None") -> "Thresholds":
        """The thresholds actually used on a recording with this noise estimate."""
        if not self.adaptive or noise is None:
            return self
        used = derived(noise, thresholds=(self.position, self.orientation_deg))
        return replace(self, position=used["position_threshold"], orientation_deg=used["orientation_threshold_deg"],
                       adaptive=False)


def tallies(metrics: SampleMetrics, thresholds: Thresholds) -> np.ndarray:
    """(n, 4) booleans: which of D_r, D_q, E_F, E_N exceed their threshold per sample."""
    return np.column_stack([metrics.d_r > thresholds.position, metrics.d_q > np.deg2rad(thresholds.orientation_deg),
                            metrics.e_f > thresholds.force, metrics.e_n > thresholds.moment])


def combined_error(metrics: SampleMetrics, thresholds: Thresholds, kinematic_only: bool = False) -> int:
    """The paper's CE (Eq. MS): tallies summed over samples, plus one."""
    t = tallies(metrics, thresholds)
    return int(t[:, :2].sum() if kinematic_only else t.sum()) + 1


def likelihoods(errors: Mapping[str, int]) -> dict[str, float]:
    """``L_m = CE_m^-1 / sum CE^-1``."""
    inv = {m: 1.0 / ce for m, ce in errors.items()}
    total = sum(inv.values())
    return {m: v / total for m, v in inv.items()}


def param_count(model: str, counts: str = "effective") -> int:
    """``chi(m)``: effective parameters, or the paper's count where it has one."""
    m = get_model(model)
    if counts == "paper" and m.paper_param_count is not None:
        return m.paper_param_count
    return m.num_effective_params


def penalized_scores(kinematic_likelihoods: Mapping[str, float], beta: float, gamma: float,
                     counts: str = "effective") -> dict[str, float]:
    """``beta DOF(m) + gamma chi(m) - ln L_kin(m)`` per model (lower is better)."""
    return {m: beta * get_model(m).dof + gamma * param_count(m, counts) - np.log(lik)
            for m, lik in kinematic_likelihoods.items()}


def penalized_choice(kinematic_likelihoods: Mapping[str, float], beta: float, gamma: float,
                     counts: str = "effective", tie_break: str = "parsimony") -> str:
    """``argmin_m beta DOF(m) + gamma chi(m) - ln L_kin(m)`` (ties: see :func:`pick`)."""
    scores = penalized_scores(kinematic_likelihoods, beta, gamma, counts)
    return pick({m: -v for m, v in scores.items()}, tie_break)[0]


def pick(scores: Mapping[str, float], tie_break: str = "parsimony") -> tuple[str, list[str]]:
    """``(best, tied)``: the highest score and the models tied with it (``[]`` if none).

    Equal to 1e-12 relative counts as a tie.  ``"parsimony"``: the tie goes to the model
    with fewer degrees of freedom (the most constrained model that explains the data as
    well: a relaxed constraint contains its rigid version, so on rigid data they tie,
    and the rigid one is the claim the data support), then fewer effective parameters,
    then the one listed first.  ``"order"``: the one listed first (the paper)."""
    if tie_break not in TIE_BREAKS:
        raise ValueError(f"unknown tie_break {tie_break!r}; expected one of {', '.join(TIE_BREAKS)}")
    names = list(scores)
    top = max(scores.values())
    tied = [m for m in names if scores[m] >= top - 1e-12 * max(1.0, abs(top))]
    if tie_break == "parsimony":
        tied.sort(key=lambda m: (get_model(m).dof, get_model(m).num_effective_params, names.index(m)))
    return tied[0], (tied if len(tied) > 1 else [])
