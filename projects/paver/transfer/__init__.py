"""Hand-over of the pretrained BEV encoder to downstream models.

``key_schema`` says which keys are the encoder, ``encoder_spec`` which
shapes follow from its numbers, ``downstream_targets`` which models take it
(one declarative entry each), ``checkpoint_io`` reads and writes the files,
``comparison`` and ``report`` check and describe them, ``export`` and
``inspection`` are what ``tools/export_encoder.py`` and
``tools/inspect_checkpoint.py`` run.

Import-light: torch and the standard library only (mmengine only when a
Runner checkpoint is read), never mmdet3d or mmcv, so the tools run in a
downstream model's own environment.
"""
from .checkpoint_io import (EXPORT_FORMAT, EXPORT_FORMAT_VERSION,
                            CheckpointWriteError, allow_runner_checkpoints,
                            checkpoint_kind, load_runner_checkpoint,
                            read_checkpoint, sha256_of, tensor_sha256,
                            verify_file, write_atomic)
from .comparison import compare, group_table, has_problems, non_finite
from .downstream_targets import (TARGETS, DownstreamTarget, closest_target,
                                 get_target, target_of)
from .encoder_spec import (EncoderSpec, expected_keys, infer_spec,
                           spec_from_model_cfg)
from .export import ExportError, build_export, export_encoder
from .inspection import inspect_checkpoint
from .key_schema import (CAMERA_ORDER, ENCODER_LAYERS, GROUP_NAMES, GROUPS,
                         HEAD, PAVER_HEAD_PREFIX, TRANSFORMER, group_of,
                         is_transferable, strip_module_prefix)
from .report import format_inspection, format_problems, format_table

__all__ = [
    'EXPORT_FORMAT', 'EXPORT_FORMAT_VERSION', 'CheckpointWriteError',
    'allow_runner_checkpoints', 'checkpoint_kind', 'load_runner_checkpoint',
    'read_checkpoint', 'sha256_of', 'tensor_sha256', 'verify_file',
    'write_atomic', 'compare', 'group_table', 'has_problems', 'non_finite',
    'TARGETS', 'DownstreamTarget', 'closest_target', 'get_target', 'target_of',
    'EncoderSpec', 'expected_keys', 'infer_spec', 'spec_from_model_cfg',
    'ExportError', 'build_export', 'export_encoder', 'inspect_checkpoint',
    'CAMERA_ORDER', 'ENCODER_LAYERS', 'GROUP_NAMES', 'GROUPS', 'HEAD',
    'PAVER_HEAD_PREFIX', 'TRANSFORMER', 'group_of', 'is_transferable',
    'strip_module_prefix', 'format_inspection', 'format_problems',
    'format_table'
]
