"""E.T.Track: LightTrack-Mobile backbone, pixel-wise fusion, Exemplar Transformer heads."""

from __future__ import annotations

import torch
from torch import nn

from .backbone import Backbone
from .exemplar_transformer import ExemplarTransformer
from .heads import ClsPredHead, FeatureFusor, Neck, RegPredHead, SepConvBNReLU

# Depthwise kernel of each Exemplar Transformer layer, in order.
CLS_EXEMPLAR_KERNELS = (5, 3, 3, 3)
REG_EXEMPLAR_KERNELS = (3, 3, 3, 3, 5, 5)


class ETTrack(nn.Module):
    """The released E.T.Track network (search 256, stride 16, 4 exemplars, temperature 2).

    Attribute names follow the official checkpoint so that its ``state_dict``
    loads strictly. ``template`` and ``track`` are the two halves the tracker
    (and the ONNX export) run: once per target, and once per frame.
    """

    stride = 16
    template_size = 127

    def __init__(self, exemplars: int = 4, temperature: float = 2.0) -> None:
        super().__init__()
        self.backbone_net = Backbone()
        self.neck = Neck(Backbone.out_channels)
        self.feature_fusor = FeatureFusor(64, 128)

        self.cls_branch_1 = SepConvBNReLU(128, 256, 5)
        for i, k in enumerate(CLS_EXEMPLAR_KERNELS, start=2):
            setattr(self, f"cls_branch_{i}", ExemplarTransformer(256, k, exemplars, temperature=temperature))
        self.cls_branch_6 = SepConvBNReLU(256, 256, 3)
        self.cls_pred_head = ClsPredHead(256)

        self.bbreg_branch_1 = SepConvBNReLU(128, 192, 3)
        for i, k in enumerate(REG_EXEMPLAR_KERNELS, start=2):
            setattr(self, f"bbreg_branch_{i}", ExemplarTransformer(192, k, exemplars, temperature=temperature))
        self.bbreg_branch_8 = SepConvBNReLU(192, 192, 5)
        self.reg_pred_head = RegPredHead(192, self.stride)

    def cls_layers(self) -> list[nn.Module]:
        return [getattr(self, f"cls_branch_{i}") for i in range(1, 7)]

    def reg_layers(self) -> list[nn.Module]:
        return [getattr(self, f"bbreg_branch_{i}") for i in range(1, 9)]

    def template(self, z: torch.Tensor) -> torch.Tensor:
        """Template crop(s) (N,3,127,127), normalised -> features (N,96,8,8) with BN_z applied."""
        return self.neck.BN_z(self.backbone_net(z))

    def track(self, template_features: torch.Tensor, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Template features + normalised search crop(s) -> (cls (N,1,S,S), reg (N,4,S,S))."""
        xf = self.neck.BN_x(self.backbone_net(x))
        fused = self.feature_fusor(template_features, xf)
        c = fused
        for layer in self.cls_layers():
            c = layer(c)
        r = fused
        for layer in self.reg_layers():
            r = layer(r)
        return self.cls_pred_head(c), self.reg_pred_head(r)

    def forward(self, z: torch.Tensor, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.track(self.template(z), x)
