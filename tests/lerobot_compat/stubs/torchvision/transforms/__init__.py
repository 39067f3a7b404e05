import numpy as np
import torch


class ToTensor:
    """PIL image / HWC uint8 array -> CHW float32 tensor in [0, 1] (same contract as torchvision)."""

    def __call__(self, pic):
        arr = np.array(pic, copy=True)
        if arr.ndim == 2:
            arr = arr[:, :, None]
        t = torch.from_numpy(arr).permute(2, 0, 1).contiguous()
        return t.float().div(255) if t.dtype == torch.uint8 else t.float()
