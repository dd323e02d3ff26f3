"""INS error models: named states in blocks around the 9-state navigation core.

>>> from covins.models import load_model
>>> model = load_model("sign3")          # the 50-state SIGN-III model
>>> model.layout["gyro_g2"]              # a block's slice
slice(18, 21, None)
"""

from covins.models.alignment import initial_covariance
from covins.models.blocks import BLOCK_TYPES, Block, BlockType
from covins.models.core import SEED_EARTH, BaroLoop, Drive, SphericalEarth
from covins.models.model import Alignment, ErrorModel, ModelMatrices
from covins.models.modelfile import builtin_models, load_model, model_from_dict
from covins.models.states import ErrorState, StateLayout

__all__ = ["initial_covariance", "BLOCK_TYPES", "Block", "BlockType", "SEED_EARTH", "BaroLoop",
           "Drive", "SphericalEarth", "Alignment", "ErrorModel", "ModelMatrices",
           "builtin_models", "load_model", "model_from_dict", "ErrorState", "StateLayout"]
