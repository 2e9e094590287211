"""ADR-MVS PyTorch twin: the float reference of the Rust kernel's network
(docs/architecture.md)."""

from .config import ModelConfig, PAPER, EDGE, config_by_name

__all__ = ["ModelConfig", "PAPER", "EDGE", "config_by_name"]
