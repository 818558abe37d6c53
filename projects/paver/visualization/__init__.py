"""Every PAVER figure: the BEV drawing primitives, the hook's sample
picture, the target visualiser's picture and the audit's figures.

numpy only at import; matplotlib is imported inside the drawing functions,
so importing this package costs nothing in data workers. Nothing here is
registered.
"""
from .audit_figures import save_audit_figures
from .bev_drawing import (CORRIDOR_RGBA, EVIDENCE_COLOURS, ROLLOUT_COLOUR,
                          add_legend_strip, draw_ego, draw_evidence,
                          draw_rollouts, figure_to_rgb, legend_entries)
from .paver_sample_renderer import SAMPLE_FIELDS, render_paver_sample
from .target_renderer import box_corners, render_target_sample

__all__ = [
    'EVIDENCE_COLOURS', 'CORRIDOR_RGBA', 'ROLLOUT_COLOUR', 'draw_evidence',
    'draw_ego', 'draw_rollouts', 'figure_to_rgb', 'legend_entries',
    'add_legend_strip', 'SAMPLE_FIELDS', 'render_paver_sample', 'box_corners',
    'render_target_sample', 'save_audit_figures'
]
