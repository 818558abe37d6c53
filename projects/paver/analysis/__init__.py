"""Offline analysis of PAVER's targets and of frozen pretrained models.

The library side of ``tools/analysis/``: the target audit
(:mod:`.target_audit`, :mod:`.audit_runner`), the frozen-predictor controls
(:mod:`.interventions`, :mod:`.frozen_controls`,
:mod:`.intervention_runner`), the evidence probes (:mod:`.probes`,
:mod:`.probe_runner`) and the model plumbing they share
(:mod:`.frozen_runner`). Nothing is imported here: the audit statistics need
numpy only, the rest pulls in torch and mmdet3d when its module is imported.
"""
