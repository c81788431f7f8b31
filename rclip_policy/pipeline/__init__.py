"""The end-to-end kitchen benchmark: demos -> frozen features -> LIV head -> BC -> closed-loop evaluation -> records.

``run_kitchen(KitchenRunConfig(encoder="robotic", tasks=("open_microwave",)))`` runs, per seed:

1. collect (or reuse) ``demos`` scripted-expert demonstrations per task (``collect_demos``, resumable);
2. encode every demo frame once with the frozen encoder (``rollouts.feature_cache``, on-disk cache);
3. train a LIV head on those features (``baselines.heads``; ``head="identity"`` keeps the raw features);
4. train language-conditioned BC (``baselines.bc``; LIV Table 5 / R3M settings) and evaluate it every
   ``eval_every`` steps on ``val_episodes`` VALIDATION resets (seeds 2_000_000 + i) to pick the best checkpoint;
5. evaluate the best AND the final checkpoint on ``episodes`` TEST resets (seeds 1_000_000 + i) per task;
6. save the policy (both checkpoints) and the LIV head, then write one ``RunRecord`` per (encoder, task, seed)
   under ``out/records/<run_id>/`` (atomically; ``saved``).

Records hold the BEST checkpoint's test outcomes (``which_checkpoint="best"``, as LIV and R3M report the best
checkpoint; ours is selected on validation seeds, theirs on the evaluation episodes themselves). The final
checkpoint's test outcomes, the loss curve and other details are in ``record.config["details"]``
(``best_step``, ``final_step``, ``best_test_success``, ``final_test_success``, ``final_outcomes``,
``test_seeds``, ``episode_lengths``, ``final_episode_lengths``, ``loss_curve``, ``liv_final_loss``, ``video``,
``feature_cache_hit``); ``record.config`` minus ``details``, ``task`` and ``seed`` is what the run id hashes.
``best_success`` / ``final_success`` are validation success rates (``BCResult``'s); ``eval_curve`` is the
validation curve. ``timings`` (seconds): ``demos`` (collecting or loading the demos in this call),
``encoder_build``, ``encode`` (features, cached or not), ``liv``, ``bc`` (optimisation only), ``val_eval``,
``test_eval`` (best + final checkpoint), ``total``. In a multitask unit the shared phases are the unit's.

Special rows: ``encoder="proprio"`` is BC on proprioception alone (the floor; no encoder, no rendering) and
``encoder="expert"`` the scripted expert itself on the same test seeds (the ceiling; noise 0).

``multitask=True`` trains ONE policy over all ``tasks`` conditioned on the instruction (LIV's protocol, used for
``--task all``); its validation score is the mean over tasks, and it yields one record per task.

Resumable: a run whose record exists (same encoder, task, seed and config hash) is skipped, before any demo
is collected or encoder built; an interrupted sweep keeps every record it finished. Deterministic: the same
config, seed and CPU give the same records (outcomes, curves and losses; timings aside).

The walk of one run, top-down: ``run`` (``run_kitchen``) resolves the config once (``identity.resolve_run`` ->
``ResolvedRun``: label, tasks, device, settings, units with their run ids, the encoder names resolved once
(``encoder_source.ResolvedEncoder``: label, run-id identity and build read it), the nested specs
(``ResolvedRun.specs``); everything below only reads it), hands
its pending units to the one loop (``pending.run_pending``: finished records skipped, torch threads, provenance,
records written; ``plan`` and ``evaluate`` use it too), whose work is a ``units`` function on a ``session``.

Modules, one concern each: ``config`` (``KitchenRunConfig``, the flat view of a run's settings, and its checks),
``specs`` (the nested specs ``KitchenRunConfig.specs()`` resolves it into, each stage reading the one it needs:
env, demos, training, evaluation, folders; ``plan`` shares them), ``encoder_source`` (which encoder
and text source a run uses, resolved once: label, run-id identity, dtype, build + probe), ``identity`` (the resolved run, run
settings, run ids, units), ``pending`` (the one loop over pending units), ``training`` (LIV head + BC on
features), ``session`` (envs, encoder, demos, features, the records' contents), ``units`` (the expert and BC
units), ``run`` (``run_kitchen``), ``summary`` (what the CLI prints), ``saved`` (each BC run's
policy, best and final checkpoint, and LIV head, saved beside its record: ``policy.safetensors`` +
``policy.json``), ``evaluate`` (``evaluate_runs``: re-test saved policies on more test episodes without
retraining; ``rclip-bench evaluate``, merged into the tables by ``eval.evaluations``), ``grid`` (sweep grids:
TOML files and flags -> one config per unit), ``sweep`` (those units as Ray tasks, each a ``run_kitchen``
call: ``rclip-bench sweep``) and ``ray_units`` (the Ray engine under it and ``rclip-bench plan --workers``; Ray is
imported there only).

The names below are imported on first use, so ``rclip_policy.pipeline.config`` (the CLI's argument checks)
loads without torch or an encoder.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from rclip_policy.common.lazy import lazy_exports

_EXPORTS = {
    "KitchenRunConfig": "config", "ALL_TASKS": "config", "validate_config": "config", "check_config": "config",
    "check_settings": "config", "resolve_tasks": "config", "settings": "config",
    "PROTOCOL_VERSION": "identity", "run_config": "identity", "planned_runs": "identity", "RunUnit": "identity",
    "ResolvedRun": "identity", "resolve_run": "identity",
    "TrainedPolicy": "training", "train_policy": "training", "bc_dataset": "training",
    "Session": "session", "run_pending": "pending",
    "RunSpecs": "specs", "EnvSpec": "specs", "DemoSpec": "specs", "TrainingSpec": "specs", "EvalSpec": "specs",
    "Folders": "specs",
    "run_kitchen": "run", "finished_runs": "run",
    "print_summary": "summary", "summary_text": "summary", "describe_outputs": "summary",
    "SavedPolicy": "saved", "PolicyFileError": "saved", "save_run_policy": "saved", "load_run_policy": "saved",
    "evaluate_runs": "evaluate", "Evaluation": "evaluate", "EncoderMismatchError": "evaluate",
    "resolve_device": "config", "encoder_dtype": "encoder_source", "ResolvedEncoder": "encoder_source",
    "resolve_encoder_choice": "encoder_source",
    "GridPoint": "grid", "read_grid": "grid", "axes_from_toml": "grid", "axes_from_text": "grid",
    "expand_grid": "grid",
    "SweepUnit": "sweep", "SweepOptions": "sweep", "SweepResult": "sweep", "plan_sweep": "sweep",
    "run_sweep": "sweep",
}
__all__ = list(_EXPORTS)

if TYPE_CHECKING:  # for type checkers and IDEs; at run time __getattr__ imports on first use
    from rclip_policy.pipeline.config import (ALL_TASKS, KitchenRunConfig, check_config, check_settings,
                                              resolve_device, resolve_tasks, settings,
                                              validate_config)
    from rclip_policy.pipeline.encoder_source import ResolvedEncoder, encoder_dtype, resolve_encoder_choice
    from rclip_policy.pipeline.evaluate import EncoderMismatchError, Evaluation, evaluate_runs
    from rclip_policy.pipeline.identity import (PROTOCOL_VERSION, ResolvedRun, RunUnit, planned_runs, resolve_run,
                                                run_config)
    from rclip_policy.pipeline.run import finished_runs, run_kitchen
    from rclip_policy.pipeline.saved import PolicyFileError, SavedPolicy, load_run_policy, save_run_policy
    from rclip_policy.pipeline.pending import run_pending
    from rclip_policy.pipeline.session import Session
    from rclip_policy.pipeline.specs import DemoSpec, EnvSpec, EvalSpec, Folders, RunSpecs, TrainingSpec
    from rclip_policy.pipeline.summary import describe_outputs, print_summary, summary_text
    from rclip_policy.pipeline.grid import GridPoint, axes_from_text, axes_from_toml, expand_grid, read_grid
    from rclip_policy.pipeline.sweep import SweepOptions, SweepResult, SweepUnit, plan_sweep, run_sweep
    from rclip_policy.pipeline.training import TrainedPolicy, bc_dataset, train_policy


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
