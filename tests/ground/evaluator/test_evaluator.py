import numpy as np
import pytest
import torch

from flynerf.ground.evaluator import EvaluatorCNN, EvaluatorConfig, LabelRule, Preprocess, Scorer, count_params, export_onnx, label
from flynerf.ground.evaluator.labels import label_ceiling, roc_auc
from flynerf.ground.evaluator.train import train_evaluator

SMALL = EvaluatorConfig(input_hw=(32, 32), fc=(32, 16))


def test_label_rule_follows_the_paper():
    # low only when both are below: Table I's 17.0 dB / 0.73 render was scored high
    assert label(17.0, 0.73) == 1
    assert label(25.0, 0.5) == 1
    assert label(19.9, 0.69) == 0
    assert label(20.0, 0.5) == 1 and label(10.0, 0.7) == 1  # thresholds are strict
    assert LabelRule(psnr_db=25.0, ssim=0.8)(24.0, 0.75) == 0


def test_roc_auc_by_ranks():
    assert roc_auc([0.1, 0.2, 0.8, 0.9], [0, 0, 1, 1]) == 1.0
    assert roc_auc([0.9, 0.8, 0.2, 0.1], [0, 0, 1, 1]) == 0.0
    assert roc_auc([0.5, 0.5, 0.5, 0.5], [0, 1, 0, 1]) == 0.5  # ties share their rank
    assert roc_auc([0.3, 0.1, 0.4, 0.2], [0, 0, 1, 1]) == 0.75
    assert np.isnan(roc_auc([0.1, 0.2], [1, 1]))


def test_label_ceiling_is_high_far_from_the_thresholds_and_a_coin_toss_on_them():
    rng = np.random.default_rng(0)
    far = label_ceiling(np.r_[rng.uniform(10, 14, 100), rng.uniform(26, 30, 100)],
                        np.r_[rng.uniform(0.2, 0.4, 100), rng.uniform(0.8, 0.95, 100)], 1.0, 0.03)
    assert far["accuracy"] > 0.99 and far["roc_auc"] > 0.99
    # on the rule's corner: the labels are split, and an estimate 1 dB / 0.03 off cannot tell them
    near = label_ceiling(rng.uniform(19.5, 20.5, 400), rng.uniform(0.685, 0.715, 400), 1.0, 0.03)
    assert 0.3 < near["accuracy"] < 0.8 and near["roc_auc"] < 0.8
    # the better the quality is known, the higher the ceiling; seeded
    psnr, ssim = rng.uniform(14, 28, 300), rng.uniform(0.4, 0.9, 300)
    tight, loose = label_ceiling(psnr, ssim, 0.25, 0.01), label_ceiling(psnr, ssim, 3.0, 0.1)
    assert tight["accuracy"] > loose["accuracy"] and tight["roc_auc"] > loose["roc_auc"]
    assert label_ceiling(psnr, ssim, 3.0, 0.1) == loose
    # the rule's thresholds move it: at 25 dB every render of 26-30 dB is still right, those at 10-14 too
    assert label_ceiling([12.0, 28.0], [0.3, 0.3], 0.1, 0.01, LabelRule(psnr_db=25.0))["accuracy"] == 1.0


@pytest.mark.parametrize("args, why", [(([], [], 1.0, 0.03), "at least one"), (([20.0], [0.7, 0.6], 1.0, 0.03), "as many"),
                                       (([20.0], [0.7], 0.0, 0.03), "positive"), (([20.0], [0.7], 1.0, -1.0), "positive")])
def test_label_ceiling_refuses_bad_input(args, why):
    with pytest.raises(ValueError, match=why):
        label_ceiling(*args)

def test_paper_size_and_default():
    assert abs(count_params(EvaluatorCNN(EvaluatorConfig.paper())) - 16.3e6) < 0.2e6
    out = EvaluatorCNN()(torch.zeros(2, 3, 96, 128))
    assert out.shape == (2,) and torch.all((out > 0) & (out < 1))


def test_export_parity_and_dynamic_batch(tmp_path):
    torch.manual_seed(0)
    m = EvaluatorCNN(SMALL)
    prep = Preprocess(size=(32, 32))
    path = export_onnx(m, prep, tmp_path / "ev.onnx")  # raises if torch and onnxruntime disagree > 1e-4
    s = Scorer(path)
    assert s.prep == prep  # preprocessing travelled with the model
    imgs = np.random.default_rng(1).integers(0, 255, (7, 40, 50, 3), dtype=np.uint8)
    with torch.no_grad():
        ref = m(torch.from_numpy(prep(imgs))).numpy()
    for bs in (1, 3, 64):
        assert np.allclose(s.score(imgs, batch_size=bs), ref, atol=1e-4)


def test_export_flushes_subnormal_weights(tmp_path):
    import onnx
    from onnx import numpy_helper

    torch.manual_seed(0)
    m = EvaluatorCNN(SMALL).eval()
    with torch.no_grad():  # as weight decay leaves dead units: subnormal weights
        m.head[1].weight[:, ::2] = 1e-40
    imgs = np.random.default_rng(1).integers(0, 255, (4, 32, 32, 3), dtype=np.uint8)
    prep = Preprocess(size=(32, 32))
    with torch.no_grad():
        ref = m(torch.from_numpy(prep(imgs))).numpy()
    path = export_onnx(m, prep, tmp_path / "ev.onnx")
    tiny = np.finfo(np.float32).tiny
    for t in onnx.load(str(path)).graph.initializer:
        a = numpy_helper.to_array(t)
        assert not ((a != 0) & (np.abs(a) < tiny)).any(), t.name
    assert np.allclose(Scorer(path).score(imgs), ref, atol=1e-6)


@pytest.mark.parametrize("bad, why", [
    (np.zeros((0, 32, 32, 3), np.uint8), "empty"),
    (np.zeros((32, 32, 3), np.uint8), "add a batch axis"),
    (np.zeros((2, 32, 32, 4), np.uint8), "shape"),
    (np.zeros((2, 32, 32, 3), np.int32), "uint8 or float"),
    (np.full((2, 32, 32, 3), np.nan, np.float32), "NaN"),
    (np.full((2, 32, 32, 3), 7.0, np.float32), r"\[0, 1\]"),
])
def test_scoring_rejects_bad_input(tmp_path, bad, why):
    s = Scorer(export_onnx(EvaluatorCNN(SMALL), Preprocess(size=(32, 32)), tmp_path / "ev.onnx"))
    with pytest.raises(ValueError, match=why):
        s.score(bad)


def test_tiny_training_learns_a_separable_split():
    # sharp textures (1) against the same textures blurred (0): a render's detail is what the CNN must see
    from scipy.ndimage import gaussian_filter

    rng = np.random.default_rng(0)
    sharp = rng.random((60, 32, 32, 3)).astype(np.float32)
    blurred = np.stack([gaussian_filter(im, sigma=(2, 2, 0)) for im in rng.random((60, 32, 32, 3)).astype(np.float32)])
    x = np.concatenate([sharp, blurred])
    y = np.array([1] * 60 + [0] * 60)
    model, losses = train_evaluator(x, y, SMALL, epochs=8, seed=0)
    assert losses[-1] < losses[0]
    test_sharp = rng.random((20, 32, 32, 3)).astype(np.float32)
    test_blur = np.stack([gaussian_filter(im, sigma=(2, 2, 0)) for im in rng.random((20, 32, 32, 3)).astype(np.float32)])
    with torch.no_grad():
        p = model(torch.from_numpy(Preprocess(size=(32, 32))(np.concatenate([test_sharp, test_blur])))).numpy()
    acc = ((p > 0.5) == np.array([1] * 20 + [0] * 20)).mean()
    assert acc >= 0.9, acc


def test_augmentation_moves_and_recolours_within_range_and_still_learns():
    from scipy.ndimage import gaussian_filter

    from flynerf.ground.evaluator.train import _jitter

    prep = Preprocess(size=(16, 16))
    rng = np.random.default_rng(1)
    x = torch.from_numpy(prep(rng.random((8, 16, 16, 3)).astype(np.float32)))
    gen = torch.Generator().manual_seed(0)
    out = _jitter(x, gen, prep, 0.3, 2)
    assert out.shape == x.shape and not torch.allclose(out, x)
    lo, hi = (0 - 0.5) / 0.25, (1 - 0.5) / 0.25  # still images in [0, 1] once normalised
    assert out.min() >= lo - 1e-5 and out.max() <= hi + 1e-5
    assert torch.equal(_jitter(x, gen, prep, 0.0, 0), x)
    sharp = rng.random((60, 32, 32, 3)).astype(np.float32)
    blurred = np.stack([gaussian_filter(im, sigma=(2, 2, 0)) for im in rng.random((60, 32, 32, 3)).astype(np.float32)])
    model, losses = train_evaluator(np.concatenate([sharp, blurred]), np.array([1] * 60 + [0] * 60), SMALL, epochs=8,
                                    seed=0, colour_jitter=0.2, shift_px=2, weight_decay=1e-4)
    with torch.no_grad():
        p = model(torch.from_numpy(Preprocess(size=(32, 32))(np.concatenate([sharp[:20], blurred[:20]])))).numpy()
    assert ((p > 0.5) == np.array([1] * 20 + [0] * 20)).mean() >= 0.9
