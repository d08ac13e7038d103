"""Contact episodes from the per-substep force log, and the eq. 10 prediction."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from nullimpact.model import Model


@dataclass(frozen=True)
class Episode:
    """One maximal run of substeps with the end-effector in the wall."""

    t_onset: float  # s, first substep in contact
    peak_force: float  # N, largest |F| sampled at substeps
    impulse: float  # N s, trapezoidal ∫|F| dt
    duration: float  # s, time in contact
    pre_impact_speed: float  # m/s, |ṗ| at the substep before onset
    pre_impact_normal_speed: float  # m/s, ṗ·(−n_w)
    index_normal_at_onset: float  # m(q; n_w)
    index_velocity_at_onset: float  # m(q; v)
    predicted_impulse: float  # eq. 10 with e = 1: 2 v_n μ, μ = 1/(nᵀΛ⁻¹n) (a body region: 1/(nᵀΛ⁻¹n + 1/m_H))
    predicted_peak: float  # v_n √(K_s μ)

    def to_dict(self) -> dict:
        return asdict(self)


def row_norm(a: np.ndarray) -> np.ndarray:
    """Euclidean norm of each row (2 or 3 columns; the planar case keeps np.hypot's exact values)."""
    return np.hypot(a[:, 0], a[:, 1]) if a.shape[1] == 2 else np.sqrt(np.einsum("ij,ij->i", a, a))


def contact_runs(force_norm: np.ndarray, threshold: float) -> list[tuple[int, int]]:
    """[start, stop) index ranges where |F| > 0, keeping those whose peak reaches `threshold`."""
    inside = force_norm > 0
    edges = np.diff(np.concatenate([[0], inside.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return [(int(a), int(b)) for a, b in zip(starts, stops, strict=False) if force_norm[a:b].max() >= threshold]


def find_episodes(
    model: Model,
    t: np.ndarray,
    sub: np.ndarray,
    wall_normal: np.ndarray,
    stiffness: float,
    direction: np.ndarray,
    threshold: float,
    partner_inv_mass: float = 0.0,
) -> list[Episode]:
    """Measure every contact episode of a run (rows of `sub` per `model.substep_layout`).

    The predictions are those of a collision with the wall of `stiffness` (N/m): a fixed one, or
    a body region of mass 1/`partner_inv_mass` that recoils (the two-body model: the arm's
    reflected mass in series with the region's, 1/μ = nᵀΛ⁻¹n + 1/m_H)."""
    offs = model.substep_layout.offsets()
    n = model.n
    force = sub[:, slice(*offs["force"])]
    fnorm = row_norm(force)
    h = t[1] - t[0] if t.size > 1 else 0.0
    inward = -np.asarray(wall_normal, float)
    out = []
    for a, b in contact_runs(fnorm, threshold):
        before = max(a - 1, 0)
        q, qd = sub[before, :n], sub[before, n : 2 * n]
        pdot = model.jacobian(q) @ qd
        vn = float(pdot @ inward)
        q_on = sub[a, :n]
        mn = model.index(q_on, inward)
        inv_n = model.index(q, inward) + partner_inv_mass  # 1/μ: nᵀΛ⁻¹n just before impact (+ 1/m_H)
        seg = np.concatenate([[fnorm[before]] if a > 0 else [0.0], fnorm[a:b], [fnorm[b]] if b < fnorm.size else [0.0]])
        out.append(
            Episode(
                t_onset=float(t[a]),
                peak_force=float(fnorm[a:b].max()),
                impulse=float(np.trapezoid(seg, dx=h)) if hasattr(np, "trapezoid") else float(np.trapz(seg, dx=h)),  # type: ignore[attr-defined]  # numpy < 2 fallback; gone from numpy 2.4's stubs
                duration=float((b - a) * h),
                pre_impact_speed=float(row_norm(pdot[None, :])[0]),
                pre_impact_normal_speed=vn,
                index_normal_at_onset=float(mn),
                index_velocity_at_onset=float(model.index(q_on, direction)),
                predicted_impulse=float(2.0 * vn / inv_n),
                predicted_peak=float(vn * np.sqrt(stiffness / inv_n)),
            )
        )
    return out
