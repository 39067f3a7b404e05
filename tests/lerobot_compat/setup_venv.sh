#!/usr/bin/env bash
# Build the lerobot venv for the compatibility test: lerobot 0.4.4 without its dependencies (it
# pins torch < 2.11 and a CUDA torchvision), the CPU torch on this machine's disk, what
# lerobot.datasets imports, and a stand-in torchvision (see README.md here).
set -euo pipefail
venv=${1:?usage: setup_venv.sh VENV_DIR}
here=$(cd "$(dirname "$0")" && pwd)
python3 -m venv "$venv"
"$venv/bin/pip" install -q torch==2.13.0
"$venv/bin/pip" install -q --no-deps lerobot==0.4.4
"$venv/bin/pip" install -q "datasets>=4.0,<5" "huggingface-hub>=0.34.2,<0.36" "numpy<2.4" \
  "packaging>=24.2,<26" pillow "accelerate>=1.10,<2" "av>=15,<16"
site=$("$venv/bin/python" -c "import site; print(site.getsitepackages()[0])")
echo "$here/stubs" > "$site/torchvision_stub.pth"
"$venv/bin/python" -c "from lerobot.datasets.lerobot_dataset import LeRobotDataset" 2>/dev/null
echo "lerobot venv ready: $venv"
