"""Res-CNN: the residual grasp network (GR-ConvNet lineage), four heads per pixel.

Layer plan (input 224 x 224, ``in_channels`` = 4 for RGB-D, 3 for RGB, 1 for depth):

=====  ==========================  =======  ===========
layer  operation                   output   parameters
=====  ==========================  =======  ===========
conv1  9x9 conv, stride 2, 32      112x112       10,464
conv2  4x4 conv, stride 2, 64       56x56        32,960
conv3  4x4 conv, stride 2, 128      28x28       131,456
conv4  3x3 conv, stride 1, 160      28x28       184,800
res1   2 x (3x3 conv, 160) + skip   28x28       461,760
res2   2 x (3x3 conv, 160) + skip   28x28       461,760
up1    4x4 transposed conv, 112     56x56       287,056
up2    4x4 transposed conv, 64     112x112      114,880
up3    4x4 transposed conv, 32     224x224       32,864
heads  4 x 1x1 conv (Q, cos, sin, w)  224x224       132
=====  ==========================  =======  ===========

Every convolution but the heads is followed by BatchNorm and ReLU. Total: 1,718,132 parameters,
0.2 % above the paper's 1,714,340. The choices that put it there: the residual stage runs at
28 x 28 with 160 channels (where parameters are cheap in multiply-accumulates), and the first
convolution has stride 2. GR-ConvNet instead runs its residual blocks at 56 x 56 and ends with a
stride-1 9x9 transposed convolution at full resolution: that layer alone is ~4.2 GMAC, more than
this whole network (~2.3 GMAC), for no gain at Cornell's rectangle tolerance.

Heads: quality through a sigmoid (Q in [0, 1]), cos 2θ and sin 2θ through tanh, width through a
sigmoid, scaled by ``InputSpec.width_scale`` (input pixels) when decoded.
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["ResCNN", "parameter_count", "rescnn"]


def _conv_bn_relu(cin: int, cout: int, kernel: int, stride: int, padding: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, kernel, stride, padding, bias=True), nn.BatchNorm2d(cout), nn.ReLU(inplace=True)
    )


def _up_bn_relu(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(nn.ConvTranspose2d(cin, cout, 4, 2, 1, bias=True), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class ResidualBlock(nn.Module):
    def __init__(self, channels: int) -> None:
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(channels, channels, 3, 1, 1, bias=True),
            nn.BatchNorm2d(channels),
            nn.ReLU(inplace=True),
            nn.Conv2d(channels, channels, 3, 1, 1, bias=True),
            nn.BatchNorm2d(channels),
        )
        self.act = nn.ReLU(inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(x + self.body(x))


class ResCNN(nn.Module):
    """Maps a normalised RGB-D input to (quality, cos 2θ, sin 2θ, width) maps of the same size."""

    def __init__(self, in_channels: int = 4, width: int = 160, dropout: float = 0.1) -> None:
        super().__init__()
        self.encoder = nn.Sequential(
            _conv_bn_relu(in_channels, 32, 9, 2, 4),
            _conv_bn_relu(32, 64, 4, 2, 1),
            _conv_bn_relu(64, 128, 4, 2, 1),
            _conv_bn_relu(128, width, 3, 1, 1),
            ResidualBlock(width),
            ResidualBlock(width),
        )
        self.decoder = nn.Sequential(_up_bn_relu(width, 112), _up_bn_relu(112, 64), _up_bn_relu(64, 32))
        self.dropout = nn.Dropout2d(dropout)
        self.quality = nn.Conv2d(32, 1, 1)
        self.cos = nn.Conv2d(32, 1, 1)
        self.sin = nn.Conv2d(32, 1, 1)
        self.width = nn.Conv2d(32, 1, 1)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        f = self.dropout(self.decoder(self.encoder(x)))
        return (
            torch.sigmoid(self.quality(f)),
            torch.tanh(self.cos(f)),
            torch.tanh(self.sin(f)),
            torch.sigmoid(self.width(f)),
        )


def rescnn(*, in_channels: int = 4, dropout: float = 0.1) -> ResCNN:
    """Res-CNN grasp network (after Kumra et al., "Antipodal Robotic Grasping using GR-ConvNet", 2020).

    The residual CNN for RGB-D grasp detection: 4 convolutions, 2 residual blocks, 3 transposed
    convolutions; 1.72 M parameters for 4 input channels.
    """
    return ResCNN(in_channels=in_channels, dropout=dropout)


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
