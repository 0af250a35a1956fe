"""Target-dependent UNITER: model, tokenizer, data and the batched scorer."""

from .config import ModelConfig, make_config
from .model import Batch, ModelOutput, TargetDependentUniter
from .scene import Scene
from .scorer import PreparedScene, Scorer, ScoreResult
from .tokenizer import InstructionTokenizer

__version__ = "0.1.0"
__all__ = ["Batch", "InstructionTokenizer", "ModelConfig", "ModelOutput", "PreparedScene",
           "Scene", "ScoreResult", "Scorer", "TargetDependentUniter", "make_config"]
