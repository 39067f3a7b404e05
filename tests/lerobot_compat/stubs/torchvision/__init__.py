"""Minimal stand-in for torchvision (PyPI's Linux torchvision wheels are CUDA builds that cannot load
against the CPU torch 2.13.0+cpu on this machine). lerobot.datasets only needs
`torchvision.transforms.ToTensor` (image features) and `torchvision.set_video_backend` /
`torchvision.io.VideoReader` (pyav/video_reader video decoding); neither is used for a dataset
without image/video features."""
__version__ = "0.0.0+stub"
from . import io, transforms  # noqa: F401


def set_video_backend(backend):
    raise RuntimeError("torchvision stub: video decoding via torchvision is not available")
