"""The BEV encoder: VAD's BEV queries, positional encoding and perception
transformer, mounted as ``pts_bbox_head`` without any task decoder."""
import copy
from typing import List, Optional, Sequence

import torch
import torch.nn as nn
from mmengine.model import BaseModule
from torch import Tensor

from mmdet3d.registry import MODELS
from projects.paver.structures import BEVGrid
from projects.paver.structures.bev_grid import GridLike


@MODELS.register_module()
class PaverBEVEncoder(BaseModule):
    """Owns exactly the transferable BEV parameters of VAD's ``VADHead``.

    Mounted as the detector's ``pts_bbox_head`` so that the state-dict keys
    are VAD's: ``bev_embedding.weight`` [H * W, C],
    ``positional_encoding.{row_embed,col_embed}.weight`` [H | W, C / 2] and
    ``transformer.*``. No object/map queries, branches or decoders are built.

    The grid is given once: it sizes the BEV queries, fills the positional
    encoding's ``row_num_embed`` / ``col_num_embed`` and the encoder's
    ``pc_range`` when the configs leave them out, and must equal them when
    they are given.

    Args:
        bev_grid (dict | BEVGrid): The BEV grid, ``dict(point_cloud_range=
            (6 values, LiDAR frame, m), bev_hw=(H, W))``.
        transformer (dict): :class:`PaverPerceptionTransformer` config.
        positional_encoding (dict): mmdet ``LearnedPositionalEncoding``
            config (channels 0..C/2-1 from columns (x), C/2.. from rows (y)).
        embed_dims (int): Channels C. Defaults to 256.
        init_cfg (dict, optional): mmengine init config.

    Raises:
        ValueError: naming the config key whose grid differs from
            ``bev_grid``.
    """

    def __init__(self,
                 bev_grid: GridLike,
                 transformer: dict,
                 positional_encoding: dict,
                 embed_dims: int = 256,
                 init_cfg: Optional[dict] = None) -> None:
        super().__init__(init_cfg)
        self.bev_grid = BEVGrid.build(bev_grid)
        self.bev_h, self.bev_w = self.bev_grid.bev_hw
        self.embed_dims = embed_dims
        positional_encoding = _with_default(
            positional_encoding,
            'positional_encoding',
            row_num_embed=self.bev_h,
            col_num_embed=self.bev_w)
        transformer = copy.deepcopy(transformer)
        transformer['encoder'] = _with_default(
            transformer.get('encoder', {}),
            'transformer.encoder',
            pc_range=tuple(self.bev_grid.point_cloud_range))
        self.bev_embedding = nn.Embedding(self.bev_grid.num_cells, embed_dims)
        self.positional_encoding = MODELS.build(positional_encoding)
        self.transformer = MODELS.build(transformer)

    def init_weights(self) -> None:
        """Only the transformer is re-initialised, as in ``VADHead``:
        ``bev_embedding`` and the positional encoding keep PyTorch's
        ``nn.Embedding`` normal init (VADHead overrides ``init_weights``
        without calling its children's)."""
        self.transformer.init_weights()
        self._is_init = True

    def forward(self, mlvl_feats: Sequence[Tensor],
                img_metas: List[dict]) -> Tensor:
        """Encode the BEV.

        Args:
            mlvl_feats (Sequence[Tensor]): FPN levels, each (B, N, C, h, w).
            img_metas (list[dict]): See
                :meth:`PaverPerceptionTransformer.get_bev_features`.

        Returns:
            Tensor: (B, H * W, C), ``q = row * W + col``.
        """
        bs = mlvl_feats[0].shape[0]
        dtype = mlvl_feats[0].dtype
        bev_queries = self.bev_embedding.weight.to(dtype)
        bev_mask = torch.zeros((bs, self.bev_h, self.bev_w),
                               device=bev_queries.device,
                               dtype=dtype)
        bev_pos = self.positional_encoding(bev_mask).to(dtype)
        dx, dy = self.bev_grid.cell_size
        # VAD's grid_length is (real_h / bev_h, real_w / bev_w) = (dy, dx).
        return self.transformer.get_bev_features(
            mlvl_feats,
            bev_queries,
            self.bev_h,
            self.bev_w,
            grid_length=(dy, dx),
            bev_pos=bev_pos,
            img_metas=img_metas)


def _with_default(cfg: dict, where: str, **values) -> dict:
    """A copy of ``cfg`` with ``values`` filled in; a value the config
    already states must be equal."""
    cfg = copy.deepcopy(dict(cfg))
    for key, value in values.items():
        if key not in cfg:
            cfg[key] = value
            continue
        given = cfg[key]
        same = (
            tuple(float(v) for v in given) == tuple(value) if isinstance(
                value, tuple) else given == value)
        if not same:
            raise ValueError(f'PaverBEVEncoder: {where}.{key} = {given!r} '
                             f'disagrees with bev_grid ({value!r}); leave it '
                             'out of the config, the grid sets it')
    return cfg
