"""Where the shipped artefacts live in a source checkout (the main job's embedded defaults)."""

from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
CARDS = REPO_ROOT / "cards"
DATASETS = REPO_ROOT / "datasets"
RAW_POLICY = CARDS / "pi_raw"
RAW_REPLAY_BUFFER = DATASETS / "pi_raw_replay_buffer" / "versions" / "v0001" / "replay_buffer.parquet"
ENSEMBLE = CARDS / "enquery_ensemble"
