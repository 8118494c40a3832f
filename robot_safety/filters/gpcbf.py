"""GPCBF (Castañeda et al. 2021): CBF plus the GP chance constraint (21), as an SOCP."""

from __future__ import annotations

import numpy as np

from robot_safety.filters.base import BarrierFilter, StepRecord
from robot_safety.filters.gp_residual import GPResidual


class GPTermsMixin:
    """GP mean/variance terms and episodic learning for a :class:`BarrierFilter`."""

    is_socp = True
    learns = True
    residual: GPResidual
    theta_hat: np.ndarray

    def gp_terms(self, s: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
        """``mu = m^T [1, u]`` and ``beta |R [1, u]|`` of the residual posterior."""
        pred, beta = self.residual.predict(s)
        return pred.mean, beta, pred.chol

    def theta_ref(self) -> np.ndarray:
        """Parameters the residual is defined against."""
        raise NotImplementedError

    def end_episode(self, records: list[StepRecord], dt: float, rng: np.random.Generator,
                    ) -> dict[str, object]:
        """Add the episode's data (Remark 4.1)."""
        return self.residual.learn(records, dt, self.theta_ref(), rng)

    def learning_exhausted(self) -> bool:
        """No data can be added any more (``gp.max_points``)."""
        return self.residual.status != "learning"

    def arrays(self) -> dict[str, np.ndarray]:
        """Posterior slice over penetration (Fig. 3): ``xdot = 0`` and the model's static input.

        ``u = theta_ref^T [x, 0]`` is the input that holds the model at rest at ``x``; the
        slice is ``Delta_hat(x, 0, u)`` with its standard deviation, ``x`` from 0 to 1.2 times
        the largest penetration in the data (at least 15 mm).
        """
        gp = self.residual.gp
        x_max = max(0.015, 1.2 * float(np.max(gp.S[:, 0]))) if gp.n_points else 0.015
        x = np.linspace(0.0, x_max, 121)
        u = float(self.theta_ref()[0]) * x
        mu, sd = gp.predict_batch(np.column_stack([x, np.zeros_like(x)]), u)
        return {"gp_slice_x": x, "gp_slice_u": u, "gp_slice_mu": mu, "gp_slice_sigma": sd}

    def gp_stats(self) -> dict[str, object]:
        """GP numbers for the summary."""
        gp = self.residual.gp
        return {"gp_points": gp.n_points, "beta": self.residual.beta,
                "beta_mode": self.residual.cfg.beta_mode,
                "learning_status": self.residual.status,
                "gp_amplitudes": list(gp.amplitudes),
                "gp_information_gain": gp.information_gain()}


class GPCBF(GPTermsMixin, BarrierFilter):
    """``dh/ds (f + F theta_0 + g u) + mu - beta sigma + alpha h >= 0`` (GPCBF-SOCP)."""

    name = "gpcbf"

    def __init__(self, *args: object, residual: GPResidual, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self.residual = residual

    def theta_ref(self) -> np.ndarray:
        """The fixed model: the residual holds all parametric and structural error (eq. 14)."""
        return self.theta0

    def stats(self) -> dict[str, object]:
        """GP numbers."""
        return self.gp_stats()
