"""The networks: neural texture pyramids, MLPs, the neural BTF and its weights file."""

from .config import CONFIG_NAMES, ModelConfig, config_name, poster_config
from .neural_btf import NeuralBTF

__all__ = ["CONFIG_NAMES", "ModelConfig", "NeuralBTF", "config_name", "poster_config"]
