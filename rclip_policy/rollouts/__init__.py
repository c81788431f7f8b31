"""The running side of evaluation: what runs episodes and caches features (torch, MuJoCo).

Submodules: ``rollout`` (the closed-loop evaluator: lock-step kitchen envs, the feature agent, the expert agent),
``parallel`` (the evaluator's episodes over worker processes, ``--eval-workers``), ``feature_cache`` (demo
features encoded once per encoder and dataset, on disk), ``reward_report`` (the LIV reward's
quality on held-out demos: ``rclip-bench reward``) and ``shift_views`` (pictures of the evaluation-time shifts).

What reads records and writes tables is :mod:`rclip_policy.eval` (no torch, no MuJoCo). This package file imports
nothing (importing a submodule pulls in only what it needs).
"""
