"""``Preferences.to_imitation`` against the real ``imitation`` library, installed as the README
says (``--no-deps``, beside enquery's own gymnasium and SB3) into a folder of its own."""

from __future__ import annotations

import subprocess
import sys

import pytest


@pytest.mark.slow
def test_to_imitation_gives_imitations_own_types(tmp_path):
    target = tmp_path / "site"
    install = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--quiet",
                              "--target", str(target), "imitation==1.0.1"],
                             capture_output=True, text=True, timeout=300)
    if install.returncode:
        pytest.skip(f"imitation could not be installed here (no package index?): "
                    f"{install.stderr.strip()[-200:]}")
    code = (f"import sys; sys.path.insert(0, {str(target)!r})\n"
            "import numpy as np, enquery\n"
            "from imitation.data.types import TrajectoryWithRew\n"
            "pairs = enquery.load_preferences('enq_labels_oracle@v0001')\n"
            "converted, prefs = pairs.to_imitation()\n"
            "a, b = converted[0]\n"
            "assert isinstance(a, TrajectoryWithRew) and len(converted) == len(pairs)\n"
            "assert len(a.obs) == len(a.acts) + 1 and np.array_equal(prefs, pairs.labels())\n"
            "import gymnasium, stable_baselines3\n"
            "print(gymnasium.__version__, stable_baselines3.__version__)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=tmp_path, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    gym_version = out.stdout.split()[0]
    assert not gym_version.startswith("0.29"), "enquery's gymnasium was replaced"
