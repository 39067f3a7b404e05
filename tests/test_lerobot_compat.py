"""lerobot's own LeRobotDataset opens an enquery trajectory pool offline, frames equal.

lerobot cannot share our venv (it pins torch < 2.11), so the test builds a venv of its own once
(``.venv-lerobot``, about a minute) with ``tests/lerobot_compat/setup_venv.sh``.
"""

import os
import subprocess
from pathlib import Path

import pytest

from enquery.datasets.pool import write_pool
from enquery.envs import evaluation_scenes
from enquery.rollouts import rollout
from enquery.rollouts.scripted import GoToGoalController

KIT = Path(__file__).parent / "lerobot_compat"
VENV = Path(__file__).resolve().parents[1] / ".venv-lerobot"


@pytest.mark.slow
@pytest.mark.skipif(os.environ.get("ENQUERY_SKIP_LEROBOT") == "1", reason="ENQUERY_SKIP_LEROBOT=1")
def test_lerobot_reads_enquery_pool(tmp_path):
    python = VENV / "bin" / "python"
    if not python.exists():
        subprocess.run(["bash", str(KIT / "setup_venv.sh"), str(VENV)], check=True, timeout=900)
    trajectories = rollout(GoToGoalController(), evaluation_scenes(5, 3), max_steps=50)
    version = write_pool(tmp_path / "pool", trajectories)
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_DATASETS_CACHE": str(tmp_path / "hf-cache")}
    result = subprocess.run([str(python), str(KIT / "check_lerobot_loads.py"), str(version.path)],
                            capture_output=True, text=True, env=env, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "OK: lerobot read 150 frames / 3 episodes" in result.stdout
