class VideoReader:
    def __init__(self, *a, **k):
        raise RuntimeError("torchvision stub: VideoReader is not available")
