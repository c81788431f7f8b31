"""Offline pretraining data and the build of the shipped CLIP-family encoders (CLIP -> Alpha-CLIP -> Robotic-CLIP).

``scenes``: randomised static kitchen renders with per-object masks and captions from the true simulator state.
``clips``: short expert action clips (both directions of each action) with per-frame masks and instructions.
``cache``: content-keyed, resumable on-disk shards of rendered data.
"""
