"""Drawing helpers shared by the PAVER picture tools and hooks (matplotlib,
imported lazily by the callers; nothing here is registered)."""
from .bev_drawing import (EVIDENCE_COLOURS, bev_extent, draw_ego, draw_evidence,
                          draw_rollouts, figure_to_rgb)

__all__ = [
    'EVIDENCE_COLOURS', 'bev_extent', 'draw_evidence', 'draw_ego',
    'draw_rollouts', 'figure_to_rgb'
]
