"""Small building blocks shared by the backbone, the neck and the heads."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def hard_sigmoid(x: torch.Tensor) -> torch.Tensor:
    """relu6(x + 3) / 6, the gate of the backbone's squeeze-excite blocks."""
    return F.relu6(x + 3.0) / 6.0


class SqueezeExcite(nn.Module):
    """Global average -> 1x1 reduce (bias) -> ReLU -> 1x1 expand (bias) -> gate.

    The backbone gates with hard-sigmoid, the Exemplar Transformer with sigmoid;
    both keep the ``conv_reduce`` / ``conv_expand`` names of the checkpoint.
    """

    def __init__(self, channels: int, reduced: int, gate: str = "hard_sigmoid") -> None:
        super().__init__()
        self.conv_reduce = nn.Conv2d(channels, reduced, 1, bias=True)
        self.conv_expand = nn.Conv2d(reduced, channels, 1, bias=True)
        if gate not in ("hard_sigmoid", "sigmoid"):
            raise ValueError(f"unknown gate {gate!r}")
        self.gate = gate

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        s = x.mean((2, 3), keepdim=True)
        s = self.conv_expand(F.relu(self.conv_reduce(s)))
        s = hard_sigmoid(s) if self.gate == "hard_sigmoid" else torch.sigmoid(s)
        return x * s


def depthwise(channels: int, kernel: int, stride: int = 1) -> nn.Conv2d:
    """Depthwise kxk conv with padding k//2 and no bias, as everywhere in E.T.Track."""
    return nn.Conv2d(channels, channels, kernel, stride, kernel // 2, groups=channels, bias=False)


def pointwise(cin: int, cout: int, bias: bool = False) -> nn.Conv2d:
    return nn.Conv2d(cin, cout, 1, bias=bias)
