"""Saved policies: a BC run's trained policy (best AND final checkpoint) and its LIV head, beside its record.

Two files in ``OUT/records/<run_id>/``, each written atomically and both BEFORE ``record.json`` (so a record of a
BC run implies its policy; the expert ceiling has nothing to save):

* ``policy.safetensors``: the tensors ``best.<name>`` and ``final.<name>`` (``BCPolicy`` state dicts: the MLP and
  its input normalisation buffers ``in_mean`` / ``in_std``) and ``head.<name>`` (the LIV head's; none for the
  identity head or the proprio floor);
* ``policy.json``: what rebuilds and re-tests them: ``format``, ``run_id``, ``encoder`` (the label), ``task``,
  ``seed``, ``train_tasks``, ``policy`` (``BCPolicy.spec()``), ``head`` (``LIVHead.spec()``, null for the floor),
  ``best_step``, ``final_step``, ``config`` (the settings that rebuild the encoder and the test envs, named as
  ``KitchenRunConfig``'s fields (``REBUILD_FIELDS``) and written from the run's specs (``rebuild_settings``):
  ``encoder``, ``weights``, ``text_encoder``, ``text``, ``head``, ``image_size``, ``camera``, ``mount_shift``,
  ``horizon``, ``eval_envs``, ``device``, and ``scene`` when not the default v1; ``encoder_object``: whether the encoder was a Python object, which cannot
  be rebuilt from its name), ``encoder_identity`` (the run id's encoder part: weight spec, shipped-weights fingerprint,
  text source), ``encoder_fingerprint`` and ``encoder_dtype`` (the encoder contract's fingerprint of the encoder the
  policy was trained on, and the dtype it ran in) and ``sha256`` (of ``policy.safetensors``: a damaged file is
  refused, not half-loaded).

Saved files are outputs, not settings: run ids do not change. Size: 3.7 MB of tensors for a 256-256 policy over the
Mini encoders' 256-d image and text features with the MLP head (both checkpoints + head), plus ~1 KB of JSON. A
multi-task unit saves its one policy into each of its tasks' run folders (each folder stands alone).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load as st_load
from safetensors.torch import save as st_save

from rclip_policy.baselines.bc import BCPolicy
from rclip_policy.baselines.heads import LIVHead
from rclip_policy.common.errors import CheckpointError
from rclip_policy.common.io import atomic_write_bytes, atomic_write_json
from rclip_policy.envs.scenes import DEFAULT_SCENE
from rclip_policy.pipeline.config import KitchenRunConfig
from rclip_policy.pipeline.encoder_source import ResolvedEncoder, encoder_dtype, encoder_identity, \
    resolve_encoder_choice
from rclip_policy.pipeline.specs import RunSpecs
from rclip_policy.pipeline.training import TrainedPolicy

__all__ = ["POLICY_FORMAT", "POLICY_JSON", "POLICY_WEIGHTS", "REBUILD_FIELDS", "OPTIONAL_REBUILD_FIELDS", "PolicyFileError",
           "SavedPolicy",
           "rebuild_settings", "save_run_policy", "load_run_policy", "has_saved_policy"]

POLICY_FORMAT = 1
POLICY_JSON = "policy.json"
POLICY_WEIGHTS = "policy.safetensors"
CHECKPOINTS = ("best", "final")
# The KitchenRunConfig fields that rebuild a saved policy's encoder and test envs (policy.json's ``config`` keys,
# the same in every saved policy made so far: ``SavedPolicy.run_config`` reads them back).
REBUILD_FIELDS = ("encoder", "weights", "text_encoder", "text", "head", "image_size", "camera", "mount_shift",
                  "horizon", "eval_envs", "device")
# Written only when not the field's default (a policy saved before the field existed was made at the default).
OPTIONAL_REBUILD_FIELDS = {"scene": DEFAULT_SCENE}


def rebuild_settings(specs: RunSpecs) -> dict[str, Any]:
    """policy.json's ``config``: the ``REBUILD_FIELDS`` read from the run's specs (device resolved), each the value
    the flat ``KitchenRunConfig`` field had (``to_dict``), plus ``encoder_object``."""
    enc, env, ev = specs.encoder, specs.env, specs.evaluation
    return {"encoder": enc.name(), "weights": enc.weights, "text_encoder": enc.text_encoder, "text": enc.text,
            "head": specs.training.head, "image_size": env.image_size, "camera": env.camera,
            "mount_shift": env.mount_shift, "horizon": ev.horizon, "eval_envs": ev.eval_envs, "device": specs.device,
            "encoder_object": not isinstance(enc.encoder, str)} | _optional_settings(specs)


def _optional_settings(specs: RunSpecs) -> dict[str, Any]:
    values = {"scene": specs.env.scene}
    return {k: v for k, v in values.items() if v != OPTIONAL_REBUILD_FIELDS[k]}


class PolicyFileError(CheckpointError):
    """A saved policy that is missing, damaged or does not fit its description; the message names the file."""


def has_saved_policy(run_dir: str | Path) -> bool:
    """Whether ``run_dir`` holds both saved-policy files."""
    return (Path(run_dir) / POLICY_JSON).is_file() and (Path(run_dir) / POLICY_WEIGHTS).is_file()


def _tensors(trained: TrainedPolicy) -> dict[str, torch.Tensor]:
    res = trained.result
    out = {f"best.{k}": v for k, v in res.best_state.items()} | {f"final.{k}": v for k, v in res.final_state.items()}
    if trained.head is not None:
        out |= {f"head.{k}": v for k, v in trained.head.state_dict().items()}
    return {k: v.detach().to("cpu").contiguous().clone() for k, v in out.items()}


def save_run_policy(run_dir: str | Path, *, run_id: str, encoder: str, task: str, seed: int, specs: RunSpecs,
                    train_tasks: tuple[str, ...], trained: TrainedPolicy, encoder_obj: Any | None,
                    source: ResolvedEncoder | None = None) -> Path:
    """Write ``policy.safetensors`` then ``policy.json`` into ``run_dir`` (atomically); returns the JSON's path.

    ``encoder`` is the run's label, ``specs`` its nested specs (``ResolvedRun.specs``), ``encoder_obj`` the frozen
    encoder the policy was trained on (None: floor), ``source`` the run's encoder resolved (``ResolvedRun.source``;
    None: the specs' choice is resolved here)."""
    run_dir = Path(run_dir)
    blob = st_save(_tensors(trained))
    atomic_write_bytes(run_dir / POLICY_WEIGHTS, blob)
    identity = encoder_identity(source or resolve_encoder_choice(specs.encoder)) if encoder_obj is not None else None
    meta = {
        "format": POLICY_FORMAT, "run_id": run_id, "encoder": encoder, "task": task, "seed": int(seed),
        "train_tasks": list(train_tasks), "policy": trained.result.policy.spec(),
        "head": trained.head.spec() if trained.head is not None else None,
        "best_step": trained.result.best_step, "final_step": specs.training.steps,
        "config": rebuild_settings(specs), "encoder_identity": identity,
        "encoder_fingerprint": str(encoder_obj.fingerprint) if encoder_obj is not None else None,
        "encoder_dtype": encoder_dtype(specs.device) if encoder_obj is not None else None,
        "sha256": hashlib.sha256(blob).hexdigest(),
    }
    return atomic_write_json(run_dir / POLICY_JSON, meta, sort_keys=True)


@dataclass
class SavedPolicy:
    """A saved policy read back (``load_run_policy``): its description and its tensors (on the CPU).

    Attributes:
        meta: the ``policy.json`` contents (see the module docstring).
        tensors: name -> tensor, as in ``policy.safetensors``.
        path: the run folder.
    """

    meta: dict[str, Any]
    tensors: dict[str, torch.Tensor]
    path: Path

    def _state(self, prefix: str) -> dict[str, torch.Tensor]:
        return {k[len(prefix) + 1:]: v for k, v in self.tensors.items() if k.startswith(prefix + ".")}

    def _load(self, module: torch.nn.Module, prefix: str, device: torch.device | str) -> Any:
        try:
            module.load_state_dict(self._state(prefix))
        except RuntimeError as err:  # missing / unexpected keys, wrong shapes
            raise PolicyFileError(f"{self.path / POLICY_WEIGHTS}: the {prefix} weights do not fit the spec in "
                                  f"{POLICY_JSON} ({err})") from None
        return module.to(device).eval()

    def policy(self, which: str = "best", device: torch.device | str = "cpu") -> BCPolicy:
        """The ``best`` or ``final`` BC checkpoint, on ``device``, in eval mode."""
        if which not in CHECKPOINTS:
            raise ValueError(f"checkpoint must be 'best' or 'final', got {which!r}")
        return self._load(BCPolicy(**self.meta["policy"]), which, device)

    def head(self, device: torch.device | str = "cpu") -> LIVHead | None:
        """The LIV head on ``device`` in eval mode (None for the proprio floor)."""
        spec = self.meta.get("head")
        return None if spec is None else self._load(LIVHead(**spec), "head", device)

    def run_config(self, **overrides: Any) -> KitchenRunConfig:
        """A ``KitchenRunConfig`` that rebuilds the policy's encoder and test envs (``overrides``: e.g. device,
        eval_envs, out); its other fields are the defaults and play no part in re-testing."""
        kw = {k: v for k, v in self.meta["config"].items() if k in REBUILD_FIELDS or k in OPTIONAL_REBUILD_FIELDS}
        kw |= {k: v for k, v in overrides.items() if v is not None}
        return KitchenRunConfig(tasks=(self.meta["task"],), **kw)


def _read_meta(path: Path) -> dict[str, Any]:
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise PolicyFileError(f"{path}: cannot read the saved policy's description ({err})") from None
    missing = [k for k in ("format", "run_id", "task", "policy", "config", "sha256") if k not in meta] \
        if isinstance(meta, dict) else ["(not a JSON object)"]
    if missing:
        raise PolicyFileError(f"{path}: incomplete saved-policy description, missing {', '.join(missing)}")
    if meta["format"] != POLICY_FORMAT:
        raise PolicyFileError(f"{path}: saved-policy format {meta['format']!r}, this version reads {POLICY_FORMAT}")
    return meta


def load_run_policy(run_dir: str | Path) -> SavedPolicy:
    """Read the saved policy of a run folder; ``PolicyFileError`` naming the file when it is missing, damaged
    (checksum, unreadable) or incomplete."""
    run_dir = Path(run_dir)
    json_path, weights_path = run_dir / POLICY_JSON, run_dir / POLICY_WEIGHTS
    for path in (json_path, weights_path):
        if not path.is_file():
            raise PolicyFileError(f"{path} is missing: this run has no saved policy (runs finished before saved "
                                  "policies were added have none); delete the run folder and rerun "
                                  "`rclip-bench kitchen` with the same settings to train and save it again")
    meta = _read_meta(json_path)
    blob = weights_path.read_bytes()
    if hashlib.sha256(blob).hexdigest() != meta["sha256"]:
        raise PolicyFileError(f"{weights_path}: damaged (its sha256 differs from the one in {POLICY_JSON}); delete "
                              "the run folder and rerun `rclip-bench kitchen` with the same settings")
    try:
        tensors = st_load(blob)
    except SafetensorError as err:
        raise PolicyFileError(f"{weights_path}: cannot read the policy weights ({type(err).__name__}: {err})") from None
    return SavedPolicy(meta, tensors, run_dir)
