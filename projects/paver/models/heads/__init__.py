"""PAVER models heads."""
from .paver_head import PaverHead

__all__ = ['PaverHead']
