"""lerobot's own LeRobotDataset opens an enquery trajectory pool offline, frames equal.

lerobot cannot share our venv (it pins torch < 2.11), so the test builds a venv of its own once
(``.venv-lerobot``, about a minute) with ``tests/lerobot_compat/setup_venv.sh``.
"""

import os
import subprocess
from pathlib import Path

import pytest

from enquery import paths
from enquery.datasets.pool import write_pool
from enquery.datasets.versions import open_version
from enquery.envs import evaluation_scenes
from enquery.rollouts import rollout
from enquery.rollouts.scripted import GoToGoalController

KIT = Path(__file__).parent / "lerobot_compat"
VENV = Path(__file__).resolve().parents[1] / ".venv-lerobot"
SKIP = pytest.mark.skipif(os.environ.get("ENQUERY_SKIP_LEROBOT") == "1",
                          reason="ENQUERY_SKIP_LEROBOT=1")


def _lerobot_python() -> Path:
    python = VENV / "bin" / "python"
    if not python.exists():
        subprocess.run(["bash", str(KIT / "setup_venv.sh"), str(VENV)], check=True, timeout=900)
    return python


def _check(python: Path, folder: Path, cache: Path) -> str:
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_DATASETS_CACHE": str(cache)}
    result = subprocess.run([str(python), str(KIT / "check_lerobot_loads.py"), str(folder)],
                            capture_output=True, text=True, env=env, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    return result.stdout


@pytest.mark.slow
@SKIP
@pytest.mark.parametrize("name", ["bl_pool", "enq_pool"])
def test_lerobot_reads_published_pools(tmp_path, name):
    version = open_version(paths.DATASETS / name)
    out = _check(_lerobot_python(), version.path, tmp_path / "hf-cache")
    assert f"/ {version.manifest['episodes']} episodes" in out


@pytest.mark.slow
@SKIP
def test_lerobot_reads_enquery_pool(tmp_path):
    python = _lerobot_python()
    trajectories = rollout(GoToGoalController(), evaluation_scenes(5, 3), max_steps=50)
    version = write_pool(tmp_path / "pool", trajectories)
    assert "OK: lerobot read 150 frames / 3 episodes" in _check(python, version.path,
                                                                 tmp_path / "hf-cache")
