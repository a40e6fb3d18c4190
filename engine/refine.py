"""Pseudo-example refinement (SEED §5): insert points whose target weights make the blend realise them."""

# Generic over the motion family: it sees only parameter points, a fitted CardinalWeights and a
# `realised(weights (C, n)) -> parameters (C, d)` function that blends and measures.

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
    max_pseudo_examples: int | None = None  # None: as many as there are examples, at least 8
    candidates_per_dimension: int = 128
    newton_iterations: int = 6
    min_separation: float = 0.25  # fraction of the median example spacing a pseudo-example keeps from others
    batch: int = 16  # pseudo-examples inserted per refit (halved when a batch makes the worst case worse)
    max_rounds: int = 40
    patience: int = 4  # stop after this many rejected rounds in a row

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


def solve_realising_points(
    weights: CardinalWeights, realised: Realised, targets: np.ndarray, iterations: int
) -> tuple[np.ndarray, np.ndarray]:
    """For each target (B, d), the p' whose blend realises it: Newton steps with a finite-difference Jacobian,
    all targets in one batch; -> (best p' (B, d), its error (B,))."""
    kept, scale = weights.kept, weights.scale
    targets = np.atleast_2d(np.asarray(targets, dtype=float))
    b, d = targets.shape
    dk = int(kept.sum())
    h = 1e-4 * scale
    offsets = np.zeros((dk + 1, d))
    offsets[1:, kept] = np.diag(h)
    x = targets.copy()
    best_x, best_err = x.copy(), np.full(b, np.inf)
    for _ in range(iterations + 1):
        probes = x[:, None, :] + offsets  # (B, dk+1, d)
        got = realised(weights(probes.reshape(-1, d))).reshape(b, dk + 1, -1)
        err = parameter_errors(got[:, 0], targets, kept, scale)
        better = err < best_err
        best_x[better], best_err[better] = x[better], err[better]
        if np.all(best_err < 1e-9):
            break
        jac = np.swapaxes((got[:, 1:][..., kept] - got[:, :1][..., kept]) / h[None, :, None], 1, 2)  # (B, dk, dk)
        residual = targets[:, kept] - got[:, 0][:, kept]
        step = np.einsum("bij,bj->bi", np.linalg.pinv(jac), residual)
        # from a point worse than the best so far, step halfway back instead (damping)
        x = np.where(better[:, None], x, 0.5 * (x + best_x))
        x[:, kept] += np.where(better[:, None], step, 0.0)
    return best_x, best_err


def solve_realising_point(weights: CardinalWeights, realised: Realised, target: np.ndarray, iterations: int):
    """Single-target form of `solve_realising_points`; -> (p', its error)."""
    x, err = solve_realising_points(weights, realised, np.asarray(target, dtype=float)[None], iterations)
    return x[0], float(err[0])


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
    budget = max(8, n) if budget is None else int(budget)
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
    batch = max(1, settings.batch)
    rounds = rejected = 0
    skipped = {"too_close": 0, "unrealisable": 0, "made_worse": 0}
    while dk and pseudo_points.shape[0] < budget and rounds < settings.max_rounds and rejected < settings.patience:
        rounds += 1
        # the worst open candidates, each far enough from every point and from each other
        taken = scaled(np.vstack([p, pseudo_points]))
        chosen = []
        for i in np.argsort(-np.where(blocked, -np.inf, cand_err), kind="stable"):
            if blocked[i] or not cand_err[i] > settings.tolerance or len(chosen) >= min(batch, budget - len(pseudo_points)):
                break
            if np.linalg.norm(taken - scaled(candidates[i]), axis=-1).min() < min_sep:
                blocked[i] = True
                skipped["too_close"] += 1
                continue
            chosen.append(i)
            taken = np.vstack([taken, scaled(candidates[i])])
        if not chosen:
            break
        chosen = np.array(chosen)
        p_prime, achieved = solve_realising_points(current, realised, candidates[chosen], settings.newton_iterations)
        useful = achieved < 0.5 * cand_err[chosen]  # else the blend cannot realise this point better: leave it
        blocked[chosen[~useful]] = True
        skipped["unrealisable"] += int((~useful).sum())
        if not useful.any():
            continue
        targets = candidates[chosen[useful]]
        w_star = current(p_prime[useful])
        trial = fit(
            np.vstack([p, pseudo_points, targets]),
            np.vstack([np.eye(n), pseudo_weights, w_star]),
            names=names,
            dimension_names=dimension_names,
            example_count=n,
            linear_from=base,
        )
        trial_err = errors(trial, candidates)
        # keep only insertions that do not make the worst case worse; on a rejected batch retry smaller
        if not (trial_err.max() <= cand_err.max() and trial_err.mean() < cand_err.mean()):
            rejected += 1
            if batch > 1:
                batch = max(1, batch // 2)
            else:
                blocked[chosen] = True
                skipped["made_worse"] += len(chosen)
            continue
        blocked[chosen] = True
        rejected = 0
        pseudo_points = np.vstack([pseudo_points, targets])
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
        "rounds": rounds,
        "skipped_candidates": skipped,
        "domain": {"lo": lo.tolist(), "hi": hi.tolist()},
    }
    return RefineResult(current, pseudo_points, pseudo_weights, report)
