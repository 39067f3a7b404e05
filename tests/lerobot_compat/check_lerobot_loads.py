"""Open an enquery trajectory-pool version with lerobot's own LeRobotDataset and compare frames.

Run in the lerobot venv (see README.md here):  python check_lerobot_loads.py VERSION_FOLDER
Exits 0 when every frame of every feature equals the parquet data enquery wrote.
"""

import os
import sys
import tempfile

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("HF_DATASETS_CACHE", tempfile.mkdtemp(prefix="hf-cache-"))

import numpy as np
import pyarrow.parquet as pq
from lerobot.datasets.lerobot_dataset import LeRobotDataset


def main(root: str) -> int:
    ds = LeRobotDataset("enquery/pool", root=root)
    table = pq.read_table(os.path.join(root, "data/chunk-000/file-000.parquet")).to_pydict()
    n = len(table["index"])
    assert len(ds) == n, (len(ds), n)
    assert ds.num_episodes == len(set(table["episode_index"]))
    for i in range(n):
        item = ds[i]
        for key, values in table.items():
            got = np.asarray(item[key]).reshape(-1)
            want = np.asarray(values[i]).reshape(-1)
            if not np.allclose(got.astype(np.float64), want.astype(np.float64)):
                print(f"frame {i} feature {key}: lerobot {got} != written {want}")
                return 1
        assert item["task"] == "navigate to the goal past the human"
    print(f"OK: lerobot read {n} frames / {ds.num_episodes} episodes equal to what was written")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
