"""The image evaluation module: the paper's CNN, its ONNX export and onnxruntime scoring."""

from .labels import LabelRule, label
from .model import EvaluatorCNN, EvaluatorConfig, count_params
from .onnx_io import Scorer, default_model_path, export_onnx
from .preprocess import Preprocess, check_batch

__all__ = ["LabelRule", "label", "EvaluatorCNN", "EvaluatorConfig", "count_params", "Scorer", "default_model_path", "export_onnx",
           "Preprocess", "check_batch"]
