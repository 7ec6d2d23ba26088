"""Exact Gaussian-process regression for the held-offset learner's critic (episode return of (context, offset))."""

from __future__ import annotations

import numpy as np
import torch

#: Bounds of the length scales: context dims in [CONTEXT_LS_MIN, LS_MAX] (standardised context units), offset dims
#: in [min_offset_ls, LS_MAX] (actor units; the action box is 2 wide).
CONTEXT_LS_MIN, LS_MAX = 0.05, 20.0
KERNELS = ("shift", "relative")


class GP:
    """GP regression with an RBF kernel on a linear map ``P`` of the inputs (``k = sf² exp(-|P(x - x')|² / 2)``);
    hyperparameters by maximising the marginal likelihood (Adam, ``steps``), from each of ``inits`` (the best fit is
    kept).

    Inputs ``x`` (N, n_ctx + n_a): context c (the first ``n_ctx`` columns) and offset a (the rest); targets ``y``
    (N,), standardised. ``kernel="shift"``: distance² = |(c - c') / lc|² + |((a - a') - A (c - c')) / la|² with the
    shift map A (n_a, n_ctx) learned too (pulled towards ``prior_mean`` with ``prior_weight``) — a payoff that depends
    on the offset *relative to a linear function of the context* gets long length scales along that shift and short
    ones across it. ``kernel="relative"``: only the second term, with A fixed at ``inits[0]``. ``inits``: starting
    values of A (None: zeros).

    ``fit_idx`` (optional): the rows the hyperparameters are fitted on (the marginal likelihood's cost grows with the
    cube of their number); the posterior is then conditioned on *all* rows with those hyperparameters (one Cholesky
    factorisation). With every row (the default) this is the plain exact GP.
    """

    def __init__(self, x: np.ndarray, y: np.ndarray, kernel: str = "shift", n_ctx: int = 0, steps: int = 150,
                 lr: float = 0.05, inits: list[np.ndarray | None] | None = None, min_offset_ls: float = 0.05,
                 prior_mean: np.ndarray | None = None, prior_weight: float = 0.0,
                 fit_idx: np.ndarray | None = None):
        if kernel not in KERNELS:
            raise ValueError(f"GP kernel must be one of {KERNELS}, got {kernel!r}")
        if kernel == "relative" and not (inits and inits[0] is not None):
            raise ValueError("the relative kernel needs its fixed map as inits[0]")
        self.x = torch.as_tensor(x, dtype=torch.float64)
        y_all = torch.as_tensor(y, dtype=torch.float64)
        subset = fit_idx is not None and len(fit_idx) < len(y_all)
        xf, y = (self.x[fit_idx], y_all[fit_idx]) if subset else (self.x, y_all)
        self.kernel, self.n_ctx = kernel, n_ctx
        d = self.x.shape[1]
        n_a = d - n_ctx
        eye = torch.eye(len(y), dtype=torch.float64)
        best = None
        for a0 in (inits or [None]):
            log_ls = torch.zeros(d, dtype=torch.float64)  # length scales start at 1 (unit inputs)
            if kernel == "shift":
                log_ls[:n_ctx] = np.log(3.0)  # the context alone starts nearly ignored
            log_ls.requires_grad_(True)
            w = torch.zeros((n_a, n_ctx), dtype=torch.float64) if a0 is None \
                else torch.as_tensor(np.asarray(a0, np.float64).reshape(n_a, n_ctx)).clone()
            w.requires_grad_(kernel == "shift")  # "relative": the map stays at its start
            log_sf = torch.zeros((), dtype=torch.float64, requires_grad=True)
            log_sn = torch.tensor(np.log(0.3), dtype=torch.float64, requires_grad=True)
            params = [log_ls, log_sf, log_sn] + ([w] if kernel == "shift" else [])
            opt = torch.optim.Adam(params, lr=lr)
            for i in range(steps + 1):
                K = self._k(xf, xf, self._proj(log_ls, w), log_sf) + (torch.exp(2 * log_sn) + 1e-6) * eye
                L = torch.linalg.cholesky(K)
                alpha = torch.cholesky_solve(y[:, None], L)
                nll = 0.5 * (y[:, None] * alpha).sum() + torch.log(torch.diagonal(L)).sum()
                if prior_weight > 0 and prior_mean is not None:
                    nll = nll + prior_weight * ((w - torch.as_tensor(prior_mean, dtype=torch.float64)) ** 2).sum()
                if i == steps:
                    break
                opt.zero_grad()
                nll.backward()
                opt.step()
                with torch.no_grad():
                    log_ls[:n_ctx].clamp_(np.log(CONTEXT_LS_MIN), np.log(LS_MAX))
                    log_ls[n_ctx:].clamp_(np.log(min_offset_ls), np.log(max(LS_MAX, min_offset_ls)))
                    log_sn.clamp_(np.log(1e-3), np.log(2.0))
            if best is None or float(nll.detach()) < best[0]:  # keep the factorisation of the best start
                best = (float(nll.detach()), self._proj(log_ls, w).detach(), log_sf.detach(), w.detach(),
                        L.detach(), alpha.detach(), log_sn.detach())
        _, self.P, self.log_sf, self.w, self.L, self.alpha, log_sn = best
        if subset:  # condition on every row with the hyperparameters fitted on the subset
            with torch.no_grad():
                K = self._k(self.x, self.x, self.P, self.log_sf) \
                    + (torch.exp(2 * log_sn) + 1e-6) * torch.eye(len(y_all), dtype=torch.float64)
                self.L = torch.linalg.cholesky(K)
                self.alpha = torch.cholesky_solve(y_all[:, None], self.L)

    def _proj(self, log_ls, w):
        d = len(log_ls)
        k = self.n_ctx
        inv = torch.exp(-log_ls)
        bottom = torch.cat([-inv[k:, None] * w, torch.diag(inv[k:])], 1)
        if self.kernel == "relative":  # the offset relative to the map of the context, nothing else
            return bottom
        top = torch.cat([torch.diag(inv[:k]), torch.zeros((k, d - k), dtype=torch.float64)], 1)
        return torch.cat([top, bottom], 0)

    @staticmethod
    def _k(a, b, P, log_sf):
        d2 = (((a[:, None, :] - b[None, :, :]) @ P.T) ** 2).sum(-1)
        return torch.exp(2 * log_sf) * torch.exp(-0.5 * d2)

    @torch.no_grad()
    def predict(self, xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Posterior mean and std (standardised units) at inputs ``xs`` (M, d)."""
        xs = torch.as_tensor(xs, dtype=torch.float64)
        ks = self._k(xs, self.x, self.P, self.log_sf)
        mean = (ks @ self.alpha)[:, 0]
        v = torch.cholesky_solve(ks.T, self.L)
        var = torch.exp(2 * self.log_sf) - (ks * v.T).sum(-1)
        return mean.numpy(), torch.sqrt(var.clamp(min=1e-12)).numpy()

    # The fitted posterior, for a policy that acts without refitting.
    def state_dict(self) -> dict:
        return {"kernel": self.kernel, "n_ctx": self.n_ctx, **{k: getattr(self, k).clone()
                                                            for k in ("x", "P", "log_sf", "w", "L", "alpha")}}

    @classmethod
    def from_state(cls, s: dict) -> "GP":
        gp = cls.__new__(cls)
        gp.kernel, gp.n_ctx = s["kernel"], int(s["n_ctx"])
        for k in ("x", "P", "log_sf", "w", "L", "alpha"):
            setattr(gp, k, torch.as_tensor(s[k], dtype=torch.float64).clone())
        return gp
