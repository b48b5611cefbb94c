"""Point-cloud networks and their training.

- ``pointnet``: :class:`PointNetSeg` (PointNet1, the functional-part segmentation net, and the
  pretraining net), :class:`SmallPointNet` (DexArt's smallpn point branch), chunked inference.
- ``extractors``: the SB3 feature extractor of the PPO policy, whose point branch loads a
  ``dex pretrain`` model's backbone.
- ``training``: the training loop, IoU, checkpoints and early stopping of ``dex train-seg`` and
  ``dex pretrain``.
- ``artifact``: the ``dex.model`` artifact (weights, architecture, training record).
"""
