"""PAVER models detectors."""
from .paver_pretrain_detector import PaverPretrainDetector

__all__ = ['PaverPretrainDetector']
