"""Offline analysis of PAVER's targets and of frozen pretrained models.

The library side of ``tools/analysis/``: the target audit
(:mod:`.target_audit`, :mod:`.audit_targets`), the frozen-predictor controls
(:mod:`.interventions`, :mod:`.frozen_controls`,
:mod:`.frozen_interventions`), the evidence probes (:mod:`.probes`,
:mod:`.evidence_probes`) and the frozen model they share
(:mod:`.frozen_model`). Nothing is imported here: the audit statistics need
numpy only, the rest pulls in torch and mmdet3d when its module is imported.
"""
