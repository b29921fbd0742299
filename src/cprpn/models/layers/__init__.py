"""Layers of the CP-RPN encoder: attention kinds and the transformer block."""
from .blocks import (
    ConvFFN,
    DropPath,
    GlobalAttention2d,
    LayerNorm2d,
    TransformerBlock,
    WindowAttention2d,
)
from .deformable import DeformableAttention2d
from .neighborhood import NeighborhoodAttention2d, neighborhood_attention

__all__ = [
    "ConvFFN",
    "DeformableAttention2d",
    "DropPath",
    "GlobalAttention2d",
    "LayerNorm2d",
    "NeighborhoodAttention2d",
    "TransformerBlock",
    "WindowAttention2d",
    "neighborhood_attention",
]
