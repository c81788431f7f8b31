"""Offline pretraining data and the build of the shipped CLIP-family encoders (CLIP -> Alpha-CLIP -> Robotic-CLIP).

Data: ``scenes`` (randomised static kitchen renders with per-object masks and captions from the true simulator
state), ``clips`` (short expert action clips, both directions of each action), ``cache`` (content-keyed,
resumable on-disk shards), ``data`` (the build's recipe: what is rendered), ``datasets`` (the shards as arrays).

Training (all of the encoders' training code lives here; ``rclip_policy.encoders`` holds what a frozen encoder
needs at run time): ``captions`` / ``crops`` / ``losses`` / ``towers`` (the pieces of stages 1-2), ``loop`` (the
one resumable training loop of all three stages), ``adapter_losses`` / ``adapter_training`` (the Robotic-CLIP
adapter's losses and training); ``stage1_clip`` / ``stage2_alpha`` / ``stage3_robotic``.

Build (``rclip-bench encoders build``): ``config`` (``BuildConfig``, the options), ``presets`` (the stage
settings), ``tags`` (staleness), ``provenance``, ``build``; then ``gates`` (quality gates 1-3), ``invariance`` +
``expert_views`` (gate 4, invariance, ``rclip-bench encoders gates``), ``shift_ranges`` (per shift family: what the
pretraining randomises and the held-out part) and ``probes`` (linear probes of the experiments). ``objects`` names the
scene objects. This package file imports nothing (importing a submodule pulls in only what it needs).
"""
