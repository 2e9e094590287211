"""Network configuration.

The architecture is fixed; what varies is a handful of integers, exactly the fields of the
kernel blob's 64-byte config block (`kernel/src/blob.rs`, `ModelConfig`):

| field               | blob offset | paper | edge | meaning                                         |
|---------------------|-------------|-------|------|-------------------------------------------------|
| architecture        | 0           | 0     | 1    | width configuration id                          |
| feature_channels    | 4           | 16    | 8    | FPN half-resolution head F (FPN base = F / 2)   |
| drp_channels        | 8           | 16    | 8    | DRP width C_r (MFE, DPM; DPM MLP hidden = 2 C_r) |
| unet_base_channels  | 12          | 8     | 4    | 3-D U-Net base B (levels B, 2B, 4B, 8B)         |
| candidates[3]       | 16, 20, 24  | 48 32 8 | 48 32 8 | depth candidates per stage                |
| ndr_channels        | 28          | 8     | 4    | NDR width                                        |

Everything else is a constant of the architecture (documented in docs/architecture.md) and is
the same for both configurations. The ablation switches (`use_drp`, `aggregation`, `use_ndr`)
are training-time variants of the twin; the kernel implements the full model only.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

# ---- architecture constants (not in the blob; both configs share them) ----
#: Channels of GoMVS's pixel-wise view-weight net (1 -> 16 -> 8 -> 1, 1x1x1 convs).
VIEW_WEIGHT_CHANNELS = (16, 8)
#: DPM MLP expansion ratio (hidden = ratio * C_r).
DPM_MLP_RATIO = 2
#: NCA offsets are `MAX_OFFSET_PX * tanh(raw)` pixels at the layer's level.
MAX_OFFSET_PX = 2.0
#: NCA neighbourhood is K x K.
NCA_K = 3
#: Range floor as a fraction of the camera file's depth interval (A4).
RANGE_FLOOR_INTERVALS = 1e-3
#: Initial range of each stage as a fraction of (d_max - d_min); it sets the DPM heads' bias
#: init (each of the two heads gives half of it).
RANGE_INIT_FRACTION = (0.5, 0.1, 0.025)
#: "w/o DRP" ablation: CasMVSNet interval ratios and base interval (d_max - d_min) / 192.
FIXED_RANGE_RATIOS = (4.0, 2.0, 1.0)
FIXED_RANGE_BASE_DEPTHS = 192
#: View fusion epsilon (GoMVS).
FUSION_EPS = 1e-5
#: Layer norm epsilon (PyTorch default).
LN_EPS = 1e-5
#: Image normalisation epsilon: (x - mean) / (std + eps), per image, per channel (A16).
IMAGE_STD_EPS = 1e-8


@dataclass(frozen=True)
class ModelConfig:
    """The blob config block plus the twin's ablation switches."""

    architecture: int
    feature_channels: int
    drp_channels: int
    unet_base_channels: int
    candidates: tuple[int, int, int]
    ndr_channels: int
    # Ablations (paper Table "Ablation Study"); the defaults are the full model.
    use_drp: bool = True  # False: "w/o DRP", fixed predefined ranges
    aggregation: str = "nca"  # "nca" or "gca" (GoMVS: no offsets, no omega_f)
    use_ndr: bool = True  # False: bilinear upsampling only
    # Training option, not in the blob: a learned shift of each stage's range heads that only
    # the depth losses train (drp.py); the export folds it into the heads' biases.
    learned_range_shift: bool = False

    @property
    def fpn_base(self) -> int:
        return self.feature_channels // 2

    def validate(self) -> None:
        if self.feature_channels < 2 or self.feature_channels % 2:
            raise ValueError("feature_channels must be even and >= 2 (FPN base = F / 2)")
        for v in (self.drp_channels, self.unet_base_channels, self.ndr_channels):
            if not 1 <= v <= 1024:
                raise ValueError("channel counts must be in 1..=1024")
        if len(self.candidates) != 3 or any(not 2 <= c <= 256 for c in self.candidates):
            raise ValueError("three candidate counts in 2..=256")
        if self.aggregation not in ("nca", "gca"):
            raise ValueError("aggregation is 'nca' or 'gca'")

    def blob_fields(self) -> dict[str, int]:
        """The integers of the kernel's config block, by field name."""
        return {
            "architecture": self.architecture,
            "feature_channels": self.feature_channels,
            "drp_channels": self.drp_channels,
            "unet_base_channels": self.unet_base_channels,
            "candidates0": self.candidates[0],
            "candidates1": self.candidates[1],
            "candidates2": self.candidates[2],
            "ndr_channels": self.ndr_channels,
        }

    def with_(self, **kw) -> "ModelConfig":
        return dataclasses.replace(self, **kw)


PAPER = ModelConfig(0, 16, 16, 8, (48, 32, 8), 8)
EDGE = ModelConfig(1, 8, 8, 4, (48, 32, 8), 4)


def config_by_name(name: str, **ablations) -> ModelConfig:
    base = {"paper": PAPER, "edge": EDGE}.get(name)
    if base is None:
        raise ValueError(f"unknown config {name!r} (paper or edge)")
    cfg = base.with_(**ablations)
    cfg.validate()
    return cfg
