"""Adam for the grid table that only ever touches the rows a step's gradient reached.

``embedding_bag(..., sparse=True)`` gives an uncoalesced sparse gradient: row indices with
duplicates. Instead of sorting them (what ``torch.optim.SparseAdam`` does to coalesce), the
values are summed into a persistent dense buffer and the touched rows found with a flag array;
moments, the update and the buffer's reset then cost only as much as the touched rows.
Bias correction is global (per step), as in plain Adam.
"""

from __future__ import annotations

import numpy as np
import torch

__all__ = ["RowAdam", "GridAdam"]


class RowAdam:
    """Adam over the rows a sparse gradient touched; moments of a row live side by side."""

    def __init__(self, param: torch.nn.Parameter, lr: float, betas=(0.9, 0.99), eps: float = 1e-15):
        self.lr = lr
        self.b1, self.b2 = betas
        self.eps = eps
        self.reset(param)

    def reset(self, param: torch.nn.Parameter) -> None:
        """Start over on a (possibly resized) parameter."""
        self.param = param
        n, c = param.shape
        self.c = c
        dev = param.device
        self.state = torch.zeros(n, 2 * c, device=dev)  # [m | v]
        self.buf = torch.zeros(n, c, device=dev)
        self.flag = torch.zeros(n, dtype=torch.bool, device=dev)
        self.t = 0

    @torch.no_grad()
    def step(self) -> int:
        g = self.param.grad
        if g is None:
            return 0
        self.param.grad = None
        if g.is_sparse:
            idx, vals = g._indices()[0], g._values()
            self.buf.index_add_(0, idx, vals)
            self.flag[idx] = True
            rows = self.flag.nonzero().squeeze(1)
            self.flag[rows] = False
            grad = self.buf[rows]
            self.buf[rows] = 0
        else:
            rows = (g != 0).any(1).nonzero().squeeze(1)
            grad = g[rows]
        self.t += 1
        st = self.state[rows]
        m, v = st[:, : self.c], st[:, self.c :]
        m.mul_(self.b1).add_(grad, alpha=1 - self.b1)
        v.mul_(self.b2).addcmul_(grad, grad, value=1 - self.b2)
        self.state[rows] = st
        c1 = 1 - self.b1**self.t
        c2 = 1 - self.b2**self.t
        self.param.data.index_add_(0, rows, (m / c1) / ((v / c2).sqrt() + self.eps), alpha=-self.lr)
        return len(rows)


class GridAdam:
    """Adam for a :class:`.field.GridField`'s two tables, whichever backend filled the grads."""

    def __init__(self, field, lr_density: float, lr_colour: float, betas=(0.9, 0.99), eps: float = 1e-15,
                 tv_density: float = 0.0, tv_colour: float = 0.0):
        self.field = field
        self.lr_density, self.lr_colour = lr_density, lr_colour
        self.tv_density, self.tv_colour = tv_density, tv_colour
        self.betas, self.eps = betas, eps
        self.reset()

    def reset(self) -> None:
        f = self.field
        if f.backend == "numba":
            n = f.res**3
            self.m_d, self.v_d = np.zeros((n, 1), np.float32), np.zeros((n, 1), np.float32)
            nc = f.colour.shape[1]
            self.m_c, self.v_c = np.zeros((n, nc), np.float32), np.zeros((n, nc), np.float32)
            self.t = 0
        else:
            self.rows_d = RowAdam(f.density, self.lr_density, self.betas, self.eps)
            self.rows_c = RowAdam(f.colour, self.lr_colour, self.betas, self.eps)

    def state_dict(self) -> dict:
        """The moments and step counts, one layout for both backends (a run saved on the CPU
        resumes on a GPU): per table ``m``, ``v`` (rows x channels) and ``t``."""
        if self.field.backend == "numba":
            return {"t_d": self.t, "t_c": self.t, "m_d": torch.from_numpy(self.m_d.copy()),
                    "v_d": torch.from_numpy(self.v_d.copy()), "m_c": torch.from_numpy(self.m_c.copy()),
                    "v_c": torch.from_numpy(self.v_c.copy())}
        out = {}
        for k, rows in (("d", self.rows_d), ("c", self.rows_c)):
            st = rows.state.detach().cpu()
            out.update({f"t_{k}": rows.t, f"m_{k}": st[:, : rows.c].clone(), f"v_{k}": st[:, rows.c :].clone()})
        return out

    def load_state_dict(self, state: dict) -> None:
        f = self.field
        if tuple(state["m_d"].shape) != (f.res**3, 1) or state["m_c"].shape[0] != f.res**3:
            raise ValueError(f"optimiser state for {state['m_d'].shape[0]} grid rows, the field has {f.res**3}")
        if f.backend == "numba":
            self.t = int(state["t_d"])
            for k in ("m_d", "v_d", "m_c", "v_c"):
                getattr(self, k)[...] = state[k].numpy()
            return
        for k, rows in (("d", self.rows_d), ("c", self.rows_c)):
            rows.t = int(state[f"t_{k}"])
            rows.state.copy_(torch.cat([state[f"m_{k}"], state[f"v_{k}"]], 1).to(rows.state.device))

    @torch.no_grad()
    def step(self) -> None:
        f = self.field
        if f.backend != "numba":
            if self.tv_density or self.tv_colour:
                _tv_into_grad(f.density, f.res, self.tv_density)
                _tv_into_grad(f.colour, f.res, self.tv_colour)
            self.rows_d.lr, self.rows_c.lr = self.lr_density, self.lr_colour
            self.rows_d.step()
            self.rows_c.step()
            return
        from . import _kernels

        sink = f.grad_sink
        if sink is None:
            return
        self.t += 1
        b1, b2 = self.betas
        c1, c2 = 1 - b1**self.t, 1 - b2**self.t
        rows = np.flatnonzero(sink.flag)
        _kernels.adam_rows(f.density.data.numpy(), sink.density, self.m_d, self.v_d, rows, sink.flag,
                           self.lr_density, b1, b2, self.eps, c1, c2, False, f.res, self.tv_density)
        _kernels.adam_rows(f.colour.data.numpy(), sink.colour, self.m_c, self.v_c, rows, sink.flag,
                           self.lr_colour, b1, b2, self.eps, c1, c2, True, f.res, self.tv_colour)


def _tv_into_grad(param: torch.nn.Parameter, res: int, weight: float) -> None:
    """A total-variation diffusion step at the rows a sparse gradient touched (torch backend)."""
    g = param.grad
    if g is None or weight <= 0:
        return
    g = g.coalesce()
    rows = g.indices()[0]
    p = param.detach()
    ix, iy, iz = rows // (res * res), (rows // res) % res, rows % res
    acc = torch.zeros(len(rows), p.shape[1], device=p.device)
    for coord, stride in ((ix, res * res), (iy, res), (iz, 1)):
        for sign in (-1, 1):
            ok = (coord + sign >= 0) & (coord + sign < res)
            nb = torch.where(ok, rows + sign * stride, rows)
            acc += (p[rows] - p[nb]) * ok[:, None]
    with torch.no_grad():
        param.data[rows] -= weight * acc  # a diffusion step, outside Adam (see _kernels.adam_rows)
