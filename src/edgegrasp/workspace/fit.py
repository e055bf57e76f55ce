"""Piecewise-polynomial least-squares fits of the boundary in polar form, rho(alpha) (step 4).

Boundary points (alpha, rho) of one layer and kind are fitted by ordinary least squares, one
polynomial per angular piece. Each piece is parameterised on t in [-1, 1] across its arc, which keeps
the normal equations well conditioned; coefficients are reported in t and, for the paper's notation,
in alpha itself.

- ``paper`` preset: the paper's three pieces, degree 4 on [0, pi/2), linear on [pi/2, 3 pi/2),
  degree 5 on [3 pi/2, 2 pi).
- ``auto`` (default): breakpoints from multiples of 2 pi / candidate_breakpoints (cyclic, 1 to
  max_pieces pieces) and a degree 0..max_degree per piece, chosen by held-out error: every
  ``holdout_every``-th point (in angle order) is held out, each candidate is fitted on the rest, and
  the partition with the smallest held-out squared error wins (within 2 %, the one with fewer
  coefficients). The chosen pieces are then refitted on all points.
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass

import numpy as np

TWO_PI = 2 * math.pi
PAPER_PIECES = ((0.0, math.pi / 2, 4), (math.pi / 2, math.pi, 1), (3 * math.pi / 2, math.pi / 2, 5))


@dataclass(frozen=True)
class FitConfig:
    candidate_breakpoints: int = 8
    max_pieces: int = 4
    max_degree: int = 5
    holdout_every: int = 4
    tie_tolerance: float = 0.02


@dataclass(frozen=True)
class Piece:
    """rho(alpha) = sum_k coef_t[k] t^k on alpha in [start, start + length) (cyclic), with
    t = 2 (alpha - start) / length - 1. Empty pieces (no points) have degree -1 and no coefficients."""

    start_rad: float
    length_rad: float
    degree: int
    coef_t: tuple[float, ...]
    n_points: int

    def contains(self, alpha: np.ndarray) -> np.ndarray:
        return np.mod(alpha - self.start_rad, TWO_PI) < self.length_rad

    def evaluate(self, alpha: np.ndarray) -> np.ndarray:
        t = 2 * np.mod(alpha - self.start_rad, TWO_PI) / self.length_rad - 1
        if self.degree < 0:
            return np.full(np.shape(alpha), np.nan)
        return np.polynomial.polynomial.polyval(t, np.array(self.coef_t))

    def coef_alpha(self) -> list[float]:
        """Coefficients in powers of alpha (low to high), alpha unwrapped on [start, start + length)."""
        if self.degree < 0:
            return []
        # t = a * alpha + b
        a = 2 / self.length_rad
        b = -2 * self.start_rad / self.length_rad - 1
        poly = np.polynomial.Polynomial(np.array(self.coef_t))
        return [float(c) for c in poly(np.polynomial.Polynomial([b, a])).coef]

    def to_json_dict(self) -> dict[str, object]:
        return {
            "start_rad": self.start_rad,
            "end_rad": self.start_rad + self.length_rad,
            "degree": self.degree,
            "coef_t_low_to_high": list(self.coef_t),
            "coef_alpha_low_to_high": self.coef_alpha(),
            "n_points": self.n_points,
        }


@dataclass(frozen=True)
class CurveFit:
    """The fitted boundary of one layer and kind. Errors in metres over the fitted (non-pseudo) points."""

    method: str
    pieces: tuple[Piece, ...]
    n_points: int
    rms_m: float
    max_m: float
    heldout_rms_m: float

    def evaluate(self, alpha: np.ndarray) -> np.ndarray:
        """rho (m) at angles alpha (rad); nan where no piece has data."""
        alpha = np.asarray(alpha, dtype=float)
        out = np.full(alpha.shape, np.nan)
        for p in self.pieces:
            m = p.contains(alpha)
            out[m] = p.evaluate(alpha[m])
        return out

    def to_json_dict(self) -> dict[str, object]:
        return {
            "method": self.method,
            "n_points": self.n_points,
            "rms_mm": 1e3 * self.rms_m,
            "max_mm": 1e3 * self.max_m,
            "heldout_rms_mm": 1e3 * self.heldout_rms_m,
            "pieces": [p.to_json_dict() for p in self.pieces],
        }


def _vander(t: np.ndarray, degree: int) -> np.ndarray:
    """Columns 1, t, ..., t^degree (by repeated products: float pow is slow)."""
    V = np.empty((*np.shape(t), degree + 1))
    V[..., 0] = 1.0
    for k in range(1, degree + 1):
        V[..., k] = V[..., k - 1] * t
    return V


def _lstsq(t: np.ndarray, y: np.ndarray, degree: int) -> np.ndarray:
    coef, *_ = np.linalg.lstsq(_vander(t, degree), y, rcond=None)
    return coef  # type: ignore[no-any-return]


def _t_of(alpha: np.ndarray, start: float, length: float) -> np.ndarray:
    return 2 * np.mod(alpha - start, TWO_PI) / length - 1


def _fit_pieces(alpha: np.ndarray, rho: np.ndarray, spec: list[tuple[float, float, int]]) -> tuple[Piece, ...]:
    pieces = []
    for start, length, degree in spec:
        m = np.mod(alpha - start, TWO_PI) < length
        n = int(m.sum())
        if n == 0 or degree < 0:
            pieces.append(Piece(start, length, -1, (), n))
            continue
        d = min(degree, n - 1)
        coef = _lstsq(_t_of(alpha[m], start, length), rho[m], d)
        pieces.append(Piece(start, length, d, tuple(float(c) for c in coef), n))
    return tuple(pieces)


def _errors(fit_pieces: tuple[Piece, ...], alpha: np.ndarray, rho: np.ndarray) -> np.ndarray:
    pred = np.full(len(alpha), np.nan)
    for p in fit_pieces:
        m = p.contains(alpha)
        pred[m] = p.evaluate(alpha[m])
    return pred - rho


def _heldout_rms(alpha: np.ndarray, rho: np.ndarray, spec: list[tuple[float, float, int]], every: int) -> float:
    test = np.arange(len(alpha)) % every == every - 1
    if not test.any() or test.all():
        return math.nan
    pieces = _fit_pieces(alpha[~test], rho[~test], spec)
    e = _errors(pieces, alpha[test], rho[test])
    e = e[np.isfinite(e)]
    return float(np.sqrt(np.mean(e * e))) if len(e) else math.nan


def _finish(
    method: str, alpha: np.ndarray, rho: np.ndarray, spec: list[tuple[float, float, int]], every: int
) -> CurveFit:
    pieces = _fit_pieces(alpha, rho, spec)
    e = _errors(pieces, alpha, rho)
    e = e[np.isfinite(e)]
    rms = float(np.sqrt(np.mean(e * e))) if len(e) else math.nan
    mx = float(np.abs(e).max()) if len(e) else math.nan
    return CurveFit(method, pieces, len(alpha), rms, mx, _heldout_rms(alpha, rho, spec, every))


def fit_paper(alpha: np.ndarray, rho: np.ndarray, cfg: FitConfig | None = None) -> CurveFit:
    """The paper's preset pieces and degrees."""
    cfg = cfg or FitConfig()
    order = np.argsort(alpha, kind="stable")
    return _finish("paper", alpha[order], rho[order], [tuple(p) for p in PAPER_PIECES], cfg.holdout_every)  # type: ignore[misc]


@functools.cache
def _partitions(M: int, max_pieces: int) -> tuple[np.ndarray, np.ndarray]:
    """Every cyclic partition of M candidate breakpoints into 1..max_pieces arcs, padded with -1:
    (breakpoint index, span in steps) per piece, arrays (n_partitions, max_pieces)."""
    bps, spans = [], []
    for n in range(1, max_pieces + 1):
        for b in itertools.combinations(range(M), n):
            s = [((b[(j + 1) % n] - b[j]) % M) or M for j in range(n)]
            bps.append(list(b) + [-1] * (max_pieces - n))
            spans.append(s + [1] * (max_pieces - n))
    return np.array(bps), np.array(spans)


def _arc_costs(
    a_tr: np.ndarray, r_tr: np.ndarray, a_te: np.ndarray, r_te: np.ndarray, starts: np.ndarray, M: int, D: int
) -> tuple[np.ndarray, np.ndarray]:
    """Held-out SSE of the best degree for every arc (start i, k steps of 2 pi / M), batched.

    Every arc's training rows are zero-weighted outside the arc (zero rows leave a least-squares
    solution unchanged), so one batched QR of the (arcs, n, D+1) Vandermonde stack serves all arcs,
    and its leading (d+1) blocks give the nested fits of every degree d <= D.
    Returns cost (M, M) and best degree (M, M); cost 0 / degree -1 for an arc with no points at all,
    inf where no degree can be fitted or judged.
    """
    arcs = [(i, k) for i in range(M) for k in range(1, M + 1)]
    st = np.array([starts[i] for i, _ in arcs])[:, None]
    ln = np.array([k * TWO_PI / M for _, k in arcs])[:, None]
    rel_tr, rel_te = np.mod(a_tr[None, :] - st, TWO_PI), np.mod(a_te[None, :] - st, TWO_PI)
    w_tr, w_te = rel_tr < ln, rel_te < ln
    t_tr, t_te = 2 * rel_tr / ln - 1, 2 * rel_te / ln - 1
    V = _vander(t_tr, D) * w_tr[..., None]
    Q, R = np.linalg.qr(V)
    qty = np.einsum("anj,an->aj", Q, r_tr * w_tr)
    n_tr, n_te = w_tr.sum(axis=1), w_te.sum(axis=1)
    Vte = _vander(t_te, D)
    cost_a = np.full(len(arcs), np.inf)
    deg_a = np.full(len(arcs), -1)
    eye = np.eye(D + 1)
    for d in range(D + 1):
        ok = (n_tr >= d + 2) & (n_te >= 1)
        if not ok.any():
            break
        Rd = np.where(ok[:, None, None], R[:, : d + 1, : d + 1], eye[: d + 1, : d + 1])
        coef = np.linalg.solve(Rd, qty[:, : d + 1, None])[..., 0]
        e = (np.einsum("anj,aj->an", Vte[..., : d + 1], coef) - r_te[None, :]) * w_te
        sse = np.where(ok, np.einsum("an,an->a", e, e), np.inf)
        better = sse < cost_a
        cost_a[better], deg_a[better] = sse[better], d
    empty = (n_tr == 0) & (n_te == 0)
    cost_a[empty], deg_a[empty] = 0.0, -1
    return cost_a.reshape(M, M), deg_a.reshape(M, M)


def fit_auto(alpha: np.ndarray, rho: np.ndarray, cfg: FitConfig | None = None) -> CurveFit:
    """Breakpoints and degrees chosen by held-out error (see the module docstring)."""
    cfg = cfg or FitConfig()
    order = np.argsort(alpha, kind="stable")
    alpha, rho = alpha[order], rho[order]
    M, D = cfg.candidate_breakpoints, cfg.max_degree
    test = np.arange(len(alpha)) % cfg.holdout_every == cfg.holdout_every - 1
    a_tr, r_tr, a_te, r_te = alpha[~test], rho[~test], alpha[test], rho[test]
    starts = np.arange(M) * (TWO_PI / M)
    cost, best_deg = _arc_costs(a_tr, r_tr, a_te, r_te, starts, M, D)
    bps, spans = _partitions(M, cfg.max_pieces)
    total = np.where(bps >= 0, cost[np.maximum(bps, 0), spans - 1], 0.0).sum(axis=1)
    degs = np.where(bps >= 0, best_deg[np.maximum(bps, 0), spans - 1], -1)
    n_coef = np.where(degs >= 0, degs + 1, 0).sum(axis=1)
    finite = np.isfinite(total)
    if not finite.any():
        return fit_paper(alpha, rho, cfg)
    lowest = total[finite].min()
    near = np.flatnonzero(finite & (total <= lowest * (1 + cfg.tie_tolerance) + 1e-18))
    pick = near[np.lexsort((total[near], n_coef[near]))[0]]  # fewest coefficients, then lowest error
    spec = [
        (float(starts[b]), int(k) * TWO_PI / M, int(best_deg[b, k - 1]))
        for b, k in zip(bps[pick], spans[pick], strict=True)
        if b >= 0
    ]
    return _finish("auto", alpha, rho, spec, cfg.holdout_every)
