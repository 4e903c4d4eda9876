"""The ground station's NeRF engine: datasets, the grid field, training, rendering, export.

A CPU-first voxel-grid radiance field (numba kernels on the CPU, the torch reference path on a
GPU); :class:`Trainer` fits one to a :class:`NerfDataset`, a run folder on disk holds it.
"""

from .config import TrainConfig
from .data import DatasetError, NerfDataset, load_dataset
from .render import render_view
from .runfolder import load_run, resume, warm_start
from .trainer import Trainer

__all__ = ["DatasetError", "NerfDataset", "load_dataset", "render_view", "TrainConfig", "Trainer", "load_run",
           "resume", "warm_start"]
