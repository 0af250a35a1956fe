"""Target-dependent UNITER: model, tokenizer, data and the batched scorer."""

from .data.scene import Scene
from .model.config import ModelConfig, make_config
from .model.model import Batch, ModelOutput, TargetDependentUniter
from .model.tokenizer import InstructionTokenizer
from .scoring.scorer import PreparedScene, Scorer, ScoreResult

__version__ = "0.1.0"
__all__ = ["Batch", "InstructionTokenizer", "ModelConfig", "ModelOutput", "PreparedScene",
           "Scene", "ScoreResult", "Scorer", "TargetDependentUniter", "make_config"]
