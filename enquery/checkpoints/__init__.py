"""The checkpoint format shared by every model enquery saves.

A checkpoint is a folder with ``config.json`` (everything needed to rebuild the model and the
task it was trained for), ``model.safetensors`` (the weights) and ``README.md`` (a model card
with Hugging Face style YAML front matter). Loading never unpickles anything.
"""

from enquery.checkpoints.card import ModelCard, render_card
from enquery.checkpoints.folder import (
    CARD_FILE,
    CONFIG_FILE,
    WEIGHTS_FILE,
    CheckpointError,
    atomic_folder,
    check_target,
    claim_run_folder,
    folder_kind,
    read_config,
    read_weights,
    write_checkpoint,
)

__all__ = [
    "CARD_FILE",
    "CONFIG_FILE",
    "WEIGHTS_FILE",
    "CheckpointError",
    "ModelCard",
    "atomic_folder",
    "check_target",
    "claim_run_folder",
    "folder_kind",
    "read_config",
    "read_weights",
    "render_card",
    "write_checkpoint",
]
