"""Action-video data for Robotic-CLIP at the paper's scale: read, query, mask, shard.

The data flow (paper, section 3, "Data Preparation"): action videos with an instruction each -> query extraction
(action word + object phrases, :mod:`rclip_policy.encoders.query`) -> object masks on the stored frames
(GroundingDINO boxes for the object phrases, SAM masks inside them) -> tar shards of frames + masks + instruction
+ query with a manifest, which stage-3 training (:mod:`rclip_policy.pretrain.robotic_scale`) reads without
decoding any video again.

Modules: ``records`` (one video: where its frames are, how they are read and sampled), ``readers`` (the dataset
layouts: Something-Something V2, BridgeData V2 raw, RoboSet, a JSONL manifest; the ``READERS`` registry),
``synthetic`` (small fake datasets in each layout, for tests and smoke runs), ``queries`` (the per-dataset query
report), ``masking`` (GroundingDINO + SAM through ``transformers``), ``tiny`` (tiny random models of the same classes),
``shards`` (tar shard writing, manifests, the training-time index), ``preprocess`` (the resumable, sharded masking
job). ``transformers``, ``av`` and ``webdataset`` are the ``scale`` extra; importing this package needs none of
them.
"""
