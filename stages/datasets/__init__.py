"""Labelled point-cloud datasets and scene captures, drawn from the simulated world.

- ``views``: what the initial and RL cameras see of a placed scene, shared by every consumer.
- ``samples``: one sample of the segmentation (``seg``) or pretraining (``pretrain``) dataset.
- ``parallel``: many samples across worker processes and shards, identical for any split.
- ``store``: dataset artifacts (``dex.seg_data``, ``dex.pretrain_data``): write, read, merge.
- ``scenes``: ``dex.scenes`` artifacts: a cloud and its camera, from simulation or elsewhere.
"""
