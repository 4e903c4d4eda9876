import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from flynerf.ground.metrics import psnr
from flynerf.ground.nerf.data import NerfDataset, load_dataset
from flynerf.ground.nerf.evaluate import evaluate
from flynerf.ground.nerf.export import mesh, point_cloud, write_mesh, write_point_cloud
from flynerf.ground.nerf.field import FieldConfig
from flynerf.ground.nerf.model import ModelConfig
from flynerf.ground.nerf.render import render_view
from flynerf.ground.nerf.sampler import SamplerConfig, sample_rays
from flynerf.ground.nerf.config import TrainConfig
from flynerf.ground.nerf.runfolder import load_run, resume, save_run, warm_start
from flynerf.ground.nerf.trainer import Trainer
from flynerf.shared import geometry
from flynerf.shared.messages import Intrinsics

CFG = TrainConfig(rays_per_step=2048, model=ModelConfig(field=FieldConfig(res_schedule=(24, 48), upsample_at=(0.4,))))


@pytest.fixture(scope="module")
def trained(tiny_blender):
    torch.set_num_threads(2)
    ds = load_dataset(tiny_blender)
    tr = Trainer(ds, CFG, log=lambda m: None)
    tr.fit(steps=300, progress=False)
    return ds, tr


def test_trains_well_above_a_trivial_baseline(trained):
    ds, tr = trained
    views, _ = evaluate(tr.model, ds)
    baseline = np.mean([psnr(np.broadcast_to(ds.images[ds.train_idx].mean((0, 1, 2)), ds.images[i].shape), ds.images[i])
                        for i in ds.test_idx])
    ours = np.mean([v.psnr for v in views])
    assert ours > baseline + 8, (ours, baseline)


def test_renders_training_views_back(trained):
    # a flipped axis or a wrong pixel convention would not reproduce the views it trained on
    ds, tr = trained
    i = ds.train_idx[0]
    v = render_view(tr.model, ds.cam2world[i], ds.intrinsics[i])
    assert psnr(v.rgb, ds.images[i]) > 24
    # the object is in front of the camera at about the distance the cameras sit at (4 m)
    centre = v.depth[20, 20]
    assert v.acc[20, 20] > 0.9 and 2.5 < centre < 4.5


def test_checkpoint_round_trip_and_resume(trained, tmp_path):
    ds, tr = trained
    with torch.no_grad():
        for g in tr.model.ground:  # the far ground's texture travels with the rest (unused here)
            g.normal_()
    save_run(tmp_path / "run", tr)
    body = json.loads((tmp_path / "run" / "config.json").read_text())
    assert body["step"] == 300 and body["res"] == 48
    model, _ = load_run(tmp_path / "run")
    assert all(torch.equal(a, b) for a, b in zip(tr.model.ground, model.ground))
    i = ds.test_idx[0]
    a = render_view(tr.model, ds.cam2world[i], ds.intrinsics[i])
    b = render_view(model, ds.cam2world[i], ds.intrinsics[i])
    assert np.allclose(a.rgb, b.rgb, atol=1e-6)
    tr2 = resume(tmp_path / "run", ds, log=lambda m: None)
    assert tr2.step == 300
    assert all(torch.equal(a, b) for a, b in zip(tr.model.ground, tr2.model.ground))
    tr2.fit(steps=320, progress=False)
    assert tr2.step == 320


def test_warm_start_keeps_the_images_it_knows(trained, tmp_path):
    ds, tr = trained
    saved = tr.model.pose_delta.detach().clone()
    known = torch.randn_like(saved) * 1e-3  # recognisable per-image terms
    with torch.no_grad():
        tr.model.pose_delta.copy_(known)
    save_run(tmp_path / "run", tr)
    with torch.no_grad():
        tr.model.pose_delta.copy_(saved)
    # flight II: the same images in another order, plus one the run never saw
    order = list(ds.train_idx[::-1]) + [int(ds.test_idx[0])]
    ds2 = ds.subset(order)
    tr2 = warm_start(tmp_path / "run", ds2, log=lambda m: None)
    for j, i in enumerate(ds.train_idx[::-1]):
        assert torch.equal(tr2.model.pose_delta[j], known[list(ds.train_idx).index(i)])
    assert torch.equal(tr2.model.pose_delta[-1], torch.zeros(6))
    tr2.fit(steps=5, progress=False)


def test_refined_cameras_find_their_way_back_to_the_views(trained):
    """Cameras told wrong poses of a field that fits the true ones learn corrections that undo
    the error (translations too: they learn through the samples' positions, not only the
    colour's view direction), the field itself held still."""
    ds, tr = trained
    cfg = dataclasses.replace(CFG, lr_grid=0.0, lr_colour=0.0, lr_small=0.0, lr_pose=3e-3, pose_refine_from=0.0,
                              model=dataclasses.replace(CFG.model, pose_refine=True))
    tr2 = Trainer(ds, cfg, log=lambda m: None)
    tr2.upsample(48)
    tr2.model.load_state_dict(tr.model.state_dict())
    tr2.model.update_occupancy()
    g = torch.Generator().manual_seed(4)
    wrong = torch.cat([torch.randn(len(ds.train_idx), 3, generator=g) * 0.02,  # ~1 degree about each axis
                       torch.randn(len(ds.train_idx), 3, generator=g) * 0.06], 1)  # 6 cm a side (cameras 4 m off)
    with torch.no_grad():
        tr2.model.pose_delta.copy_(wrong)
    for step in range(300):
        tr2.train_step(0.0)  # the rate undecayed
    left = tr2.model.pose_delta.detach()
    rms = lambda t: float(t.pow(2).mean().sqrt())  # noqa: E731
    assert rms(left[:, :3]) < 0.5 * rms(wrong[:, :3]), (rms(left[:, :3]), rms(wrong[:, :3]))
    assert rms(left[:, 3:]) < 0.6 * rms(wrong[:, 3:]), (rms(left[:, 3:]), rms(wrong[:, 3:]))


def test_exports_parse_and_lie_on_the_object(trained, tmp_path):
    from plyfile import PlyData

    ds, tr = trained
    pts, cols = point_cloud(tr.model, ds, views=8)
    write_point_cloud(tmp_path / "pc.ply", pts, cols)
    v, f, c = mesh(tr.model)
    write_mesh(tmp_path / "mesh.ply", v, f, c)
    pc = PlyData.read(str(tmp_path / "pc.ply"))
    assert pc["vertex"].count == len(pts) > 500
    m = PlyData.read(str(tmp_path / "mesh.ply"))
    assert m["face"].count == len(f) > 100
    # the totem lies within about [-1, 1] x [-1, 1] x [-1.1, 1.1]
    inside = np.all(np.abs(pts) < np.array([1.25, 1.25, 1.35]), axis=1)
    assert inside.mean() > 0.95
    assert np.all(np.abs(v) < 1.6)


def test_bad_dataset_is_explained(tmp_path):
    from flynerf.ground.nerf.data import DatasetError

    with pytest.raises(DatasetError, match="no transforms.json"):
        load_dataset(tmp_path)
    (tmp_path / "transforms.json").write_text(json.dumps({"frames": [{"file_path": "x.png", "transform_matrix": np.eye(4).tolist()}]}))
    with pytest.raises(DatasetError, match="does not exist"):
        load_dataset(tmp_path)


def test_fused_render_matches_the_training_path(trained):
    from flynerf.ground.nerf.rays import image_rays

    ds, tr = trained
    i = ds.test_idx[1]
    o, d = (torch.from_numpy(a) for a in image_rays(ds.cam2world[i], ds.intrinsics[i]))
    tr.model.eval()
    with torch.no_grad():
        slow = tr.model(o, d)
        fast = tr.model.render_fast(o, d)
    assert torch.allclose(slow.rgb, fast.rgb, atol=1e-4)
    assert torch.allclose(slow.acc, fast.acc, atol=1e-4)
    assert torch.allclose(slow.depth, fast.depth, atol=1e-3)


def test_the_contraction_gives_the_box_its_share_of_the_grid():
    """With ``inner_share`` s the box of interest fills grid coordinates [-2s, 2s]; beyond it
    the contraction is continuous at the box's faces, grows along a ray and never reaches the
    grid's edge; grid_to_norm undoes it inside; old checkpoints (no share) read 0.5."""
    from flynerf.ground.nerf.field import contract
    from flynerf.ground.nerf.model import SceneNorm

    for share in (0.5, 0.75):
        norm = SceneNorm((1.0, 2.0, 0.0), 4.0, True, (1.0, 0.8, 0.5), share)
        a = 2 * share
        corner = torch.tensor([[4.0, 3.2, 2.0]]) + torch.tensor([1.0, 2.0, 0.0])  # the box's corner, world
        assert torch.allclose(norm.norm_to_grid(norm.to_norm(corner)), torch.full((1, 3), a))
        x = torch.rand(200, 3) * 2 - 1
        assert torch.allclose(contract(x, a), a * x)
        assert torch.allclose(norm.grid_to_norm(norm.norm_to_grid(x * torch.tensor(norm.extent))),
                              x * torch.tensor(norm.extent), atol=1e-6)
        d = torch.nn.functional.normalize(torch.randn(50, 3), dim=-1)
        t = torch.linspace(0.0, 500.0, 4001)
        g = contract(d[:, None] * t[None, :, None], a).abs().amax(-1)  # (ray, t): the L-inf norm
        assert (g[:, 1:] >= g[:, :-1] - 1e-6).all() and float(g.max()) < 2.0
        on_face = d / d.abs().amax(-1, keepdim=True)  # where each ray leaves the unit cube
        gap = contract(on_face * (1 + 1e-4), a) - contract(on_face * (1 - 1e-4), a)
        assert float(gap.abs().max()) < 1e-3  # no jump at the box's faces
        back = SceneNorm.from_dict(norm.to_dict())
        assert back == norm
    old = SceneNorm.from_dict({"center": [0, 0, 0], "half_size": 1.0, "contracted": True, "extent": [1, 1, 1]})
    assert old.inner_share == 0.5 and old.inner_scale == 1.0
    assert SceneNorm((0.0, 0.0, 0.0), 1.0, False, inner_share=0.75).inner_scale == 1.0  # bounded: no contraction
    for bad in (0.0, 1.0, -0.2, 1.5):
        with pytest.raises(ValueError, match="inner_share"):
            SceneNorm((0.0, 0.0, 0.0), 1.0, True, inner_share=bad)


@pytest.mark.parametrize("share", [0.5, 0.75])
def test_render_fast_and_the_mesh_follow_the_boxs_share(share):
    """An unbounded field holding a ball inside the box: the fused renderer agrees with the
    training path, and the mesh's vertices lie on the ball in world units, whatever share of
    the grid the box has."""
    from flynerf.ground.nerf.model import NerfModel, SceneNorm

    norm = SceneNorm((10.0, -5.0, 2.0), 4.0, True, (1.0, 1.0, 0.5), share)
    m = NerfModel(ModelConfig(field=FieldConfig(res_schedule=(48,)), appearance=False), norm, 1, None)
    xg = m.field.vertex_positions()
    world = norm.to_world(norm.grid_to_norm(xg))
    centre = torch.tensor([11.0, -5.0, 2.0])
    inside_box = (xg.abs() <= norm.inner_scale).all(1)
    ball = ((world - centre).norm(dim=1) < 1.2) & inside_box
    m.field.density.data = torch.where(ball, 40.0, -30.0)[:, None]
    m.field.colour.data = torch.randn_like(m.field.colour)
    m.update_occupancy()
    m.eval()
    o = torch.tensor([[11.0, -12.0, 3.0]]).expand(200, 3).contiguous()
    d = torch.nn.functional.normalize(centre - o + torch.randn(200, 3) * 0.15, dim=-1)
    with torch.no_grad():
        slow, fast = m(o, d), m.render_fast(o, d)
    assert float(fast.acc.max()) > 0.99
    assert torch.allclose(slow.rgb, fast.rgb, atol=1e-4) and torch.allclose(slow.acc, fast.acc, atol=1e-4)
    hit = fast.acc > 0.99
    near = float((centre - o[0]).norm()) - 1.2  # the ball's near side, 5.87 m away
    assert (fast.depth[hit] - near).abs().max() < 0.6  # give or take a voxel's blur (0.34 m at 0.5)
    v, f, _ = mesh(m)
    r = np.linalg.norm(v - centre.numpy(), axis=1)
    assert len(f) > 100 and abs(float(np.median(r)) - 1.2) < 0.25, float(np.median(r))


def test_appearance_is_centred_so_novel_views_get_the_average_image():
    # per-image colour transforms can drift together while the field drifts the other way;
    # centred, a transform common to every image changes nothing and the identity that novel
    # views use is the average image's transform
    from flynerf.ground.nerf.model import NerfModel, SceneNorm

    torch.manual_seed(0)
    m = NerfModel(ModelConfig(appearance=True), SceneNorm((0.0, 0.0, 0.0), 1.0, False), 5, None, res=8)
    m.appearance.data = 0.1 * torch.randn(5, 3, 4)
    rgb, img = torch.rand(10, 3), torch.arange(10) % 5
    before = m.apply_appearance(rgb, img)
    m.appearance.data += torch.tensor([[0.2, 0.0, 0.0, -0.1], [0.0, -0.1, 0.0, 0.05], [0.0, 0.0, 0.1, 0.0]])
    assert torch.allclose(m.apply_appearance(rgb, img), before, atol=1e-6)
    assert torch.allclose(m.appearance_of(torch.arange(5)).mean(0), torch.zeros(3, 4), atol=1e-6)


@pytest.mark.parametrize("sh_degree, contracted, open_sky, inner_share",
                         [(0, True, False, 0.5), (1, True, False, 0.5), (0, False, False, 0.5), (0, True, True, 0.5),
                          (1, True, True, 0.7)])
def test_fused_training_kernel_matches_the_torch_steps(sh_degree, contracted, open_sky, inner_share):
    """The fused march + shade + composite kernel and its hand-written backward against the same
    samples through separate torch ops and autograd: outputs and every gradient."""
    from flynerf.ground.nerf.model import NerfModel, SceneNorm

    torch.manual_seed(0)
    cfg = ModelConfig(field=FieldConfig(res_schedule=(24,), sh_degree=sh_degree), appearance=True,
                      sampler=SamplerConfig(open_sky=open_sky))
    m = NerfModel(cfg, SceneNorm((0.0, 0.0, 0.0), 1.0, contracted, (1.0, 1.0, 0.5), inner_share), 3, None)
    m.field.density.data = 2.0 * torch.randn_like(m.field.density) + 1.0
    m.field.colour.data = torch.randn_like(m.field.colour)
    m.appearance.data = 0.05 * torch.randn_like(m.appearance)
    m.env.data = torch.randn_like(m.env)
    m.update_occupancy()
    n = 300
    o = torch.randn(n, 3) * torch.tensor([0.3, 0.3, 0.2]) + torch.tensor([0.0, -2.5, 0.8])
    d = torch.nn.functional.normalize(torch.randn(n, 3) * 0.4 + torch.tensor([0.0, 1.0, -0.3]), dim=-1)
    img = torch.arange(n) % 3
    target = torch.rand(n, 3)
    got = {}
    for fused in (False, True):
        m.field.grad_sink = None
        m.zero_grad()
        out = m(o, d, img, jitter=torch.Generator().manual_seed(7), fused=fused)
        (((out.rgb - target) ** 2).mean() + 0.3 * out.acc.mean() + 0.5 * out.distortion.mean()).backward()
        s = m.field.grad_sink
        got[fused] = [out.rgb.detach(), out.acc.detach(), out.depth.detach(), out.distortion.detach(),
                      torch.from_numpy(s.density.copy()), torch.from_numpy(s.colour.copy()), m.appearance.grad.clone(),
                      m.env.grad.clone()]
        assert out.n_samples > n  # the rays do cross occupied space
    for name, a, b in zip(["rgb", "acc", "depth", "distortion", "density grad", "colour grad", "appearance grad",
                           "env grad"],
                          got[False], got[True]):
        scale = float(a.abs().max())
        assert scale > 0, name
        assert torch.allclose(a, b, atol=1e-4 * scale, rtol=1e-3), (name, float((a - b).abs().max()), scale)


@pytest.mark.parametrize("contracted, inner_share, block", [(True, 0.5, 8), (False, 0.5, 8), (True, 0.7, 8),
                                                            (True, 0.5, None), (False, 0.5, None)])
def test_the_fused_kernel_jumps_empty_blocks_without_losing_a_sample(contracted, inner_share, block, monkeypatch):
    """Training rays through a sparse field (two blobs in empty space): jumping runs of samples
    in empty blocks (8^3 cells, or the model's own size) gives the same outputs and gradients,
    bit for bit, as testing every sample (the block map forced all occupied)."""
    from flynerf.ground.nerf.model import NerfModel, SceneNorm

    cfg = ModelConfig(field=FieldConfig(res_schedule=(64,)), sampler=SamplerConfig())
    m = NerfModel(cfg, SceneNorm((0.0, 0.0, 0.0), 1.0, contracted, (1.0, 1.0, 0.5), inner_share), 3, None)
    g = torch.linspace(-m.field.bound, m.field.bound, m.field.res)
    x, y, z = torch.meshgrid(g, g, g, indexing="ij")
    a = m.norm.inner_scale  # the blobs stay where they are in the scene, whatever the box's share
    blob = lambda c, r: ((x - a * c[0]) ** 2 + (y - a * c[1]) ** 2 + (z - a * c[2]) ** 2 < (a * r) ** 2)  # noqa: E731
    inside = blob((0.3, 0.2, -0.1), 0.25) | blob((-0.4, -0.3, 0.2), 0.15)
    m.field.density.data = torch.where(inside, 6.0, -30.0).reshape(-1, 1)
    m.field.colour.data = torch.randn_like(m.field.colour)
    m.update_occupancy()
    coarse, cells, block = m._coarse_occupancy(block or m.COARSE_BLOCK)
    assert 0.005 < coarse.mean() < 0.5  # most blocks empty, some not
    monkeypatch.setattr(m, "_coarse_occupancy", lambda: (coarse, cells, block))
    torch.manual_seed(4)
    n = 400
    o = torch.randn(n, 3) * torch.tensor([0.3, 0.3, 0.1]) + torch.tensor([0.0, -2.5, 0.4])
    d = torch.nn.functional.normalize(torch.tensor([0.0, 2.5, -0.4]) + torch.randn(n, 3) * 0.35, dim=-1)
    target = torch.rand(n, 3)
    got = {}
    for jump in (True, False):
        if not jump:
            monkeypatch.setattr(m, "_coarse_occupancy", lambda: (np.ones_like(coarse), cells, block))
        m.field.grad_sink = None
        m.zero_grad()
        out = m(o, d, jitter=torch.Generator().manual_seed(7), fused=True)
        (((out.rgb - target) ** 2).mean() + 0.3 * out.acc.mean()).backward()
        s = m.field.grad_sink
        fast = m.render_fast(o, d)
        got[jump] = [out.rgb.detach(), out.acc.detach(), out.depth.detach(), torch.tensor(out.n_samples),
                     torch.from_numpy(s.density.copy()), torch.from_numpy(s.colour.copy()), fast.rgb, fast.depth]
    assert int(got[True][3]) > n // 2  # many rays cross the blobs
    assert float(got[True][1].max()) > 0.5
    for name, a, b in zip(["rgb", "acc", "depth", "samples", "density grad", "colour grad", "render rgb", "render depth"],
                          got[True], got[False]):
        assert torch.equal(a, b), name


@pytest.mark.parametrize("contracted, open_sky, inner_share", [(True, True, 0.7), (False, False, 0.5)])
def test_rendering_and_training_march_the_same_samples(contracted, open_sky, inner_share):
    """One march: with the same stop, rendering's pass and training's fused forward without
    jitter (both at the step's centre) give each ray the same colour, opacity and depth."""
    from flynerf.ground.nerf.model import NerfModel, SceneNorm

    torch.manual_seed(0)
    cfg = ModelConfig(field=FieldConfig(res_schedule=(48,)), appearance=False,
                      sampler=SamplerConfig(open_sky=open_sky, render_min_transmittance=1e-3, min_transmittance=1e-3))
    m = NerfModel(cfg, SceneNorm((0.0, 0.0, 0.0), 1.0, contracted, (1.0, 1.0, 0.5), inner_share), 3, None)
    m.field.density.data = 2.0 * torch.randn_like(m.field.density) + 4.0
    m.field.colour.data = torch.randn_like(m.field.colour)
    m.update_occupancy()
    n = 500
    o = torch.randn(n, 3) * torch.tensor([0.3, 0.3, 0.2]) + torch.tensor([0.0, -2.5, 0.8])
    d = torch.nn.functional.normalize(torch.randn(n, 3) * 0.6 + torch.tensor([0.0, 1.0, -0.2]), dim=-1)
    train = m(o, d, fused=True)
    fast = m.render_fast(o, d)
    assert train.n_samples > n and float(fast.acc.max()) > 0.9 and float(fast.acc.min()) < 0.5
    for name, a, b in (("rgb", train.rgb, fast.rgb), ("acc", train.acc, fast.acc), ("depth", train.depth, fast.depth)):
        assert torch.allclose(a.detach(), b, atol=1e-6, rtol=1e-6), (name, float((a.detach() - b).abs().max()))


def test_distortion_is_the_double_sum_and_prefers_one_thin_surface():
    """The per-ray distortion against its definition, sum_ij w_i w_j |t_i - t_j| + 1/3 sum w_i^2
    delta_i, over the inner samples only; and one thin surface costs less than two layers."""
    from flynerf.ground.nerf.volume import distortion

    g = torch.Generator().manual_seed(3)
    counts = [5, 0, 9, 1]
    rid = torch.repeat_interleave(torch.arange(4), torch.tensor(counts))
    t = torch.cat([torch.sort(torch.rand(c, generator=g) * 3)[0] for c in counts])
    w, delta = torch.rand(len(t), generator=g) * 0.3, torch.rand(len(t), generator=g) * 0.1
    inner = torch.rand(len(t), generator=g) > 0.3
    got = distortion(w, t, delta, rid, 4, inner)
    for r in range(4):
        m = (rid == r) & inner
        wi, ti, di = w[m].double(), t[m].double(), delta[m].double()
        want = (wi[:, None] * wi[None] * (ti[:, None] - ti[None]).abs()).sum() + (wi**2 * di).sum() / 3
        assert abs(float(got[r]) - float(want)) < 1e-5, (r, float(got[r]), float(want))
    one = distortion(torch.tensor([0.9]), torch.tensor([1.0]), torch.tensor([0.05]), torch.zeros(1, dtype=torch.long),
                     1, torch.tensor([True]))
    two = distortion(torch.tensor([0.45, 0.45]), torch.tensor([1.0, 1.5]), torch.tensor([0.05, 0.05]),
                     torch.zeros(2, dtype=torch.long), 1, torch.tensor([True, True]))
    assert float(one) < float(two)


def test_open_sky_leaves_what_is_above_the_box_to_the_environment_map():
    """With ``open_sky`` a ray that leaves the box upwards meets no density, however dense the
    grid, and shows the environment map; a ray going down still meets the grid."""
    from flynerf.ground.nerf.model import NerfModel, SceneNorm

    norm = SceneNorm((0.0, 0.0, 0.0), 1.0, True, (1.0, 1.0, 0.5))
    o = torch.tensor([[0.0, 0.0, 0.8], [0.0, 0.0, 0.8]])  # above the box top (z = 0.5)
    d = torch.tensor([[0.3, 0.0, 1.0], [0.0, 0.3, -1.0]])
    d = d / d.norm(dim=1, keepdim=True)
    acc = {}
    for open_sky in (False, True):
        cfg = ModelConfig(field=FieldConfig(res_schedule=(16,)), appearance=False, sampler=SamplerConfig(open_sky=open_sky))
        m = NerfModel(cfg, norm, 1, None)
        m.field.density.data.fill_(5.0)
        m.env.data = torch.randn_like(m.env)
        m.update_occupancy()
        with torch.no_grad():
            for fast in (False, True):
                out = m.render_fast(o, d) if fast else m(o, d)
                acc[open_sky, fast] = out.acc
                if open_sky:
                    assert torch.allclose(out.rgb[0], m.background(norm.to_norm(o[:1]), d[:1])[0], atol=1e-5)
    for fast in (False, True):
        assert acc[False, fast][0] > 0.99 and acc[True, fast][0] < 1e-6  # up: fog without, sky with
        assert acc[True, fast][1] > 0.99  # down: the grid either way


@pytest.mark.parametrize("margin", [0.0, 3.0])
def test_open_sky_from_the_horizon_up(margin):
    """A rising ray that leaves the box through its side is sky too (``sky_from_horizon``), and
    so is one falling by less than ``horizon_margin_deg``; a steeper one still meets the grid;
    with the top alone the rising one is fog."""
    from flynerf.ground.nerf.model import NerfModel, SceneNorm

    norm = SceneNorm((0.0, 0.0, 0.0), 1.0, True, (1.0, 1.0, 0.5))
    o = torch.tensor([[1.2, 0.0, 0.0]] * 3)  # beside the box, below its top
    d = torch.tensor([[1.0, 0.0, 0.05], [1.0, 0.0, -0.035], [1.0, 0.0, -0.2]])  # +2.9, -2.0, -11.3 degrees
    d = d / d.norm(dim=1, keepdim=True)
    for horizon in (False, True):
        cfg = ModelConfig(field=FieldConfig(res_schedule=(16,)), appearance=False,
                          sampler=SamplerConfig(open_sky=True, sky_from_horizon=horizon, horizon_margin_deg=margin))
        m = NerfModel(cfg, norm, 1, None)
        m.field.density.data.fill_(5.0)
        m.update_occupancy()
        with torch.no_grad():
            for fast in (False, True):
                acc = (m.render_fast(o, d) if fast else m(o, d)).acc
                if horizon:
                    assert acc[0] < 1e-6, (fast, acc)  # sky
                else:
                    assert acc[0] > 0.99, (fast, acc)  # fog until it climbs past the top
                if horizon and margin > 2.0:
                    assert acc[1] < 1e-6, (margin, fast, acc)  # just under the horizon: the map's
                else:
                    assert acc[1] > 0.99, (horizon, margin, fast, acc)
                assert acc[2] > 0.99, (horizon, margin, fast, acc)


@pytest.mark.parametrize("far_ground", [3.0, np.inf])
def test_far_ground_is_the_maps_and_the_margin_grows_with_height(far_ground):
    """With ``far_ground_m``, a ray that leaves the box falling to the ground farther out than
    that is the environment map's; the same direction from lower down meets the ground nearer
    and stays the grid's, as does a steep ray; with inf every one of them meets the grid."""
    from flynerf.ground.nerf.model import NerfModel, SceneNorm

    norm = SceneNorm((0.0, 0.0, 0.0), 1.0, True, (1.0, 1.0, 0.5))
    o = torch.tensor([[1.2, 0.0, 0.4], [1.2, 0.0, -0.4], [1.2, 0.0, 0.4]])  # beside the box: 0.9 and 0.1 up
    d = torch.tensor([[1.0, 0.0, -0.2], [1.0, 0.0, -0.2], [1.0, 0.0, -1.0]])  # -11.3, -11.3, -45 degrees
    d = d / d.norm(dim=1, keepdim=True)  # they meet the ground 5.7, 1.7 and 2.1 from the centre
    cfg = ModelConfig(field=FieldConfig(res_schedule=(16,)), appearance=False,
                      sampler=SamplerConfig(open_sky=True, far_ground_m=far_ground, ground_z_m=-0.5))
    m = NerfModel(cfg, norm, 1, None)
    m.field.density.data.fill_(5.0)
    m.update_occupancy()
    occ = m.occupancy
    with torch.no_grad():
        for fast in (False, True):
            acc = (m.render_fast(o, d) if fast else m(o, d)).acc
            if np.isfinite(far_ground):
                assert acc[0] < 1e-6, (fast, acc)  # far ground: the map's
            else:
                assert acc[0] > 0.99, (fast, acc)
            assert acc[1] > 0.99 and acc[2] > 0.99, (far_ground, fast, acc)
        for backend in ("torch", "numba"):  # the sampler's two paths agree
            s = sample_rays(o, d, norm, occ, 16, cfg.sampler, None, backend)
            assert (s.ray_id == 0).any() != np.isfinite(far_ground) and (s.ray_id == 1).any(), backend
    if np.isfinite(far_ground):  # what the far ray shows is the far ground's texture, not the sky
        far, uv = m.far_ground(norm.to_norm(o), d)
        assert far.tolist() == [True, False, False]
        assert np.isclose(float(uv[0, 0]), 0.0, atol=1e-6)  # straight along +x: azimuth 0
        assert np.isclose(float(uv[0, 1]), 1 - 2 * 3.0 / np.hypot(5.7, 0.0), atol=1e-3)
        with torch.no_grad():
            m.env.data.zero_()
            m.env.data[:, 0] = -1.0  # a dark sky: a logit of -1 / (2 sqrt(pi)) everywhere
            sky = float(torch.sigmoid(torch.tensor(-0.5 / np.sqrt(np.pi))))
            for tex in m.ground:
                tex.data.fill_(1.0)  # the far ground brighter than the sky by a logit of 1 per level
            want = torch.sigmoid(torch.tensor(-0.5 / np.sqrt(np.pi) + len(m.ground), dtype=torch.float32))
            for fast in (False, True):
                rgb = (m.render_fast(o, d) if fast else m(o, d)).rgb[0]
                assert torch.allclose(rgb, want.expand(3), atol=1e-5), (fast, rgb)
                rise = d * torch.tensor([1.0, 1.0, -1.0])  # the same rays mirrored up: the sky, no texture
                up = m.render_fast(o, rise) if fast else m(o, rise)
                assert torch.allclose(up.rgb[0], torch.tensor(sky).expand(3), atol=1e-5), (fast, up.rgb[0])
    with pytest.raises(ValueError, match="far_ground_m must be > 0"):
        SamplerConfig(far_ground_m=0.0)
    with pytest.raises(ValueError, match="normalisation is needed"):
        SamplerConfig(open_sky=True, far_ground_m=3.0).sky()


def test_contrast_edges_and_subpixel_rays():
    from flynerf.ground.nerf.rays import contrast_edges, image_rays, pixel_rays

    img = np.zeros((6, 8, 3), np.float32)
    img[:, 4:] = 1.0  # a vertical step between columns 3 and 4
    img[0, 0, 1] = 0.05  # a faint wiggle stays below the contrast
    e = contrast_edges(img, 0.2)
    assert e[:, 3:5].all() and not e[:, :3].any() and not e[:, 5:].any()
    k = Intrinsics(8, 6, 7.0, 7.0, 4.0, 3.0, distortion=(0.1, -0.02, 0.001, 0.002))
    c2w = np.eye(4)
    c2w[:3, 3] = (1.0, 2.0, 3.0)
    o, d = image_rays(c2w, k)
    yy, xx = np.mgrid[0:6, 0:8]
    po, pd = pixel_rays(c2w, k, xx.reshape(-1) + 0.5, yy.reshape(-1) + 0.5)
    assert np.allclose(po, o) and np.allclose(pd, d, atol=1e-6)
    from flynerf.ground.nerf.rays import subpixel_offsets

    for n in (2, 3, 4, 8):
        offs = subpixel_offsets(n)
        assert offs.shape == (n, 2) and ((offs > 0) & (offs < 1)).all()
        assert len(np.unique(offs, axis=0)) == n and not np.any(np.all(offs == 0.5, axis=1))  # no centre repeat
    with pytest.raises(ValueError, match="2, 3, 4 or 8"):
        subpixel_offsets(5)


def test_presets_turn_antialiasing_on_for_objects_only(tiny_blender):
    from flynerf.ground.nerf.presets import apply_preset

    ds = load_dataset(tiny_blender)
    assert apply_preset(TrainConfig(), ds).model.antialias is True
    assert apply_preset(TrainConfig(preset="scene"), ds).model.antialias is False
    off = TrainConfig(model=dataclasses.replace(ModelConfig(), antialias=False))
    assert apply_preset(off, ds).model.antialias is False


def test_a_tv_weight_that_is_set_is_kept_by_the_preset_and_reaches_the_optimiser(tiny_blender, tiny_scene):
    """TV diffusion is the preset's (scenes on, objects off) unless set: a weight set on the
    command line is what trains, where the preset used to overwrite it without a word."""
    from flynerf.ground.nerf.presets import apply_preset

    obj, scene = load_dataset(tiny_blender), load_dataset(tiny_scene)
    tv = lambda c: (c.tv_density, c.tv_colour)  # noqa: E731
    assert tv(apply_preset(TrainConfig(), scene)) == (0.02, 0.005)
    assert tv(apply_preset(TrainConfig(), obj)) == (0.0, 0.0)
    mine = TrainConfig(tv_density=0.01, tv_colour=0.0)
    assert tv(apply_preset(mine, scene)) == (0.01, 0.0) and tv(apply_preset(mine, obj)) == (0.01, 0.0)
    opt = Trainer(scene, dataclasses.replace(CFG, tv_density=0.01, tv_colour=0.0), log=lambda m: None).opt_grid
    assert (opt.tv_density, opt.tv_colour) == (0.01, 0.0)
    with pytest.raises(ValueError, match=r"tv_colour must lie in \[0, 1/6\)"):
        TrainConfig(tv_colour=0.2)


def test_antialiasing_trains_and_changes_only_high_contrast_pixels(tiny_blender):
    """With ``antialias`` the training pixels of high contrast get sub-pixel rays; a render
    differs from the one-ray render exactly at the high-contrast pixels of that render."""
    from flynerf.ground.nerf.rays import contrast_edges

    ds = load_dataset(tiny_blender)
    cfg = dataclasses.replace(CFG, model=dataclasses.replace(CFG.model, antialias=True))
    tr = Trainer(ds, cfg, log=lambda m: None)
    c = cfg.model.antialias_contrast
    n_edge = sum(int(contrast_edges(ds.images[i], c).sum()) for i in ds.train_idx)
    assert 0 < n_edge < len(tr.rays.sub_slot) and int((tr.rays.sub_slot >= 0).sum()) == n_edge == len(tr.rays.sub_d)
    tr.fit(steps=60, progress=False)
    i = ds.test_idx[0]
    aa = render_view(tr.model, ds.cam2world[i], ds.intrinsics[i])
    tr.model.cfg = dataclasses.replace(tr.model.cfg, antialias=False)
    one = render_view(tr.model, ds.cam2world[i], ds.intrinsics[i])
    changed = np.abs(aa.rgb - one.rgb).max(-1) > 1e-6
    edges = contrast_edges(one.rgb, c)
    assert changed.any() and not (changed & ~edges).any()


def test_eight_subpixel_rays_train_on_four_through_the_warmup(tiny_blender):
    """A model of eight sub-pixel rays trains the first ``antialias_warmup`` of its budget on four
    (the default's rays), then on its own eight; with no warm-up, on eight from the start."""
    ds = load_dataset(tiny_blender)
    eight = dataclasses.replace(CFG.model, antialias_rays=8)
    tr = Trainer(ds, dataclasses.replace(CFG, model=eight, antialias_warmup=0.5), log=lambda m: None)
    assert tr.rays.n_sub == 4 and tr.rays.sub_d.shape[1] == 4
    tr.fit(steps=20, progress=False, should_stop=lambda: tr.step >= 10)
    assert tr.rays.n_sub == 4
    tr.fit(steps=20, progress=False)
    assert tr.rays.n_sub == 8 and tr.rays.sub_d.shape[1] == 8 and tr.model.cfg.antialias_rays == 8
    assert Trainer(ds, dataclasses.replace(CFG, model=eight, antialias_warmup=0.0), log=lambda m: None).rays.n_sub == 8
    four = dataclasses.replace(CFG.model, antialias_rays=4)
    assert Trainer(ds, dataclasses.replace(CFG, model=four), log=lambda m: None).rays.n_sub == 4  # no warm-up to make
    assert TrainConfig().model.antialias_rays == 8  # the default: eight, after the warm-up
    assert Trainer(ds, dataclasses.replace(CFG, preset="scene"), log=lambda m: None).rays.n_sub is None
    with pytest.raises(ValueError, match=r"antialias_warmup must lie in \[0, 1\)"):
        TrainConfig(antialias_warmup=1.0)
    from flynerf.ground.nerf.config import config_from_dict, config_to_dict

    assert config_from_dict(config_to_dict(TrainConfig())) == TrainConfig()
    before = config_to_dict(TrainConfig())
    del before["antialias_warmup"]  # a run folder written before the warm-up trained its rays from the start
    assert config_from_dict(before).antialias_warmup == 0.0
    del before["model"]["antialias_rays"]  # one written before the runs recorded their rays rendered with four
    assert config_from_dict(before).model.antialias_rays == 4


def test_subpixel_rays_that_would_not_fit_are_refused_before_they_are_made(tiny_blender, monkeypatch):
    """The dataset's memory check counts its images; the sub-pixel rays an anti-aliased capture
    keeps beside them are checked when the training rays are made, and refused in one message
    that says what to pass."""
    from flynerf.ground.nerf import data
    from flynerf.ground.nerf.data import DatasetError

    ds = load_dataset(tiny_blender)
    rays = Trainer(ds, CFG, log=lambda m: None).rays  # eight rays' warm-up: four at first
    n_edge = int((rays.sub_slot >= 0).sum())
    need = n_edge * 8 * 12 + rays.n * 8  # checked for the eight the run reaches, at its start
    monkeypatch.setattr(data, "available_memory", lambda: int(need / 0.8) + 1)
    tr = Trainer(ds, CFG, log=lambda m: None)
    assert tr.rays.n_sub == 4  # just fits
    monkeypatch.setattr(data, "available_memory", lambda: 0)
    tr.fit(steps=10, progress=False)  # the switch to eight is not checked again, mid-run
    assert tr.rays.n_sub == 8
    monkeypatch.setattr(data, "available_memory", lambda: int(need / 0.8) - 1000)
    with pytest.raises(DatasetError, match=r"anti-aliasing \d+ training pixels with 8 sub-pixel rays .*"
                                           r"--set nerf.model.antialias_rays=4.*--antialias off"):
        Trainer(ds, CFG, log=lambda m: None)
    off = dataclasses.replace(CFG, model=dataclasses.replace(CFG.model, antialias=False))
    assert Trainer(ds, off, log=lambda m: None).rays.n_sub is None  # nothing to make, nothing refused


def test_the_same_seed_and_steps_train_the_same_model(tiny_scene):
    # on a multi-core CPU: the image terms' gradient used to be summed in the threads' order,
    # and the grid Adam's all-parallel in-place sweep let a row read a neighbour another thread
    # had or had not stepped (CI failed on it; 2 runs in 3 disagreed on a 2-core machine); a last-bit
    # difference grew into a different model within 20 steps
    ds = load_dataset(tiny_scene, holdout_every=0)
    # 4096 rays: enough for the CPU to split the gradient sums over threads (2048 were not)
    cfg = TrainConfig(rays_per_step=4096, model=ModelConfig(field=FieldConfig(res_schedule=(24, 32), upsample_at=(0.5,))))
    models = []
    for _ in range(2):
        tr = Trainer(ds, cfg, log=lambda m: None)
        tr.fit(steps=60, progress=False)
        models.append({k: v.detach().clone() for k, v in tr.model.named_parameters()})
    for k, a in models[0].items():
        assert torch.equal(a, models[1][k]), k


def test_a_time_limit_beside_a_step_budget_does_not_move_the_schedule(tiny_scene, monkeypatch):
    # a slow start (compilation, a first step of seconds) used to put the time ahead of the steps,
    # and the learning-rate decay and upsampling followed it: two runs of one survey, the same
    # images and steps, trained different NeRFs
    import types

    from flynerf.ground.nerf import trainer as trainer_mod

    ds = load_dataset(tiny_scene, holdout_every=0)
    cfg = TrainConfig(rays_per_step=1024, model=ModelConfig(field=FieldConfig(res_schedule=(24, 32), upsample_at=(0.5,))))
    models = []
    for slow_start in (False, True):
        clock = {"t": 0.0, "calls": 0}

        def perf_counter(slow=slow_start):
            clock["calls"] += 1
            clock["t"] += 3.0 if slow and clock["calls"] < 6 else 1e-3  # a slow start, then quick steps
            return clock["t"]

        monkeypatch.setattr(trainer_mod, "time", types.SimpleNamespace(perf_counter=perf_counter))
        tr = Trainer(ds, cfg, log=lambda m: None)
        info = tr.fit(steps=30, seconds=100.0, progress=False)
        assert info["steps"] == 30  # the time limit was not reached
        models.append({k: v.detach().clone() for k, v in tr.model.named_parameters()})
    for k, a in models[0].items():
        assert torch.equal(a, models[1][k]), k
    ticks = iter(range(10**6))
    monkeypatch.setattr(trainer_mod, "time", types.SimpleNamespace(perf_counter=lambda: 20.0 * next(ticks)))
    assert Trainer(ds, cfg, log=lambda m: None).fit(steps=30, seconds=100.0, progress=False)["steps"] < 30  # but it stops a run


def test_appearance_absorbs_an_exposure_change(tiny_scene, tmp_path):
    # half the frames 25 % darker, as a camera with auto exposure gives them: the per-image
    # transforms at the default regularisation must take most of that on themselves
    import shutil

    from PIL import Image

    root = tmp_path / "exposure"
    shutil.copytree(tiny_scene, root)
    frames = json.loads((root / "transforms.json").read_text())["frames"]
    dark = set(range(0, len(frames), 2))
    for k in dark:
        p = root / frames[k]["file_path"]
        img = np.asarray(Image.open(p).convert("RGB")).astype(np.float32) * 0.75
        Image.fromarray(np.round(img).astype(np.uint8)).save(p)
    ds = load_dataset(root, holdout_every=0)
    cfg = TrainConfig(rays_per_step=2048, model=ModelConfig(field=FieldConfig(res_schedule=(24,))))
    tr = Trainer(ds, cfg, log=lambda m: None)
    tr.fit(steps=300, progress=False)
    dark_names = {frames[k]["file_path"] for k in dark}
    is_dark = torch.tensor([ds.names[i] in dark_names for i in ds.train_idx])
    assert 0 < int(is_dark.sum()) < len(is_dark)
    grey = torch.full((len(ds.train_idx), 3), 0.5)
    with torch.no_grad():
        seen = tr.model.apply_appearance(grey, torch.arange(len(ds.train_idx))).mean(1)
    ratio = float(seen[is_dark].mean() / seen[~is_dark].mean())
    assert ratio < 0.85, ratio  # 0.75 exactly absorbed; 1.0 not at all


def _ring_dataset(radius: float, background) -> NerfDataset:
    """16 cameras on a circle at eye height, looking at a point 1.5 units up the axis."""
    c2w = np.stack([geometry.look_at_cam2world([radius * np.cos(a), radius * np.sin(a), 1.0], [0, 0, 1.5])
                    for a in np.linspace(0, 2 * np.pi, 16, endpoint=False)])
    k = Intrinsics(32, 24, 30.0, 30.0, 16.0, 12.0)
    return NerfDataset(np.zeros((16, 24, 32, 3), np.float32), c2w, [k] * 16, np.arange(16), np.arange(0),
                       background, "instant-ngp", Path("."))


def test_an_unbounded_capture_s_region_of_interest_holds_its_cameras():
    """Box-less and unbounded: the contracted shell starts beyond every camera; an object
    capture on a declared background keeps the box its views' field of view holds."""
    from flynerf.ground.nerf.scene import scene_norm_for

    norm = scene_norm_for(_ring_dataset(4.0, None))
    assert norm.contracted and np.allclose(norm.center, [0, 0, 1.5], atol=1e-6)
    pos = _ring_dataset(4.0, None).cam2world[:, :3, 3]
    assert np.all(np.abs(pos - np.asarray(norm.center)) <= norm.half_size)
    obj = scene_norm_for(_ring_dataset(4.0, np.ones(3, np.float32)))
    assert not obj.contracted and obj.half_size < 0.5 * norm.half_size


def test_open_sky_is_on_by_default_for_an_upright_z_up_capture_without_a_box():
    from flynerf.ground.nerf.presets import apply_preset, upright_z_up
    from flynerf.ground.settings import replaced

    ring = _ring_dataset(4.0, None)
    assert upright_z_up(ring)
    cfg = apply_preset(TrainConfig(), ring)
    assert cfg.model.sampler.open_sky is True and cfg.distortion == 0.01
    tilted = _ring_dataset(4.0, None)  # the same capture in a frame whose up is x
    turn = np.eye(4)
    turn[:3, :3] = [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]
    tilted.cam2world = turn @ tilted.cam2world
    assert not upright_z_up(tilted) and apply_preset(TrainConfig(), tilted).model.sampler.open_sky is False
    boxed = _ring_dataset(4.0, None)
    boxed.scene_box = np.array([[-2.0, -2, 0], [2, 2, 3]])
    assert apply_preset(TrainConfig(), boxed).model.sampler.open_sky is False
    assert apply_preset(TrainConfig(), boxed).distortion == 0.0
    assert apply_preset(TrainConfig(), _ring_dataset(4.0, np.ones(3, np.float32))).model.sampler.open_sky is False
    off = apply_preset(replaced(TrainConfig(), {"model": {"sampler": {"open_sky": False}}}), ring)
    assert off.model.sampler.open_sky is False and off.distortion == 0.0
    down = _ring_dataset(4.0, None)  # nadir views have no up: not taken for an upright capture
    down.cam2world = np.stack([geometry.look_at_cam2world(c[:3, 3] + [0, 0, 5], c[:3, 3]) for c in down.cam2world])
    assert not upright_z_up(down)


def test_the_scene_presets_step_keeps_its_length_whatever_the_boxs_share():
    """A contracted scene's step is 2 voxels of a half-grid box: with a share of 0.75 it is 3 of
    the finer voxels, the same length in the scene; a bounded capture keeps its own steps."""
    from flynerf.ground.nerf.sampler import step_size
    from flynerf.ground.nerf.presets import apply_preset
    from flynerf.ground.nerf.scene import scene_norm_for

    ds = _ring_dataset(4.0, None)
    lengths = []
    for share in (0.5, 0.75):
        cfg = apply_preset(TrainConfig(inner_share=share), ds)
        assert cfg.model.sampler.step_ratio == pytest.approx(4 * share)
        lengths.append(step_size(scene_norm_for(ds, share), 160, cfg.model.sampler))
    assert lengths[0] == pytest.approx(lengths[1])
    obj = _ring_dataset(4.0, np.ones(3, np.float32))
    assert apply_preset(TrainConfig(inner_share=0.75), obj).model.sampler.step_ratio == 1.0
    assert apply_preset(TrainConfig(inner_share=0.75, preset="scene"), obj).model.sampler.step_ratio == 2.0


def _sim_sky(d: torch.Tensor) -> torch.Tensor:
    """The simulator's sky for unit directions: horizon to zenith in sqrt(up), as sim/world renders it."""
    up = d[:, 2:3].clamp(min=0).sqrt()
    return torch.tensor([0.78, 0.84, 0.92]) * (1 - up) + torch.tensor([0.33, 0.52, 0.82]) * up


def _sky_rays(az_lo: float, az_hi: float, n: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    az = torch.deg2rad(az_lo + (az_hi - az_lo) * torch.rand(n, generator=g))
    el = torch.deg2rad(25.0 * torch.rand(n, generator=g))
    return torch.stack([el.cos() * az.cos(), el.cos() * az.sin(), el.sin()], -1)


def test_the_sky_profile_carries_a_sky_seen_one_way_round_the_horizon():
    """Fitted to the sky a few views saw (azimuths 0-60 degrees, 0-25 degrees up), the
    environment map alone says little about the sky behind them; with the sky profile, which
    depends on elevation alone, the sky behind them is much nearer what was seen. At zero the profile changes nothing."""
    from flynerf.ground.nerf.model import NerfModel, SceneNorm

    norm = SceneNorm((0.0, 0.0, 0.0), 1.0, True, (1.0, 1.0, 0.5))
    seen, behind = _sky_rays(0.0, 60.0, 4096, 0), _sky_rays(150.0, 270.0, 4096, 1)
    o = torch.zeros(len(seen), 3)
    err = {}
    for bins in (0, 32):
        m = NerfModel(ModelConfig(field=FieldConfig(res_schedule=(16,)), sky_profile=bins), norm, 1, None)
        assert m.sky.shape == (3, bins)
        if bins:  # at zero the profile leaves the map as it was
            plain = NerfModel(ModelConfig(field=FieldConfig(res_schedule=(16,))), norm, 1, None)
            with torch.no_grad():
                plain.env.data = m.env.data = torch.randn_like(m.env)
                assert torch.allclose(m.background(o, behind), plain.background(o, behind), atol=1e-7)
                m.env.data.zero_()
        opt = torch.optim.Adam([m.env, m.sky], lr=0.05)
        for _ in range(400):
            opt.zero_grad()
            loss = ((m.background(o, seen) - _sim_sky(seen)) ** 2).mean()
            loss.backward()
            opt.step()
        with torch.no_grad():
            err[bins] = float(((m.background(o, behind) - _sim_sky(behind)) ** 2).mean().sqrt())
            assert float(loss.sqrt()) < 0.02, (bins, float(loss))  # both fit what was seen
    assert err[32] < 0.7 * err[0], err
    down = behind * torch.tensor([1.0, 1.0, -1.0])  # under the horizon the profile adds nothing
    with torch.no_grad():
        plain.env.data = m.env.data.clone()
        assert torch.allclose(m.background(o, down), plain.background(o, down), atol=1e-7)
        assert not torch.allclose(m.background(o, behind), plain.background(o, behind), atol=1e-3)
    with pytest.raises(ValueError, match="sky_profile must be 0"):
        NerfModel(ModelConfig(field=FieldConfig(res_schedule=(16,)), sky_profile=1), norm, 1, None)


def test_the_sky_profile_is_trained_saved_and_warm_started(tiny_scene, tmp_path):
    ds = load_dataset(tiny_scene, holdout_every=0)
    cfg = TrainConfig(model=ModelConfig(field=FieldConfig(res_schedule=(24,)), sky_profile=16))
    tr = Trainer(ds, cfg, log=lambda m: None)
    tr.fit(steps=40, progress=False)
    assert float(tr.model.sky.abs().max()) > 0  # the background rays train it
    save_run(tmp_path / "run", tr)
    model, _ = load_run(tmp_path / "run")
    assert torch.equal(model.sky, tr.model.sky)
    assert torch.equal(warm_start(tmp_path / "run", ds, log=lambda m: None).model.sky, tr.model.sky)
    assert torch.equal(resume(tmp_path / "run", ds, log=lambda m: None).model.sky, tr.model.sky)
    old = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)
    del old["sky"]  # a run saved before the profile: it loads with none
    torch.save(old, tmp_path / "run" / "checkpoint.pt")
    body = json.loads((tmp_path / "run" / "config.json").read_text())
    del body["train"]["model"]["sky_profile"]
    (tmp_path / "run" / "config.json").write_text(json.dumps(body))
    assert load_run(tmp_path / "run")[0].sky.shape == (3, 0)


def test_render_takes_a_blender_file_without_w_h(trained, tmp_path, tiny_blender):
    """Blender's transforms files have no w/h: the size is the images' when they are beside the
    file, else --size; without either, one line says what to pass (no traceback)."""
    import subprocess
    import sys

    ds, tr = trained
    save_run(tmp_path / "run", tr)
    test = json.loads((Path(tiny_blender) / "transforms_test.json").read_text())
    assert "w" not in test and "w" not in test["frames"][0]

    def render(poses, *extra):
        return subprocess.run([sys.executable, "-m", "flynerf", "render", str(tmp_path / "run"), "--poses", str(poses),
                               "--out", str(tmp_path / "out"), *extra], capture_output=True, text=True, timeout=120)

    r = render(Path(tiny_blender) / "transforms_test.json")
    assert r.returncode == 0, r.stderr
    from PIL import Image
    assert Image.open(tmp_path / "out" / "render_00000.png").size == (40, 40)  # the images' size
    alone = tmp_path / "poses_only.json"
    alone.write_text(json.dumps({**test, "frames": test["frames"][:2]}))  # no images beside it
    r = render(alone)
    assert r.returncode != 0 and "Traceback" not in r.stderr and "--size WxH" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    r = render(alone, "--size", "24x16")
    assert r.returncode == 0, r.stderr
    assert Image.open(tmp_path / "out" / "render_00001.png").size == (24, 16)


def test_the_benchmark_reports_time_a_step_samples_a_ray_and_peak_memory(tiny_blender, capsys):
    from flynerf.bench.nerf import main

    assert main(["--data", str(tiny_blender), "--steps", "20", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["steps"] == 20 and 0 < out["s_per_step"] < out["train_s"]
    assert out["samples_per_ray"] > 1 and out["peak_rss_mb"] > 100
    assert "train_psnr" not in out


def test_the_benchmark_scores_training_views_on_request(tiny_blender, capsys):
    """``--train-views N``: the fit on every Nth training view beside the held-out figures; a
    model trains to fit what it saw better than what it did not."""
    from flynerf.bench.nerf import main

    assert main(["--data", str(tiny_blender), "--steps", "150", "--train-views", "4", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["train_psnr"] > out["psnr"] > 15 and 0 < out["train_ssim"] <= 1
    with pytest.raises(SystemExit):
        main(["--data", str(tiny_blender), "--train-views", "-1"])
    assert "--train-views must be 0" in capsys.readouterr().err
