"""The evidence model learns from its evidence channels, is calibrated, exports to one ONNX file
that says what it takes, and scores what a trained run renders with the run's own images."""

import dataclasses
import json
import shutil

import numpy as np
import pytest
import torch

from flynerf.ground.evaluator.cli import ece, main as evaluator_main
from flynerf.ground.evaluator.evidence import MODEL_INPUTS, model_input
from flynerf.ground.evaluator.labels import platt
from flynerf.ground.evaluator.model import EvidenceCNN, EvidenceConfig, EvidenceEnsemble, build, calibrated_logits
from flynerf.ground.evaluator.onnx_io import Scorer, export_onnx, model_path
from flynerf.ground.evaluator.preprocess import Preprocess
from flynerf.ground.evaluator.train import fit_calibration, train_evaluator

SMALL = EvidenceConfig(input_hw=(24, 32), channels=(8, 8, 8), fc=8, dropout=0.0)
PREP = Preprocess(size=(24, 32), mean=(0.5,) * 7, std=(0.25,) * 7, inputs=MODEL_INPUTS)


def inputs(n, seed):
    """Renders of random colour whose quality only the evidence tells: high when the error map
    is low. The label flips for a tenth of them, so a calibrated model is not certain."""
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 256, (n, 24, 32, 3), dtype=np.uint8)
    err = rng.uniform(0, 0.25, n)
    stacks = np.zeros((n, 24, 32, 4), np.uint8)
    stacks[..., 0] = (err[:, None, None] * 255).astype(np.uint8)
    stacks[..., 2] = 3
    stacks[..., 3] = 255
    y = (err < 0.125).astype(int)
    flip = rng.random(n) < 0.1
    return model_input(rgb, stacks), np.where(flip, 1 - y, y), err


def test_it_learns_from_the_evidence_and_its_calibration_is_honest(tmp_path):
    torch.manual_seed(0)
    x, y, _ = inputs(256, 0)
    model, losses = train_evaluator(x, y, None, PREP, epochs=15, seed=0, model=EvidenceCNN(SMALL))
    assert losses[-1] < losses[0]
    xc, yc, _ = inputs(256, 1)
    scale, bias = fit_calibration(model, PREP(xc), yc)
    assert scale > 0
    xt, yt, err = inputs(256, 2)
    with torch.no_grad():
        p = model(torch.from_numpy(PREP(xt))).numpy()
    assert np.mean((p >= 0.5) == (err < 0.125)) > 0.9  # it ranks by the evidence, not the colours
    assert ece(p, yt) < 0.1  # a tenth of the labels are coin flips: it must not claim certainty
    path = export_onnx(model, PREP, tmp_path / "ev.onnx")
    s = Scorer(path)
    assert s.needs_evidence and s.prep.inputs == MODEL_INPUTS
    assert np.allclose(s.score(xt), p, atol=1e-4)
    with pytest.raises(ValueError, match=r"\(N, H, W, 7\)"):
        s.score(xt[..., :3])  # a render alone is not what it takes


def test_an_ensemble_scores_its_members_mean_logit_and_exports_as_one_file(tmp_path):
    """The ensemble's raw logit is its members' mean, its calibration its own; it rebuilds from
    its config, and one ONNX file scores it as torch does."""
    nets = []
    for seed in (0, 1, 2):
        torch.manual_seed(seed)
        nets.append(EvidenceCNN(SMALL).eval())
    nets[1].calibration.copy_(torch.tensor([3.0, -1.0]))  # a member's own calibration is set aside
    ens = EvidenceEnsemble.of(nets)
    x = torch.from_numpy(PREP(inputs(16, 3)[0]))
    with torch.no_grad():
        mean = torch.stack([n.raw_logits(x) for n in nets]).mean(0)
        assert torch.allclose(ens.raw_logits(x), mean, atol=1e-6)
        ens.calibration.copy_(torch.tensor([0.5, 0.25]))
        assert torch.allclose(ens(x), torch.sigmoid(0.5 * mean + 0.25), atol=1e-6)
        again = build("evidence", {**SMALL.__dict__, "members": 3})
        again.load_state_dict(ens.state_dict())
        assert torch.allclose(again.eval()(x), ens(x), atol=1e-6)
    s = Scorer(export_onnx(ens, PREP, tmp_path / "ens.onnx"))
    assert np.allclose(s.score(inputs(16, 3)[0]), ens(x).detach().numpy(), atol=1e-4)
    with pytest.raises(ValueError, match="at least 2 members, got 1"):
        EvidenceEnsemble(SMALL)


def test_a_mixture_calibration_scores_the_mean_of_its_curves_and_exports_it(tmp_path):
    """K calibration curves (one a fold): the model scores the mean of their probabilities, the
    curves are fitted one a group, a group of one class is refused, and ONNX scores as torch."""
    from flynerf.ground.evaluator.train import raw_logits, set_calibration

    torch.manual_seed(0)
    net = EvidenceCNN(dataclasses.replace(SMALL, curves=3)).eval()
    x, y, _ = inputs(60, 4)
    xp = PREP(x)
    assert np.allclose(net(torch.from_numpy(xp)).detach().numpy(), 1 / (1 + np.exp(-raw_logits(net, xp))),
                       atol=1e-6)  # three identity curves: the raw logit
    groups = np.repeat([5, 2, 9], 20)
    curves = set_calibration(net, raw_logits(net, xp), y, groups)
    assert len(curves) == 3 and curves[1] == platt(raw_logits(net, xp)[20:40], y[20:40])  # fold 2's own curve
    z = raw_logits(net, xp).astype(float)
    want = np.mean([1 / (1 + np.exp(-(a * z + b))) for a, b in curves], 0)
    with torch.no_grad():
        assert np.allclose(net(torch.from_numpy(xp)).numpy(), want, atol=1e-5)
        extreme = torch.tensor([-80.0, 0.0, 80.0])  # the logit of the mean stays finite far out
        assert torch.isfinite(calibrated_logits(net.calibration, extreme)).all()
    again = build("evidence", {**SMALL.__dict__, "curves": 3})
    again.load_state_dict(net.state_dict())
    s = Scorer(export_onnx(net, PREP, tmp_path / "mix.onnx"))
    assert np.allclose(s.score(x), want, atol=1e-4)
    with pytest.raises(ValueError, match="group 2 holds only high renders"):
        set_calibration(net, z, np.where(groups == 2, 1, y), groups)
    with pytest.raises(ValueError, match="3 calibration curves for a model built for 1"):
        set_calibration(EvidenceCNN(SMALL), z, y, groups)


def test_ece_is_zero_for_a_calibrated_score_and_large_for_an_overconfident_one():
    rng = np.random.default_rng(0)
    p = rng.uniform(0, 1, 20000)
    y = (rng.uniform(0, 1, 20000) < p).astype(int)
    assert ece(p, y) < 0.02
    assert ece(np.where(p > 0.5, 1.0, 0.0), y) > 0.2


def test_the_ece_a_calibrated_scorer_would_read_is_the_floor_of_sampling():
    from flynerf.ground.evaluator.cli import ece_if_calibrated

    rng = np.random.default_rng(0)
    sure, unsure = rng.choice([0.02, 0.98], 200), rng.uniform(0.3, 0.7, 200)
    assert ece_if_calibrated(sure) < 0.03 < ece_if_calibrated(unsure)  # mid-range scores: a noisier read
    assert ece_if_calibrated(np.resize(unsure, 20000)) < 0.02  # it falls as the renders grow
    assert ece_if_calibrated(unsure) == ece_if_calibrated(unsure)  # seeded


def test_the_nerf_bootstrap_widens_where_one_nerf_is_scored_wrong():
    from flynerf.ground.evaluator.cli import ci95_by_nerf

    rng = np.random.default_rng(0)
    nerfs = np.repeat(np.arange(12), 64)
    y = np.repeat(rng.permutation([0] * 4 + [1] * 8), 64)
    psnrs = np.where(y == 1, 26.0, 17.0) + rng.normal(0, 1, len(y))
    good = np.where(y == 1, 0.9, 0.1) + rng.uniform(-0.05, 0.05, len(y))
    ci = ci95_by_nerf(good, y, psnrs, nerfs)
    assert ci["n_nerfs"] == 12 and 0 < ci["draws"] <= 1000 and ci["roc_auc"] == [1.0, 1.0]
    assert ci["ece"][1] < 0.15
    one_wrong = np.where(nerfs == np.flatnonzero(y[::64] == 0)[0], 0.9, good)  # a low NeRF scored high
    worse = ci95_by_nerf(one_wrong, y, psnrs, nerfs)
    assert worse["ece"][1] > ci["ece"][1] + 0.1 and worse["roc_auc"][0] < 0.9
    assert worse == ci95_by_nerf(one_wrong, y, psnrs, nerfs)  # seeded
    # draws of one class only are skipped, never scored
    assert ci95_by_nerf(good[:128], np.array([1] * 64 + [0] * 64), psnrs[:128], nerfs[:128])["draws"] < 1000


def test_soft_labels_order_renders_within_a_class_and_train():
    from flynerf.ground.evaluator.labels import label, soft_label

    psnr, ssim = np.array([12.0, 19.0, 20.0, 21.0, 30.0, 15.0]), np.array([0.3, 0.6, 0.6, 0.6, 0.9, 0.7])
    t = soft_label(psnr, ssim, 1.5, 0.04)
    assert t[2] == pytest.approx(0.5) and t[5] == pytest.approx(0.5)  # on a threshold: a coin toss
    assert t[0] < t[1] < t[2] < t[3] < t[4] and t[0] < 0.01 and t[4] > 0.99
    assert all((v > 0.5) == (label(a, b) == 1) for a, b, v in zip(psnr, ssim, t) if abs(v - 0.5) > 1e-9)
    with pytest.raises(ValueError, match="positive sigmas"):
        soft_label(psnr, ssim, 0.0, 0.04)
    x, y, err = inputs(128, 0)
    soft = 1 / (1 + np.exp((err - 0.125) / 0.03))
    model, losses = train_evaluator(x, soft, None, PREP, epochs=4, seed=0, model=EvidenceCNN(SMALL))
    assert losses[-1] < losses[0]
    with pytest.raises(ValueError, match="soft targets"):
        train_evaluator(x, soft + 0.5, None, PREP, epochs=1, model=EvidenceCNN(SMALL))


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A tiny NeRF run of the totem object, and a small untrained evidence model."""
    from flynerf.ground.nerf.data import load_dataset
    from flynerf.ground.nerf.field import FieldConfig
    from flynerf.ground.nerf.model import ModelConfig
    from flynerf.ground.nerf.config import TrainConfig
    from flynerf.ground.nerf.runfolder import save_run
    from flynerf.ground.nerf.trainer import Trainer
    from flynerf.sim.blender import render_blender_dataset

    root = tmp_path_factory.mktemp("evrun")
    render_blender_dataset("totem", root / "data", size=32, n_train=24, n_val=0, n_test=4, seed=3)
    cfg = TrainConfig(rays_per_step=1024, model=ModelConfig(field=FieldConfig(res_schedule=(24,), upsample_at=())))
    tr = Trainer(load_dataset(root / "data"), cfg, log=lambda m: None)
    tr.fit(steps=150, progress=False)
    save_run(root / "run", tr)
    torch.manual_seed(0)
    export_onnx(EvidenceCNN(SMALL), PREP, root / "ev.onnx")
    return root


def score(args, capsys):
    assert evaluator_main(["score", *args]) == 0
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_score_a_run_at_poses_with_its_own_images(run, capsys):
    out = score(["--run", str(run / "run"), "--poses", str(run / "data" / "transforms_test.json"),
                 "--model", str(run / "ev.onnx"), "--json"], capsys)
    assert out["kind"] == "evidence" and len(out["probability"]) == 4 == len(out["signals"])
    assert all(0 <= p <= 1 for p in out["probability"])
    # a training camera's own pose: its references agree with the render, and it sits on a camera
    train = json.loads((run / "data" / "transforms_train.json").read_text())
    one = {**train, "frames": train["frames"][:1]}
    (run / "one.json").write_text(json.dumps(one))
    shutil.copytree(run / "data" / "train", run / "train", dirs_exist_ok=True)
    seen = score(["--run", str(run / "run"), "--poses", str(run / "one.json"), "--model", str(run / "ev.onnx"),
                  "--json"], capsys)["signals"][0]
    assert seen["nearest_m"] < 1e-6 and seen["coverage"] > 0.3  # the object: the white around it is empty space
    assert seen["err"] < min(s["err"] for s in out["signals"])  # its own image agrees best
    # the paper's model scores the same renders from the pixels alone, in the order given
    paper = score(["--run", str(run / "run"), "--poses", str(run / "data" / "transforms_test.json"), "--json",
                   "--model", str(model_path("paper"))], capsys)
    assert paper["kind"] == "paper" and len(paper["probability"]) == 4


def test_score_says_what_is_missing_in_one_line(run, tmp_path, capsys):
    poses = str(run / "data" / "transforms_test.json")
    ev = str(run / "ev.onnx")
    cases = [(["--run", str(run / "run"), "--model", ev], "--run needs --poses"),
             (["--poses", poses, "--model", ev], "--poses and --data go with --run"),
             ([str(run / "data" / "test" / "r_0.png"), "--model", ev], "takes evidence maps"),
             ([str(run / "data" / "test" / "r_0.png")], "takes evidence maps"),  # the shipped one does too
             (["--run", str(run / "run"), "--poses", poses, "--model", ev, "--data", str(tmp_path / "gone")],
              "is not there: pass the dataset's folder"),
             (["--run", str(tmp_path), "--poses", poses, "--model", ev], "not a training run")]
    for args, says in cases:
        with pytest.raises(SystemExit) as e:
            evaluator_main(["score", *args])
        assert says in str(e.value) and "\n" not in str(e.value), (args, e.value)
