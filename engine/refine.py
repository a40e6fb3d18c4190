"""Pseudo-example refinement (SEED §5): insert points whose target weights make the blend realise them.

Generic over the motion family: it sees only parameter points, a fitted CardinalWeights and a
`realised(weights (C, n)) -> parameters (C, d)` function that blends and measures.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import qmc

from .weights import CardinalWeights

Realised = Callable[[np.ndarray], np.ndarray]


@dataclass
class RefineSettings:
    """Candidates and validation points are unscrambled Halton points, so refinement is deterministic."""

    tolerance: float = 0.005  # stop when the worst candidate error (range-normalised) is below this
    max_pseudo_examples: int | None = None  # None: half the example count, at least 8
    candidates_per_dimension: int = 64
    newton_iterations: int = 6
    min_separation: float = 0.25  # fraction of the median example spacing a pseudo-example keeps from others

    def to_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass
class RefineResult:
    weights: CardinalWeights
    pseudo_points: np.ndarray  # (m, d)
    pseudo_weights: np.ndarray  # (m, n)
    report: dict = field(default_factory=dict)


def halton_points(lo: np.ndarray, hi: np.ndarray, count: int, skip: int = 0) -> np.ndarray:
    """`count` low-discrepancy points in the box [lo, hi] (dimensions with lo == hi stay fixed)."""
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    sampler = qmc.Halton(d=lo.size, scramble=False)
    if skip:
        sampler.fast_forward(skip)
    return lo + sampler.random(count) * (hi - lo)


def parameter_errors(realised: np.ndarray, target: np.ndarray, kept: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Euclidean norm of the realised-minus-requested parameters, each varying dimension divided by its range."""
    return np.linalg.norm((realised[..., kept] - target[..., kept]) / scale, axis=-1)


def solve_realising_point(
    weights: CardinalWeights, realised: Realised, target: np.ndarray, iterations: int
) -> tuple[np.ndarray, float]:
    """The p' whose blend realises `target` (Newton with a finite-difference Jacobian); -> (p', its error)."""
    kept, scale = weights.kept, weights.scale
    dk = int(kept.sum())
    x = target.copy()
    h = 1e-4 * scale
    best_x, best_err = x.copy(), np.inf
    for _ in range(iterations + 1):
        probes = np.repeat(x[None], dk + 1, axis=0)
        probes[1:, kept] += np.diag(h)
        got = realised(weights(probes))
        err = parameter_errors(got[0], target, kept, scale)
        if err < best_err:
            best_x, best_err = x.copy(), float(err)
        elif err > 2 * best_err:  # diverging: go back halfway
            x = 0.5 * (x + best_x)
            continue
        if err < 1e-9:
            break
        jac = ((got[1:, kept] - got[0, kept]) / h[:, None]).T  # d(realised)/d(p'), (d', d')
        step = np.linalg.lstsq(jac, target[kept] - got[0, kept], rcond=None)[0]
        x = x.copy()
        x[kept] += step
    return best_x, best_err


def _stats(errors: np.ndarray) -> tuple[float, float]:
    return float(errors.max()), float(errors.mean())


def refine(
    points: np.ndarray,
    realised: Realised,
    domain_lo: np.ndarray,
    domain_hi: np.ndarray,
    settings: RefineSettings | None = None,
    *,
    names=None,
    dimension_names=None,
    fit: Callable[..., CardinalWeights] = CardinalWeights.fit,
) -> RefineResult:
    """Greedy refinement: while the worst candidate's error exceeds the tolerance and the budget lasts,
    insert a pseudo-example there with w* = w(p') where blend(w(p')) measures as the candidate, and refit.

    Errors before/after are reported on validation points distinct from the candidates.
    """
    settings = settings or RefineSettings()
    p = np.asarray(points, dtype=float)
    n, d = p.shape
    base = fit(p, names=names, dimension_names=dimension_names)
    kept, scale = base.kept, base.scale
    dk = int(kept.sum())
    fixed = p[0].copy()
    lo = np.where(kept, np.minimum(domain_lo, p.min(axis=0)), fixed)
    hi = np.where(kept, np.maximum(domain_hi, p.max(axis=0)), fixed)
    budget = settings.max_pseudo_examples
    budget = max(8, n // 2) if budget is None else int(budget)
    count = max(16, settings.candidates_per_dimension * max(dk, 1))
    candidates = halton_points(lo, hi, count, skip=1)  # skip the box corner, usually an example
    validation = halton_points(lo, hi, count, skip=1 + count)

    def errors(w: CardinalWeights, x: np.ndarray) -> np.ndarray:
        return parameter_errors(realised(w(x)), x, kept, scale)

    def scaled(x):
        return (x[..., kept] - base.lo) / scale

    spacing = np.sort(np.linalg.norm(scaled(p)[:, None] - scaled(p)[None], axis=-1), axis=1)
    min_sep = settings.min_separation * float(np.median(spacing[:, 1])) if n > 1 else 0.0

    current = base
    cand_err = errors(current, candidates)
    valid_before = errors(current, validation)
    cand_before = cand_err.copy()
    blocked = np.zeros(count, dtype=bool)
    pseudo_points = np.zeros((0, d))
    pseudo_weights = np.zeros((0, n))
    history = [float(cand_err.max())]
    attempts = 0
    while dk and pseudo_points.shape[0] < budget and attempts < 4 * budget:
        open_err = np.where(blocked, -np.inf, cand_err)
        i = int(np.argmax(open_err))
        if not open_err[i] > settings.tolerance:
            break
        all_points = np.vstack([p, pseudo_points])
        if np.linalg.norm(scaled(all_points) - scaled(candidates[i]), axis=-1).min() < min_sep:
            blocked[i] = True
            continue
        attempts += 1
        target = candidates[i]
        p_prime, achieved = solve_realising_point(current, realised, target, settings.newton_iterations)
        if not achieved < 0.5 * cand_err[i]:  # the blend cannot realise this point better: leave it
            blocked[i] = True
            continue
        w_star = current(p_prime)
        trial = fit(
            np.vstack([all_points, target]),
            np.vstack([np.eye(n), pseudo_weights, w_star]),
            names=names,
            dimension_names=dimension_names,
            example_count=n,
        )
        trial_err = errors(trial, candidates)
        blocked[i] = True
        # keep only insertions that do not make the worst case worse (radii of neighbours shrink)
        if not (trial_err.max() <= cand_err.max() and trial_err.mean() < cand_err.mean()):
            continue
        pseudo_points = np.vstack([pseudo_points, target])
        pseudo_weights = np.vstack([pseudo_weights, w_star])
        current, cand_err = trial, trial_err
        history.append(float(cand_err.max()))
    valid_after = errors(current, validation)
    unit_before = np.abs(realised(base(validation)) - validation).max(axis=0)
    unit_after = np.abs(realised(current(validation)) - validation).max(axis=0)
    mb, ab = _stats(valid_before)
    ma, aa = _stats(valid_after)
    cmb, cab = _stats(cand_before)
    cma, caa = _stats(cand_err)
    report = {
        "error_unit": "range-normalised parameter distance",
        "max_error_before": mb,
        "max_error_after": ma,
        "mean_error_before": ab,
        "mean_error_after": aa,
        "candidate_max_error_before": cmb,
        "candidate_max_error_after": cma,
        "candidate_mean_error_before": cab,
        "candidate_mean_error_after": caa,
        "max_abs_error_before": unit_before.tolist(),  # per parameter, in its own unit
        "max_abs_error_after": unit_after.tolist(),
        "pseudo_example_count": int(pseudo_points.shape[0]),
        "candidate_count": int(count),
        "validation_count": int(count),
        "worst_candidate_history": history,
        "domain": {"lo": lo.tolist(), "hi": hi.tolist()},
    }
    return RefineResult(current, pseudo_points, pseudo_weights, report)
