"""PAVER: Planning-Aligned BEV Encoder Pretraining, an mmdet3d plugin.

Importing this package imports nothing heavy (no torch, no OpenMMLab), so
tools can use ``projects.paver.structures`` and ``projects.paver.transfer``
without mmdet3d. The subpackages that register modules into mmdet3d's
registries are imported by the configs::

    custom_imports = dict(imports=['projects.paver.datasets', ...],
                          allow_failed_imports=False)

(``configs/paver/_base_/default_runtime.py`` lists them.)
"""

__version__ = '0.1.0'
