"""The evaluator's training data: renders of deliberately varied NeRFs, with ground truth.

Over the *training* scenes of ``sim/world`` only (test scenes are refused), NeRFs of varied
quality are trained — few to many views, short to long training, pose noise, dark or noisy
inputs — and rendered from poses that have ground truth. Every render is compared with the
truth (PSNR, SSIM) and labelled with the paper's rule. Two kinds of variant:

* ``sphere`` (:func:`plan_variants`): trained and rendered on a sphere band around the scene —
  the whole NeRF good or bad, by its settings;
* ``survey`` (:func:`plan_coverage_variants`): trained from the mission's own first flight (a
  rectangle survey above the scene, the region of interest as its box) and rendered from
  poses drawn as the mission's held-out ones are (anywhere in the flight volume, facing the
  scene, clear of it) — one NeRF, good where the survey saw and bad where it did not: the
  poorly covered regions the evaluator must find. The survey flies at the mission's altitude
  (2 m above the scene) or, with ``survey_alt_offset_m``, higher: from there its steeper views
  never see the horizon, so the NeRF's sky is a guess (flat grey) wherever a held-out view
  looks above the horizon — a failure the default altitude over low training scenes never
  shows, and one the mission meets over tall scenes.

Either kind may be *restyled* (:func:`plan_restyled_variants`): the training scene's geometry
with every surface and the sun drawn at random, so the data is not the training scenes' own looks only.
Any variant may be trained with the open sky (``open_sky_margin_deg``; ``flynerf evaluator
dataset --open-sky``) and, with it, the far ground (``far_ground_m``; ``--far-ground M``), as the
mission trains by default: its renders show the environment map's clean sky and the far-ground
texture where the others show the grid's fog. ``inner_share`` (``--inner-share S``) gives the box of
interest the mission's share of the grid instead of the engine's, and ``sky_profile`` (``--sky-profile N``,
with the open sky) the mission's sky profile: a learned sky colour by elevation above the horizon. A
variant's :meth:`NerfVariant.recipe` is the engine's config these give; each row records it, and a
shipped model's card the one its NeRFs shared (``MissionConfig.nerf`` is the mission's).

Every render also has its evidence (:mod:`.evidence`: the NeRF's training images reprojected
into it through its depth), as the ground station would compute it: the maps in
``OUT/evidence/<nerf>_<k>.png`` (RGBA: error, spread, views, opacity) and their summary, with the
nearest training camera, in the row's ``signals``.

Layout: ``OUT/renders/<nerf>_<k>.png``, ``OUT/rows/<nerf>.jsonl`` (one row per render: scene,
scene seed, NeRF settings, pose, PSNR, SSIM, label, path, evidence) and ``OUT/manifest.csv`` rebuilt from
the rows. A NeRF counts as done once its rows file exists (written atomically after its
renders), so a run stopped anywhere continues where it was. ``balanced.csv`` lists a 50/50
subset of the classes, as the paper trained on.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flynerf.ground.settings import replaced
from flynerf.shared.files import atomic_write

from .labels import LabelRule

# torch, the NeRF engine and the simulator are imported where a NeRF is trained or a scene drawn:
# planning and reading variants and rows needs neither.

__all__ = ["NerfVariant", "row_recipe", "default_recipe", "plan_variants", "plan_coverage_variants", "plan_restyled_variants", "plan_heldout_variants",
           "generate", "pending", "add_truth_rows", "load_rows", "balanced"]


@dataclass(frozen=True)
class NerfVariant:
    scene: str
    scene_seed: int
    n_views: int
    train_steps: int
    pose_noise_m: float = 0.0
    gain: float = 1.0
    noise_std: float = 0.0
    seed: int = 0
    coverage: str = "sphere"  #: "sphere" or "survey" (see the module docstring)
    survey_alt_offset_m: float = 0.0  #: survey coverage: fly this much above the mission's survey altitude
    restyle: int = 0  #: > 0: the scene's surfaces and sun re-drawn with this seed (``sim.world.restyle``)
    open_sky_margin_deg: float | None = None
    """None: the trainer's preset (off for the simulator's datasets, which declare their box);
    a number: the NeRF is trained with the open sky and this horizon margin, as the mission
    trains by default (``MissionConfig.nerf``: 3 degrees)"""
    far_ground_m: float | None = None
    """with ``open_sky_margin_deg``: the ground farther out than this from the box's centre is
    the model's far-ground texture, as in the mission (40 m); None:
    the trainer's default (nowhere)"""
    inner_share: float | None = None
    """the share of the contracted grid the box of interest takes (``TrainConfig.inner_share``);
    None: the engine's default (0.5). The mission trains at 0.85, whose renders resolve fine
    ground the default's blur"""
    sky_profile: int = 0
    """with ``open_sky_margin_deg``: the sky profile's cells (``ModelConfig.sky_profile``; 0 =
    none, the engine's default). The mission's NeRFs have 8"""

    def __post_init__(self):
        for name, on in (("sky_profile", self.sky_profile), ("far_ground_m", self.far_ground_m is not None)):
            if on and self.open_sky_margin_deg is None:
                raise ValueError(f"{name} needs the open sky (open_sky_margin_deg): it is part of it")
        self.recipe()  # the engine's configs check the values

    def recipe(self):
        """The :class:`~flynerf.ground.nerf.config.TrainConfig` this variant's NeRF trains with."""
        from flynerf.ground.nerf.config import TrainConfig  # torch, deferred as this module's other imports of it

        sky = {"open_sky": self.open_sky_margin_deg is not None}  # off: what the preset gives a dataset with a box
        if self.open_sky_margin_deg is not None:
            sky["horizon_margin_deg"] = self.open_sky_margin_deg
        if self.far_ground_m is not None:
            sky["far_ground_m"] = self.far_ground_m
        return replaced(TrainConfig(seed=self.seed), {"model": {"sky_profile": self.sky_profile, "sampler": sky},
                                                       **({} if self.inner_share is None else {"inner_share": self.inner_share})})

    @property
    def name(self) -> str:
        return (f"{self.scene}-s{self.scene_seed}-v{self.n_views}-t{self.train_steps}-p{self.pose_noise_m:g}"
                f"-g{self.gain:g}-n{self.noise_std:g}-r{self.seed}" + ("" if self.coverage == "sphere" else f"-c{self.coverage}")
                + (f"-a{self.survey_alt_offset_m:g}" if self.survey_alt_offset_m else "")
                + (f"-x{self.restyle}" if self.restyle else "")
                + (f"-o{self.open_sky_margin_deg:g}" if self.open_sky_margin_deg is not None else "")
                + (f"-f{self.far_ground_m:g}" if self.far_ground_m is not None else "")
                + (f"-i{self.inner_share:g}" if self.inner_share is not None else "")
                + (f"-k{self.sky_profile}" if self.sky_profile else ""))


def row_recipe(row: dict) -> dict:
    """The NeRF recipe a dataset row's render came from (:func:`~flynerf.ground.nerf.config.recipe`;
    rows from before rows recorded it: their variant's)."""
    if "recipe" in row:
        out = dict(row["recipe"])
        for k, before in (("tv_density", 0.02), ("tv_colour", 0.005)):
            if out.get(k) == before:  # recorded before the preset kept a TV weight: the preset's trained
                out[k] = None
        return out
    from flynerf.ground.nerf.config import recipe

    known = {f.name for f in dataclasses.fields(NerfVariant)}
    return recipe(NerfVariant(**{k: v for k, v in row["settings"].items() if k in known}).recipe())


def default_recipe() -> dict:
    """The recipe of a variant that sets nothing: the engine's defaults, the open sky off as the
    preset leaves it for the simulator's datasets (they declare their box)."""
    from flynerf.ground.nerf.config import recipe

    return recipe(NerfVariant("any", 0, 1, 1).recipe())


def plan_variants(scenes: list[str], n_nerfs: int, seed: int = 0, max_steps: int = 1500,
                  split: str = "train") -> list[NerfVariant]:
    """A seeded spread of NeRF settings over ``scenes`` (training scenes only, unless
    ``split="test"`` asks for held-out evaluation data: see :func:`plan_heldout_variants`)."""
    from flynerf.sim.world import check_split

    check_split(scenes, split, "the evaluator's data" if split == "train" else "the evaluator's held-out data")
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n_nerfs):
        out.append(NerfVariant(
            scene=scenes[i % len(scenes)],
            scene_seed=int(rng.integers(0, 1000)),
            n_views=int(rng.choice([6, 10, 16, 24, 40, 60])),
            train_steps=int(rng.choice([max_steps // 20, max_steps // 8, max_steps // 3, max_steps])),
            pose_noise_m=float(rng.choice([0.0, 0.0, 0.05, 0.2])),
            gain=float(rng.choice([1.0, 1.0, 1.0, 0.45])),
            noise_std=float(rng.choice([0.0, 0.0, 0.04])),
            seed=i,
        ))
    return out


def plan_coverage_variants(scenes: list[str], n_nerfs: int, seed: int = 0,
                           alt_offsets_m: tuple[float, ...] | None = None, split: str = "train") -> list[NerfVariant]:
    """NeRFs of the mission's first flight over ``scenes`` (training scenes only): survey
    sizes and training lengths around the demo's (40 poses, ~600 steps in its 100 s). With
    ``alt_offsets_m`` each survey flies one of those heights above the mission's altitude (a
    separate seeded set: the default-altitude set keeps its names and draws)."""
    from flynerf.sim.world import check_split

    check_split(scenes, split, "the evaluator's data" if split == "train" else "the evaluator's held-out data")
    high = bool(alt_offsets_m)
    rng = np.random.default_rng((20_000 if high else 10_000) + seed)
    return [NerfVariant(scene=scenes[i % len(scenes)], scene_seed=int(rng.integers(0, 1000)),
                        n_views=int(rng.choice([16, 28, 40, 60])), train_steps=int(rng.choice([250, 500, 800, 1200])),
                        pose_noise_m=float(rng.choice([0.0, 0.0, 0.03])), noise_std=float(rng.choice([0.0, 0.02])),
                        seed=(2000 if high else 1000) + i, coverage="survey",
                        survey_alt_offset_m=float(rng.choice(alt_offsets_m)) if high else 0.0)
            for i in range(n_nerfs)]


def plan_restyled_variants(scenes: list[str], n_nerfs: int, seed: int = 0, max_steps: int = 1500) -> list[NerfVariant]:
    """NeRFs of the training scenes with their surfaces re-dressed (``sim.world.restyle``), so
    that the data holds more looks than the training scenes' own: alternately a sphere variant
    and a survey variant, each drawn as :func:`plan_variants` and :func:`plan_coverage_variants`
    draw theirs (a separate seeded set; the other sets keep their names and draws)."""
    n_sphere, n_survey = (n_nerfs + 1) // 2, n_nerfs // 2
    sphere = plan_variants(scenes, n_sphere, 30_000 + seed, max_steps)
    survey = plan_coverage_variants(scenes, n_survey, 30_000 + seed)
    out = []
    for i in range(n_nerfs):
        v = sphere[i // 2] if i % 2 == 0 else survey[i // 2]
        out.append(dataclasses.replace(v, scene=scenes[i % len(scenes)], seed=3000 + i, restyle=1 + i))
    return out


def plan_heldout_variants(scenes: list[str] | None = None, nerfs_per_scene: int = 4, seed: int = 4242) -> list[NerfVariant]:
    """Evaluation data on the simulator's *test* scenes (the ones the mission is demonstrated
    on), never for training: half sphere NeRFs, half NeRFs of the mission's survey, per scene.
    ``flynerf evaluator train --test-data`` measures a model on them, so a model trained on every
    training scene is still judged on scenes it never saw — the scenes the planner meets."""
    from flynerf.sim.world import SPLITS

    scenes = list(SPLITS["test"]) if scenes is None else scenes
    n_sphere = (nerfs_per_scene + 1) // 2 * len(scenes)
    n_survey = nerfs_per_scene // 2 * len(scenes)
    return (plan_variants(scenes, n_sphere, seed, split="test")
            + plan_coverage_variants(scenes, n_survey, seed, split="test"))


def _scene_of(settings: dict):
    """The scene a variant (its settings, as a row records them) was trained and judged on."""
    from flynerf.sim.world import get_scene, restyle

    scene = get_scene(settings["scene"], settings["scene_seed"])
    return restyle(scene, settings["restyle"]) if settings.get("restyle") else scene


def _poses(v: NerfVariant, scene, eval_views: int):
    """(training poses, evaluation poses, the NeRF's box or None) of a variant."""
    from flynerf.sim.dataset import eval_sphere_poses, survey_poses

    if v.coverage == "sphere":
        return (eval_sphere_poses(scene, v.n_views, seed=1000 + v.seed),
                eval_sphere_poses(scene, eval_views, seed=v.seed + 7), None)
    if v.coverage != "survey":
        raise ValueError(f"unknown coverage {v.coverage!r}: sphere or survey")
    from flynerf.sim.groundtruth import SimTruth

    train = survey_poses(scene, v.n_views, above_m=2.0 + v.survey_alt_offset_m)  # the mission's flies 2 m above
    captured = np.array([p.position_m for p in train])
    held = SimTruth(scene).heldout_poses(eval_views, np.array(scene.flight_volume_array()), scene.look_at, captured,
                                         2.0, 2.0, v.seed + 7)
    lo, hi = scene.bounds_array()
    return train, held, [list(map(float, lo)), list(map(float, hi))]


def _one(v: NerfVariant, out: Path, eval_views: int, size: tuple[int, int], rule: LabelRule) -> list[dict]:
    import math

    from PIL import Image

    from flynerf.ground.metrics import psnr, ssim
    from flynerf.ground.nerf.data import load_dataset
    from flynerf.ground.nerf.render import render_view
    from flynerf.ground.nerf.config import recipe
    from flynerf.ground.nerf.trainer import Trainer
    from flynerf.shared import geometry
    from flynerf.shared.messages import CapturePose, Intrinsics
    from flynerf.sim.camera import CameraRealism
    from flynerf.sim.dataset import render_dataset
    from flynerf.sim.world import render

    from .evidence import ReferenceViews, evidence_signals

    scene = _scene_of(dataclasses.asdict(v))
    w, h = size
    f = 0.5 * w / math.tan(math.radians(69.4) / 2)
    intr = Intrinsics(w, h, f, f, w / 2, h / 2)
    rng = np.random.default_rng(v.seed)
    train_poses, eval_poses, box = _poses(v, scene, eval_views)
    with tempfile.TemporaryDirectory(prefix="flynerf-evds-") as tmp:
        realism = CameraRealism(gain=v.gain, noise_std=v.noise_std, seed=v.seed)
        render_dataset(scene, train_poses, Path(tmp), intr, realism=realism)
        if box is not None:  # the mission trains on its region of interest
            body = json.loads((Path(tmp) / "transforms.json").read_text())
            body["scene_bounds"] = box
            (Path(tmp) / "transforms.json").write_text(json.dumps(body))
        if v.pose_noise_m > 0:  # the NeRF is told slightly wrong poses, as from a noisy drone
            body = json.loads((Path(tmp) / "transforms.json").read_text())
            for fr in body["frames"]:
                fr["transform_matrix"][0][3] += float(rng.normal(0, v.pose_noise_m))
                fr["transform_matrix"][1][3] += float(rng.normal(0, v.pose_noise_m))
                fr["transform_matrix"][2][3] += float(rng.normal(0, v.pose_noise_m))
            (Path(tmp) / "transforms.json").write_text(json.dumps(body))
        ds = load_dataset(tmp, holdout_every=0)
        tr = Trainer(ds, v.recipe(), log=lambda m: None)
        tr.fit(steps=v.train_steps, progress=False)
        refs = ReferenceViews.from_model(tr.model, ds.cam2world, ds.intrinsics, ds.images)  # what the station holds
    rows = []
    (out / "evidence").mkdir(exist_ok=True)
    for k, pose in enumerate(eval_poses):
        c2w = geometry.cam2world_from_yaw_pitch(pose.position_m, pose.yaw_deg, pose.pitch_deg)
        view = render_view(tr.model, c2w, intr)
        pred = view.rgb
        gt = render(scene, c2w, intr).rgb
        p, s = psnr(pred, gt), ssim(pred, gt)
        rel = f"renders/{v.name}_{k:03d}.png"
        Image.fromarray((pred * 255 + 0.5).astype(np.uint8)).save(out / rel)
        t_ev = time.perf_counter()
        ev = refs.evidence(c2w, intr, view.rgb, view.depth, view.acc)
        ev_ms = 1000 * (time.perf_counter() - t_ev)
        ev_rel = f"evidence/{v.name}_{k:03d}.png"
        Image.fromarray(ev.stack(), "RGBA").save(out / ev_rel)
        rows.append({"path": rel, "scene": v.scene, "nerf": v.name, "settings": dataclasses.asdict(v), "recipe": recipe(v.recipe()),
                     "pose": CapturePose.to_dict(pose), "psnr": round(p, 4), "ssim": round(s, 5),
                     "label": rule(p, s), "evidence": ev_rel, "evidence_ms": round(ev_ms, 2),
                     "signals": {k_: round(x, 5) for k_, x in evidence_signals(ev, c2w, ds.cam2world).items()}})
    return rows


def generate(out: str | Path, variants: list[NerfVariant], eval_views: int = 64, size=(128, 96),
             rule: LabelRule = LabelRule(), progress=print) -> Path:
    """Train, render and label every variant not done yet; returns the manifest path."""
    out = Path(out)
    (out / "renders").mkdir(parents=True, exist_ok=True)
    (out / "rows").mkdir(exist_ok=True)
    t0 = time.perf_counter()
    for i, v in enumerate(variants):
        path = _rows_path(out, v)
        if path.is_file():
            continue
        rows = _one(v, out, eval_views, size, rule)
        atomic_write(path, "".join(json.dumps(r) + "\n" for r in rows))
        lows = sum(r["label"] == 0 for r in rows)
        progress(f"[{i + 1}/{len(variants)}] {v.name}: {len(rows)} renders, {lows} low, "
                 f"mean PSNR {np.mean([r['psnr'] for r in rows]):.1f} dB ({time.perf_counter() - t0:.0f} s)")
    rows = load_rows(out)
    with open(out / "manifest.csv", "w", newline="") as f:
        wr = csv.writer(f)
        wr.writerow(["path", "scene", "nerf", "psnr", "ssim", "label"])
        for r in rows:
            wr.writerow([r["path"], r["scene"], r["nerf"], r["psnr"], r["ssim"], r["label"]])
    bal = balanced(rows)
    with open(out / "balanced.csv", "w", newline="") as f:
        wr = csv.writer(f)
        wr.writerow(["path", "label"])
        for r in bal:
            wr.writerow([r["path"], r["label"]])
    return out / "manifest.csv"


def _rows_path(out: Path, v: NerfVariant) -> Path:
    return out / "rows" / f"{v.name}.jsonl"


def pending(out: str | Path, variants: list[NerfVariant]) -> list[NerfVariant]:
    """The variants :func:`generate` would still train into ``out``, in their order."""
    return [v for v in variants if not _rows_path(Path(out), v).is_file()]


def add_truth_rows(out: str | Path, size=(128, 96), progress=print) -> int:
    """Add the ground-truth render at every NeRF row's pose, labelled high quality (a perfect
    render is one): without them the CNN learns that fine texture — which a NeRF of few views
    blurs away — looks like the noise of a bad NeRF, and calls sharp renders low. Written as
    ``rows/truth-<nerf>.jsonl`` rows marked ``"truth": true`` (resumable like the rest);
    evaluation on held-out scenes leaves them out. Measured on the shipped setting (village held
    out): accuracy 0.65 -> 0.53 and ROC AUC 0.98 -> 0.95 with them, so they are opt-in."""
    import math

    from PIL import Image

    from flynerf.shared import geometry
    from flynerf.shared.messages import CapturePose, Intrinsics
    from flynerf.sim.world import render

    out = Path(out)
    w, h = size
    f = 0.5 * w / math.tan(math.radians(69.4) / 2)
    intr = Intrinsics(w, h, f, f, w / 2, h / 2)
    added = 0
    for path in sorted((out / "rows").glob("*.jsonl")):
        if path.name.startswith("truth-") or (path.parent / f"truth-{path.name}").is_file():
            continue
        rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
        new = []
        for r in rows:
            st = r["settings"]
            pose = CapturePose.from_dict(r["pose"], 0)
            c2w = geometry.cam2world_from_yaw_pitch(pose.position_m, pose.yaw_deg, pose.pitch_deg)
            gt = render(_scene_of(st), c2w, intr).rgb
            rel = r["path"].replace("renders/", "renders/truth-")
            Image.fromarray((np.clip(gt, 0, 1) * 255 + 0.5).astype(np.uint8)).save(out / rel)
            new.append({**r, "path": rel, "nerf": f"truth-{r['nerf']}", "psnr": 99.0, "ssim": 1.0, "label": 1,
                        "truth": True})
        atomic_write(path.parent / f"truth-{path.name}", "".join(json.dumps(x) + "\n" for x in new))
        added += len(new)
        progress(f"truth renders for {path.stem}: {len(new)}")
    return added


def load_rows(out: str | Path) -> list[dict]:
    rows = []
    for p in sorted((Path(out) / "rows").glob("*.jsonl")):
        rows += [json.loads(line) for line in p.read_text().splitlines() if line.strip()]
    return rows


def balanced(rows: list[dict], seed: int = 0) -> list[dict]:
    """Equal numbers of low and high renders (the larger class subsampled, seeded)."""
    rng = np.random.default_rng(seed)
    low = [r for r in rows if r["label"] == 0]
    high = [r for r in rows if r["label"] == 1]
    n = min(len(low), len(high))
    pick = lambda xs: [xs[i] for i in sorted(rng.choice(len(xs), n, replace=False))] if n else []
    return pick(low) + pick(high)
