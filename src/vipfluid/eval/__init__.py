"""The evaluation harness (§5.2): Table 1 (quality), Table 2 (performance) and the figures."""
from .config import PRESETS, EvalConfig, eval_config

__all__ = ["PRESETS", "EvalConfig", "eval_config"]
