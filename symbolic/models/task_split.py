"""Choose the KD-JSD split of a spatial arm by measurement (spatial.md, "Which split").

For every choice of m = 3 joints whose Jacobian columns form J_a, sample q uniformly within
the joint limits (continuous joints over [−π, π]) and take the median of 1/cond₂(J_a); the
split with the largest median wins. A split with a structurally singular J_a (Panda's and
iiwa's spherical shoulder, joints 1–3) scores 0.

20000 samples, not spatial.md's 2000: on the iiwa the two best splits ({1, 2, 4} and
{3, 4, 6}) differ by 0.004 in the median, and with 2000 samples the winner changes with the
seed (seeds 0–4: three to two); with 20000 it is {1, 2, 4} for every seed tried. It costs
about a second, once per build of a user's robot.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import casadi as ca
import numpy as np

from nullimpact.description.urdf_chain import TASK_DIM, SpatialChain
from nullimpact.symbolic.models.spatial import tool_jacobian

SAMPLES = 20000
SEED = 0


@dataclass(frozen=True)
class SplitScore:
    task_joints: tuple[int, ...]  # 0-based
    median_inverse_cond: float

    def label(self) -> str:
        """Joints counted from 1, as spatial.md reports them."""
        return "{" + ", ".join(str(i + 1) for i in self.task_joints) + "}"


def sample_configurations(chain: SpatialChain, samples: int = SAMPLES, seed: int = SEED) -> np.ndarray:
    """(samples, n) configurations uniform within the limits."""
    lower = np.where(np.isfinite(chain.lower), chain.lower, -np.pi)
    upper = np.where(np.isfinite(chain.upper), chain.upper, np.pi)
    return np.random.default_rng(seed).uniform(lower, upper, size=(samples, chain.n))


def score_splits(chain: SpatialChain, samples: int = SAMPLES, seed: int = SEED) -> list[SplitScore]:
    """Every split with its median 1/cond₂(J_a), best first."""
    q, J = tool_jacobian(chain)
    Q = sample_configurations(chain, samples, seed)
    # map() concatenates the samples' 3×n Jacobians horizontally: column j + n·k is (joint j, sample k)
    Js = np.array(ca.Function("J", [q], [J]).map(samples)(Q.T)).reshape(TASK_DIM, chain.n, samples, order="F")
    Js = np.transpose(Js, (2, 0, 1))  # (samples, 3, n)
    scores = []
    for split in combinations(range(chain.n), TASK_DIM):
        sv = np.linalg.svd(Js[:, :, list(split)], compute_uv=False)
        inv_cond = np.where(sv[:, 0] > 0, sv[:, -1] / np.where(sv[:, 0] > 0, sv[:, 0], 1.0), 0.0)
        scores.append(SplitScore(split, float(np.median(inv_cond))))
    return sorted(scores, key=lambda s: -s.median_inverse_cond)


def choose_task_joints(chain: SpatialChain, samples: int = SAMPLES, seed: int = SEED) -> tuple[int, ...]:
    """The split with the best median 1/cond₂(J_a) (ties: the first in lexicographic order)."""
    return score_splits(chain, samples, seed)[0].task_joints
