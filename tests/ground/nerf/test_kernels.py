"""The fast paths agree with slow, obvious references."""

import numpy as np
import pytest
import torch

from flynerf.ground.nerf import _kernels
from flynerf.ground.nerf.field import FieldConfig, GridField
from flynerf.ground.nerf.grid import trilinear, trilinear_reference
from flynerf.ground.nerf.model import SceneNorm
from flynerf.ground.nerf.optim import GridAdam
from flynerf.ground.nerf.sampler import OccupancyGrid, SamplerConfig, sample_rays
from flynerf.ground.nerf.volume import composite, composite_reference


def test_embedding_bag_trilinear_matches_grid_sample():
    g = torch.Generator().manual_seed(0)
    for res, bound in ((9, 1.0), (17, 2.0)):
        grid = torch.randn(5, res, res, res, generator=g)
        table = grid.permute(1, 2, 3, 0).reshape(-1, 5).contiguous()
        x = (torch.rand(2000, 3, generator=g) * 2 - 1) * bound
        assert torch.allclose(trilinear(table, x, res, bound), trilinear_reference(grid, x, bound), atol=1e-5)


def _fields(backend_a="numba", backend_b="torch"):
    torch.manual_seed(1)
    a = GridField(FieldConfig(res_schedule=(12,), backend=backend_a, sh_degree=1), contracted=True)
    b = GridField(FieldConfig(res_schedule=(12,), backend=backend_b, sh_degree=1), contracted=True)
    with torch.no_grad():
        a.density.normal_()
        a.colour.normal_()
        b.density.copy_(a.density)
        b.colour.copy_(a.colour)
    return a, b


def test_numba_lookup_and_gradient_match_torch():
    a, b = _fields()
    x = torch.rand(500, 3) * 4 - 2
    d = torch.nn.functional.normalize(torch.randn(500, 3), dim=-1)
    a.train()
    b.train()
    sa, ca = a.query(x, d)
    sb, cb = b.query(x, d)
    assert torch.allclose(sa, sb, atol=1e-5) and torch.allclose(ca, cb, atol=1e-5)
    assert torch.allclose(a.density_only(x), sb, atol=1e-5)
    w = torch.randn(500, 4)
    (sa * w[:, 0] + (ca * w[:, 1:]).sum(1)).sum().backward()
    (sb * w[:, 0] + (cb * w[:, 1:]).sum(1)).sum().backward()
    gd = b.density.grad.to_dense().numpy()
    gc = b.colour.grad.to_dense().numpy()
    assert np.allclose(a.grad_sink.density, gd, atol=1e-4)
    assert np.allclose(a.grad_sink.colour, gc, atol=1e-4)
    assert np.array_equal(a.grad_sink.flag, (np.abs(gd).sum(1) + np.abs(gc).sum(1)) > 0)


def test_numba_lookup_gives_the_points_the_gradient_torch_does():
    """What a refined camera learns through: the points' gradient. Points beyond the grid's
    edge (|x| > 2 here, clamped) have none along that axis on either backend."""
    a, b = _fields()
    x = torch.rand(500, 3) * 4.4 - 2.2
    d = torch.nn.functional.normalize(torch.randn(500, 3), dim=-1)
    w = torch.randn(500, 4)
    grads = []
    for f in (a, b):
        f.train()
        xi = x.clone().requires_grad_()
        s, c = f.query(xi, d)
        (s * w[:, 0] + (c * w[:, 1:]).sum(1)).sum().backward()
        grads.append(xi.grad)
    assert torch.allclose(grads[0], grads[1], atol=1e-4)
    assert grads[0].abs().min(1).values[(x.abs() < 2).all(1)].gt(0).float().mean() > 0.95
    assert torch.equal(grads[0][x.abs() > 2], torch.zeros(int((x.abs() > 2).sum())))


def test_grid_adam_backends_agree():
    a, b = _fields()
    oa, ob = GridAdam(a, 0.3, 0.1), GridAdam(b, 0.3, 0.1)
    for step in range(3):
        x = torch.rand(300, 3) * 4 - 2
        d = torch.nn.functional.normalize(torch.randn(300, 3), dim=-1)
        for f, o in ((a, oa), (b, ob)):
            s, c = f.query(x, d)
            (s.sum() + c.sum()).backward()
            o.step()
    assert torch.allclose(a.density, b.density, atol=1e-4)
    assert torch.allclose(a.colour, b.colour, atol=1e-4)


@pytest.mark.parametrize("open_sky, inner_share", [(False, 0.5), (True, 0.5), (True, 0.75)])
def test_march_matches_torch_sampler(open_sky, inner_share):
    torch.manual_seed(2)
    occ = OccupancyGrid(20, 2.0)
    occ.occ = torch.rand(19, 19, 19) > 0.6
    o = torch.rand(64, 3) * 1.6 - 0.8
    d = torch.nn.functional.normalize(torch.randn(64, 3), dim=-1)
    cfg = SamplerConfig(n_outer=8, open_sky=open_sky)
    norm = SceneNorm((0.0, 0.0, 0.0), 1.0, True, (1.0, 1.0, 0.5), inner_share)
    gen_a, gen_b = torch.Generator().manual_seed(5), torch.Generator().manual_seed(5)
    s_torch = sample_rays(o, d, norm, occ, 20, cfg, gen_a, backend="torch")
    s_numba = sample_rays(o, d, norm, occ, 20, cfg, gen_b, backend="numba")
    # float64 (numba) and float32 (torch) arithmetic may put a point on the other side of a
    # cell boundary: the sample sets agree ray by ray except for such rare points
    assert abs(len(s_torch.t) - len(s_numba.t)) <= 0.02 * len(s_torch.t)
    same = 0
    for r in range(64):
        a, b = s_torch.ray_id == r, s_numba.ray_id == r
        if a.sum() == b.sum():
            same += 1
            assert torch.allclose(s_torch.t[a], s_numba.t[b], rtol=1e-3)  # t ~ 100: float32 in torch
            assert torch.allclose(s_torch.delta[a], s_numba.delta[b], rtol=1e-4)
            assert torch.allclose(s_torch.xg[a], s_numba.xg[b], atol=1e-4)
    assert same >= 60
    if open_sky:  # outside the box, nothing above its top (z = 0.5 here)
        for smp in (s_torch, s_numba):
            x = o[smp.ray_id] + d[smp.ray_id] * smp.t[:, None]
            outside = (x.abs() > torch.tensor([1.0, 1.0, 0.5]) + 1e-6).any(1)
            assert outside.any() and not (x[outside, 2] > 0.5 + 1e-4).any()


def test_ragged_composite_matches_dense_reference():
    g = torch.Generator().manual_seed(3)
    sigma = torch.rand(6, 50, generator=g) * 5
    delta = torch.rand(6, 50, generator=g) * 0.1
    ref = composite_reference(sigma, delta)
    rid = torch.arange(6).repeat_interleave(50)
    w = composite(sigma.reshape(-1), delta.reshape(-1), rid, 6).view(6, 50)
    assert torch.allclose(w, ref, atol=1e-5)


def test_adam_kernel_formula():
    p = np.zeros((3, 2), np.float32)
    buf = np.array([[1, -2], [0, 0], [0.5, 0.5]], np.float32)
    m, v = np.zeros_like(p), np.zeros_like(p)
    flag = np.array([True, False, True])
    n = _kernels.adam_rows(p, buf, m, v, np.flatnonzero(flag), flag, 0.1, 0.9, 0.99, 1e-15, 0.1, 0.01, True, 3, 0.0)
    # first Adam step moves every touched coordinate by lr against the gradient's sign
    assert n == 2
    assert np.allclose(p, [[-0.1, 0.1], [0, 0], [-0.1, -0.1]], atol=1e-5)
    assert not flag.any() and not buf.any()


def test_adam_sweep_chunks_keep_x_neighbours_out_of_a_same_parity_chunk():
    # the even chunks are swept at once, then the odd: a row's x-neighbour must never sit in
    # another chunk of its own parity, or two threads would write and read it together
    rng = np.random.default_rng(0)
    for res, n in ((5, 7), (16, 0), (16, 3), (40, 2000), (40, 60000)):
        rows = np.unique(rng.integers(0, res**3, n))
        starts = _kernels.adam_chunk_starts(rows, res, _kernels.ADAM_CHUNKS)
        assert starts[0] == 0 and starts[-1] == len(rows) and np.all(np.diff(starts) >= 0)
        chunk_of_slab = {}
        for k in range(len(starts) - 1):
            for r in rows[starts[k]:starts[k + 1]]:
                chunk_of_slab.setdefault(r // res**2, set()).add(k)
        assert all(len(ks) == 1 for ks in chunk_of_slab.values())
        owner = {s: ks.pop() for s, ks in chunk_of_slab.items()}
        for s, k in owner.items():
            for nb in (s - 1, s + 1):
                if nb in owner:
                    assert owner[nb] == k or abs(owner[nb] - k) == 1, (res, n, s, nb)


def test_adam_kernel_diffusion_is_the_documented_in_place_sweep():
    # every row touched, no gradient: the step is the diffusion alone, each row's from its
    # neighbours as the sweep left them (even chunks, then odd, each in row order)
    res, tv = 6, 0.1
    rng = np.random.default_rng(1)
    p = rng.standard_normal((res**3, 2)).astype(np.float32)
    want = p.astype(np.float64)
    buf, m, v = np.zeros_like(p), np.zeros_like(p), np.zeros_like(p)
    rows = np.arange(res**3)
    flag = np.ones(res**3, bool)
    starts = _kernels.adam_chunk_starts(rows, res, _kernels.ADAM_CHUNKS)
    order = [j for par in (0, 1) for k in range(par, len(starts) - 1, 2) for j in range(starts[k], starts[k + 1])]
    for r in order:
        ix, iy, iz = r // res**2, (r // res) % res, r % res
        nbs = [((ix + dx) * res + iy + dy) * res + iz + dz
               for dx, dy, dz in ((-1, 0, 0), (1, 0, 0), (0, -1, 0), (0, 1, 0), (0, 0, -1), (0, 0, 1))
               if 0 <= ix + dx < res and 0 <= iy + dy < res and 0 <= iz + dz < res]
        want[r] -= tv * sum(want[r] - want[nb] for nb in nbs)
    _kernels.adam_rows(p, buf, m, v, rows, flag, 0.1, 0.9, 0.99, 1e-15, 0.1, 0.01, True, res, tv)
    assert np.allclose(p, want, atol=1e-5)
    assert not flag.any()


def test_parallel_slot_scatter_adds_in_the_samples_order_whatever_the_threads():
    # the same sums, bit for bit, as one thread adding every sample in order (grid_backward over
    # the filled slots), for any number of slab shares; and every x-slab owned by one share
    rng = np.random.default_rng(2)
    res, bound, cap, n_rays = 20, 1.0, 12, 300
    counts = rng.integers(0, cap + 1, n_rays).astype(np.int64)
    xg = (rng.standard_normal((n_rays * cap, 3)) * 0.5).clip(-1.2, 1.2).astype(np.float32)
    g_d = rng.standard_normal(n_rays * cap).astype(np.float32)
    g_c = rng.standard_normal((n_rays * cap, 3)).astype(np.float32)
    filled = np.concatenate([r * cap + np.arange(c) for r, c in enumerate(counts)])
    want = (np.zeros((res**3, 1), np.float32), np.zeros((res**3, 3), np.float32), np.zeros(res**3, bool))
    _kernels.grid_backward(xg[filled], res, bound, g_d[filled], g_c[filled], *want)
    for shares in (1, 2, 3, 7):
        bounds = _kernels.slot_slab_shares(xg, counts, cap, res, bound, shares)
        assert bounds[0] == 0 and bounds[-1] == res and np.all(np.diff(bounds) >= 0) and len(bounds) == shares + 1
        got = (np.zeros((res**3, 1), np.float32), np.zeros((res**3, 3), np.float32), np.zeros(res**3, bool))
        _kernels.grid_backward_slots(xg, counts, cap, res, bound, g_d, g_c, *got, shares)
        for a, b in zip(got, want):
            assert np.array_equal(a, b), shares
