"""ResNet-18 written from the architecture description (He et al. 2016), with parameter names that match the
common ImageNet checkpoint layout (``conv1``, ``bn1``, ``layer1.0.conv1``, ``layer2.0.downsample.0`` …, ``fc``), so
a standard ``resnet18`` ImageNet ``state_dict`` file loads with ``strict=True``. No torchvision needed.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

#: ImageNet normalisation statistics (RGB, inputs in [0, 1]).
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class BasicBlock(nn.Module):
    expansion = 1

    def __init__(self, in_planes: int, planes: int, stride: int = 1):
        super().__init__()
        self.conv1 = nn.Conv2d(in_planes, planes, 3, stride=stride, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(planes, planes, 3, stride=1, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.downsample: nn.Module | None = None
        if stride != 1 or in_planes != planes:
            self.downsample = nn.Sequential(nn.Conv2d(in_planes, planes, 1, stride=stride, bias=False),
                                            nn.BatchNorm2d(planes))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        idt = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + idt)


class ResNet18(nn.Module):
    """ResNet-18. ``forward`` returns the 512-d pooled features (the classifier ``fc`` is kept only so that an
    ImageNet checkpoint loads unchanged; it is not used).

    Input (B, 3, H, W) ImageNet-normalised; output (B, 512).
    """

    out_dim = 512

    def __init__(self, num_classes: int = 1000):
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, stride=2, padding=1)
        self.layer1 = self._layer(64, 64, 1)
        self.layer2 = self._layer(64, 128, 2)
        self.layer3 = self._layer(128, 256, 2)
        self.layer4 = self._layer(256, 512, 2)
        self.avgpool = nn.AdaptiveAvgPool2d((1, 1))
        self.fc = nn.Linear(512, num_classes)

    @staticmethod
    def _layer(in_planes: int, planes: int, stride: int) -> nn.Sequential:
        return nn.Sequential(BasicBlock(in_planes, planes, stride), BasicBlock(planes, planes, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        x = self.layer4(self.layer3(self.layer2(self.layer1(x))))
        return torch.flatten(self.avgpool(x), 1)


def load_resnet18_weights(path: str | Path) -> ResNet18:
    """Build a :class:`ResNet18` and load an ImageNet ``state_dict`` saved with ``torch.save``.

    Raises:
        FileNotFoundError: the weights file is missing (it is not downloaded: supply it yourself).
        ValueError: the file is not a ResNet-18 state_dict (wrong or missing keys, wrong shapes).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"ResNet-18 weights file {path} not found; supply an ImageNet resnet18 state_dict saved with torch.save "
            "(e.g. the standard resnet18 ImageNet checkpoint .pth file)")
    try:
        sd = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any unreadable file is the same user error
        raise ValueError(f"{path}: not a readable torch weights file ({e})") from None
    if isinstance(sd, dict) and "state_dict" in sd and isinstance(sd["state_dict"], dict):
        sd = sd["state_dict"]
    if not isinstance(sd, dict):
        raise ValueError(f"{path}: expected a state_dict (dict of tensors), got {type(sd).__name__}")
    net = ResNet18(num_classes=sd["fc.weight"].shape[0] if "fc.weight" in sd else 1000)
    want = net.state_dict()
    missing = sorted(set(want) - set(sd))
    unexpected = sorted(set(sd) - set(want))
    bad = [k for k in want if k in sd and tuple(sd[k].shape) != tuple(want[k].shape)]
    if missing or unexpected or bad:
        raise ValueError(f"{path}: not a ResNet-18 state_dict: {len(missing)} missing keys {missing[:3]}, "
                         f"{len(unexpected)} unexpected {unexpected[:3]}, wrong shapes {bad[:3]}")
    net.load_state_dict(sd, strict=True)
    return net.eval()
